// Held-out improvement (issue 8 "Done when"): on scenes whose look differs from the defaults,
// the calibrated config beats the default one on labelled frames not used for fitting.
// Four full calibrations (about 150 s of CPU in release): labelled long, apart from the fast
// calibration tests.
#include <cmath>
#include <cstdio>
#include <ctime>

#include <gtest/gtest.h>

#include "sphere/calibration.hpp"
#include "sphere/synthetic_scene.hpp"
#include "support/look_scenes.hpp"

namespace sphere {
namespace {

// Issue 8 "Done when".
constexpr double kMinCalibratedRecall = 0.98;  // check-set detection recall after calibration

// Short clips: labelled frames are spread over the clip so fit and check frames differ in pose.
constexpr int kClipFrames = 240;
constexpr int kLabelledFrames = 12;

std::vector<LabelledFrame> RenderLabelled(const synth::SceneRenderer& renderer, int count) {
  std::vector<LabelledFrame> labelled;
  const int step = renderer.FrameCount() / count;
  for (int k = 0; k < count; ++k) {
    LabelledFrame f;
    f.frame_index = k * step + step / 2;
    f.time_s = renderer.FrameTime(static_cast<int>(f.frame_index));
    std::vector<GroundTruthRow> truth;
    renderer.Render(static_cast<int>(f.frame_index), &f.image, &truth);
    for (const GroundTruthRow& row : truth) {
      if (row.visible >= 0.5) f.markers.push_back(row);
    }
    labelled.push_back(std::move(f));
  }
  return labelled;
}

class HeldOutImprovementTest : public ::testing::TestWithParam<std::string> {};

TEST_P(HeldOutImprovementTest, CalibratedConfigBeatsDefaultsOnCheckFrames) {
  synth::SceneRenderer renderer(testing::LookScene(GetParam(), kClipFrames, 5));
  const std::vector<LabelledFrame> labelled = RenderLabelled(renderer, kLabelledFrames);
  CalibrationOptions options;
  options.fit_noise = false;
  const std::clock_t cpu0 = std::clock();
  const CalibrationResult result = Calibrate(Engine::Options{}, labelled, {}, options);
  const double cpu_s = static_cast<double>(std::clock() - cpu0) / CLOCKS_PER_SEC;
  const CalibrationSummary& s = result.summary;
  std::printf("[%s] cpu %.1f s\n%s", GetParam().c_str(), cpu_s, s.BriefReport().c_str());
  std::fflush(stdout);
  for (const DiscreteChoice& c : s.detection.choices) std::printf("  %s\n", c.ToString().c_str());
  // Which held-out markers the calibrated detector misses, to tell a hard case (a marker half
  // behind another) from a bad calibration.
  MarkerDetector::Options full = result.options.detection;
  full.max_candidates = 32;
  full.max_refined = 32;
  full.full_frame_min_pixels = 1;
  MarkerDetector detector(full);
  std::vector<CircleCandidate> found;
  for (std::int64_t index : s.check_frames) {
    for (const LabelledFrame& f : labelled) {
      if (f.frame_index != index) continue;
      detector.Detect(f.image, cv::Rect(0, 0, f.image.cols, f.image.rows), std::nullopt, 0, &found);
      if (found.size() > f.markers.size()) found.resize(f.markers.size());
      for (const GroundTruthRow& row : f.markers) {
        bool hit = false;
        for (const CircleCandidate& c : found)
          hit = hit || std::hypot(c.circle.cx - row.circle.cx, c.circle.cy - row.circle.cy) <=
                           row.circle.r;
        if (!hit)
          std::printf("  missed frame %lld id %d (%.1f, %.1f, r %.1f) visible %.2f\n",
                      static_cast<long long>(index), row.id, row.circle.cx, row.circle.cy,
                      row.circle.r, row.visible);
      }
    }
  }
  EXPECT_LT(s.check_after.error, s.check_before.error);
  EXPECT_GE(s.check_after.recall, kMinCalibratedRecall);
  EXPECT_GE(s.check_after.recall, s.check_before.recall);
}

INSTANTIATE_TEST_SUITE_P(Looks, HeldOutImprovementTest,
                         ::testing::Values("lowlight", "overexposed", "coloured", "background"));

}  // namespace
}  // namespace sphere
