// Test support: an engine already started on frame 0 of a rendered sequence (Init or Acquire),
// run over the rest of it, as sphere_tracker writes its CSV.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "rendered_sequence.hpp"
#include "sphere/engine.hpp"
#include "sphere/frame_result.hpp"
#include "sphere/types.hpp"

namespace sphere::testing {

// Rows of frame 0 (the engine's InitialResult) and of every later frame. The first frame whose
// result is not ok ends the run; its error goes to *error (left empty when every frame was ok).
inline std::vector<TrajectoryRow> TrackRestOfSequence(Engine& engine, const RenderedSequence& seq,
                                                      std::string* error = nullptr) {
  std::vector<TrajectoryRow> rows;
  AppendTrajectoryRows(engine.InitialResult(), &rows);
  for (std::size_t i = 1; i < seq.frames.size(); ++i) {
    const FrameResult& r = engine.Process(seq.frames[i], seq.times_s[i]);
    if (!r.ok()) {
      if (error != nullptr) *error = "frame " + std::to_string(i) + ": " + r.error;
      break;
    }
    AppendTrajectoryRows(r, &rows);
  }
  return rows;
}

}  // namespace sphere::testing
