// sphere_tracker: finds and follows sphere markers in a recorded video.
#include <iostream>
#include <string>

#include <CLI/CLI.hpp>

#include "sphere/version.hpp"

int main(int argc, char** argv) {
  CLI::App app{"Finds and follows sphere markers in a recorded video.", "sphere_tracker"};
  app.set_version_flag("--version", std::string("sphere_tracker ") + sphere::kVersion);
  std::string input;
  app.add_option("INPUT", input, "video file, image-sequence pattern or camera index")->required();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  std::cerr << "sphere_tracker: tracking is not built yet\n";
  return 1;
}
