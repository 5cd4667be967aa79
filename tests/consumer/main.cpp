// Prints the library version and a value computed by the library, so the test can tell that
// the installed headers and the static archive were both used.
#include <iostream>

#include "sphere/types.hpp"
#include "sphere/version.hpp"

int main() {
  std::cout << "sphere " << sphere::kVersion << " status "
            << sphere::ToString(sphere::MarkerStatus::kPredicted) << "\n";
  return 0;
}
