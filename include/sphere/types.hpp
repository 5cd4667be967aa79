// Core value types shared by every layer: circles, marker statuses and rows of the
// trajectory and ground-truth files.
//
// Coordinates follow OpenCV: the centre of pixel (col, row) is at (x, y) = (col, row), so pixel
// (0, 0) covers [-0.5, 0.5] x [-0.5, 0.5]. Every component (renderer, detectors, trackers,
// metrics) uses this convention; sub-pixel accuracy depends on it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace sphere {

// A circle in image coordinates.
struct Circle {
  double cx = 0.0;  // px, centre x
  double cy = 0.0;  // px, centre y
  double r = 0.0;   // px, radius; > 0 for a valid circle
};

// What the engine says about a marker on one frame.
enum class MarkerStatus {
  kMeasured,   // a detection was found and used for the update
  kPredicted,  // no usable detection; the output is the filter's prediction (coasting)
  kLost,       // no output: cx, cy and r are meaningless
};

// "measured", "predicted", "lost": the spelling of the CSV files and the CLI.
const char* ToString(MarkerStatus status);
// Inverse of ToString; std::nullopt for any other spelling.
std::optional<MarkerStatus> MarkerStatusFromString(std::string_view text);

// One row of a trajectory file: `frame,time_s,id,cx,cy,r,status,quality`.
struct TrajectoryRow {
  std::int64_t frame = 0;  // 0-based frame index
  double time_s = 0.0;     // s, timestamp of the frame
  int id = 0;              // marker identity, stable over the whole run
  Circle circle;           // meaningful unless status == kLost
  MarkerStatus status = MarkerStatus::kLost;
  double quality = 0.0;  // 0..1, detection quality (0 when not measured)
};

// One row of a ground-truth file: `frame,id,cx,cy,r,visible`.
struct GroundTruthRow {
  std::int64_t frame = 0;  // 0-based frame index
  int id = 0;              // marker identity
  Circle circle;           // true centre and radius, px
  double visible = 1.0;    // 0..1, share of the marker's disc inside the image and unoccluded
};

}  // namespace sphere
