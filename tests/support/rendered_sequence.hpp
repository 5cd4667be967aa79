// Test support: a synthetic sequence rendered in memory, optionally through H.264, with its
// ground truth, so engine and app tests score exactly what a camera file would give them.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/synthetic_scene.hpp"
#include "sphere/types.hpp"

namespace sphere::testing {

struct RenderedSequence {
  std::vector<cv::Mat> frames;        // BGR
  std::vector<double> times_s;        // timestamp of each frame
  std::vector<GroundTruthRow> truth;  // all frames
  double fps = 240.0;

  // Frame-0 ground truth circles and their ids, visible ones only (OTB one-pass init).
  void FirstFrameCircles(std::vector<Circle>* circles, std::vector<int>* ids) const {
    for (const GroundTruthRow& row : truth) {
      if (row.frame == 0 && row.visible > 0.5) {
        circles->push_back(row.circle);
        ids->push_back(row.id);
      }
    }
  }
};

inline RenderedSequence Render(const synth::SceneOptions& options, bool through_h264) {
  RenderedSequence seq;
  synth::SceneRenderer renderer(options);
  seq.fps = renderer.Fps();
  std::vector<cv::Mat> raw(renderer.FrameCount());
  std::vector<GroundTruthRow> rows;
  for (int i = 0; i < renderer.FrameCount(); ++i) {
    renderer.Render(i, &raw[i], &rows);
    seq.truth.insert(seq.truth.end(), rows.begin(), rows.end());
    seq.times_s.push_back(renderer.FrameTime(i));
  }
  if (through_h264) {
    synth::RoundTripThroughCodec(raw, seq.fps, synth::Codec::kH264, &seq.frames);
  } else {
    seq.frames = std::move(raw);
  }
  return seq;
}

inline RenderedSequence RenderPreset(const std::string& preset, int frames, std::uint64_t seed,
                                     bool through_h264 = true) {
  return Render(synth::PresetOptions(preset, frames, seed), through_h264);
}

}  // namespace sphere::testing
