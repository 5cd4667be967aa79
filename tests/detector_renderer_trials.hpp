// Acceptance-test frames for the detectors from the project's renderer (synthetic_scene.hpp).
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "sphere/synthetic_scene.hpp"
#include "sphere/types.hpp"

namespace sphere::test_scenes {

// Frames from the project's renderer: short clips of one gray marker approaching the camera
// (r 6..45 px, stratified over the clips) drifting slowly, on clutter, with everything on (shading,
// specular, contact shadow, lens blur, noise), lit from one side at a random azimuth per clip,
// optionally through H.264 (a real clip, so the encoder predicts across frames as on camera).
struct RenderedTrial {
  cv::Mat gray;
  Circle truth;
  Circle seed;  // truth perturbed by up to seed_spread (share of r) in centre and radius
  double light_x = 0, light_y = 0;  // unit in-plane direction towards the light
};

inline constexpr double kMinRadiusPx = 6.0;
inline constexpr double kMaxRadiusPx = 45.0;

inline std::vector<RenderedTrial> RenderTrials(int clips, int frames_per_clip, bool h264,
                                               std::uint64_t seed, double seed_spread = 0.25) {
  const cv::Size size(320, 240);
  cv::RNG rng(seed);
  std::vector<RenderedTrial> trials;
  for (int clip = 0; clip < clips; ++clip) {
    synth::SceneOptions scene;
    scene.frame_size = size;
    scene.frame_count = frames_per_clip;
    scene.seed = seed * 1000 + static_cast<std::uint64_t>(clip);
    // Radius uniform over the clips, r 6..45 px; a slow drift (0.1 px/frame).
    const double radius =
        kMinRadiusPx + (kMaxRadiusPx - kMinRadiusPx) * (clip + rng.uniform(0.0, 1.0)) / clips;
    const Circle start{size.width / 2.0 + rng.uniform(-20.0, 20.0),
                       size.height / 2.0 + rng.uniform(-15.0, 15.0), radius};
    const double heading = rng.uniform(0.0, 2 * CV_PI);
    synth::MarkerSpec marker =
        synth::MarkerSpec::Linear(0, start, {24.0 * std::cos(heading), 24.0 * std::sin(heading)});
    scene.markers.push_back(marker);
    const double azimuth = rng.uniform(0.0, 2 * CV_PI);
    // From one side: mostly in the image plane, some towards the camera.
    scene.lighting.direction = cv::Vec3d(0.8 * std::cos(azimuth), 0.8 * std::sin(azimuth), 0.6);
    synth::SceneRenderer renderer(scene);
    std::vector<cv::Mat> frames;
    std::vector<RenderedTrial> clip_trials;
    for (int f = 0; f < frames_per_clip; ++f) {
      cv::Mat bgr;
      std::vector<GroundTruthRow> gt;
      renderer.Render(f, &bgr, &gt);
      frames.push_back(bgr);
      RenderedTrial t;
      t.truth = gt[0].circle;
      t.light_x = std::cos(azimuth);
      t.light_y = std::sin(azimuth);
      t.seed = t.truth;
      t.seed.cx += rng.uniform(-seed_spread, seed_spread) * t.truth.r;
      t.seed.cy += rng.uniform(-seed_spread, seed_spread) * t.truth.r;
      t.seed.r *= rng.uniform(1 - seed_spread, 1 + seed_spread);
      clip_trials.push_back(t);
    }
    if (h264) {
      std::vector<cv::Mat> decoded;
      synth::RoundTripThroughCodec(frames, scene.fps, synth::Codec::kH264, &decoded);
      frames = decoded;
    }
    for (std::size_t i = 0; i < clip_trials.size() && i < frames.size(); ++i) {
      cv::cvtColor(frames[i], clip_trials[i].gray, cv::COLOR_BGR2GRAY);
      trials.push_back(clip_trials[i]);
    }
  }
  return trials;
}

}  // namespace sphere::test_scenes
