#include "sphere/types.hpp"

namespace sphere {

const char* ToString(MarkerStatus status) {
  switch (status) {
    case MarkerStatus::kMeasured:
      return "measured";
    case MarkerStatus::kPredicted:
      return "predicted";
    case MarkerStatus::kLost:
      return "lost";
  }
  return "lost";
}

std::optional<MarkerStatus> MarkerStatusFromString(std::string_view text) {
  if (text == "measured") return MarkerStatus::kMeasured;
  if (text == "predicted") return MarkerStatus::kPredicted;
  if (text == "lost") return MarkerStatus::kLost;
  return std::nullopt;
}

}  // namespace sphere
