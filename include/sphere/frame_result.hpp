// What the engine returns for one frame: the state of every marker it follows, and whether the
// frame could be processed at all. The streaming tracker hands these to the caller.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "sphere/types.hpp"

namespace sphere {

// One marker on one frame.
struct MarkerState {
  int id = -1;         // marker identity, stable over the run; -1 until assigned
  Circle circle;       // px; meaningless when status == kLost
  double vx_px_s = 0;  // px/s, filtered velocity along x
  double vy_px_s = 0;  // px/s, filtered velocity along y
  MarkerStatus status = MarkerStatus::kLost;
  double quality = 0;  // 0..1, detection quality (0 when not measured)
};

// Everything the engine says about one frame. Reused from frame to frame by the streaming
// tracker, so its vector keeps its capacity and steady state does not allocate.
struct FrameResult {
  std::int64_t frame_index = -1;     // index of the frame in the input, -1 when unset
  double time_s = 0;                 // s, timestamp of the frame
  std::vector<MarkerState> markers;  // one entry per followed marker
  std::string error;                 // why the frame could not be processed; empty when ok
  int markers_requested = 0;         // how many markers the engine was asked to follow
  int markers_found = 0;             // how many of them are measured or predicted on this frame

  bool ok() const { return error.empty(); }
};

// The trajectory row (CSV row) of `marker` on the frame of `result`.
inline TrajectoryRow ToTrajectoryRow(const FrameResult& result, const MarkerState& marker) {
  return {result.frame_index, result.time_s, marker.id,
          marker.circle,      marker.status, marker.quality};
}

// Appends one trajectory row per marker of `result` to `rows`.
inline void AppendTrajectoryRows(const FrameResult& result, std::vector<TrajectoryRow>* rows) {
  for (const MarkerState& m : result.markers) rows->push_back(ToTrajectoryRow(result, m));
}

}  // namespace sphere
