// Issue 4's full-frame scene (6 gray markers and 10 coloured distractor balls at 848x480) and the
// detector configuration its acceptance test uses, shared by that test and detector_bench so the
// benchmark times what the acceptance checks.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/hsv_detector.hpp"
#include "sphere/marker_detector.hpp"
#include "sphere/synthetic_scene.hpp"
#include "sphere/types.hpp"

namespace sphere::testing {

inline synth::SceneOptions SixMarkersTenDistractorsScene(int frame_count) {
  synth::SceneOptions scene;
  scene.frame_count = frame_count;
  scene.seed = 5;
  scene.clutter.ball_count = 0;  // the distractors below are the only other balls
  cv::RNG rng(4);
  for (int i = 0; i < 6; ++i) {
    const Circle c{90.0 + 130.0 * i + rng.uniform(-10.0, 10.0), 140.0 + 200.0 * (i % 2),
                   rng.uniform(8.0, 20.0)};
    scene.markers.push_back(
        synth::MarkerSpec::Linear(i, c, {rng.uniform(-300.0, 300.0), rng.uniform(-300.0, 300.0)}));
  }
  const std::vector<cv::Vec3d> colours{
      {0.1, 0.2, 0.8}, {0.1, 0.7, 0.2}, {0.8, 0.3, 0.1}, {0.1, 0.6, 0.7}, {0.7, 0.1, 0.6}};
  for (int i = 0; i < 10; ++i) {
    synth::MarkerSpec d = synth::MarkerSpec::Static(
        100 + i,
        Circle{rng.uniform(40.0, 808.0), rng.uniform(40.0, 440.0), rng.uniform(8.0, 20.0)});
    d.albedo_bgr = colours[static_cast<std::size_t>(i) % colours.size()];
    scene.distractor_balls.push_back(d);
  }
  return scene;
}

// The signature "given": learned from the labelled markers of frame 0, as calibration does; the
// radius ranges and checks a calibration chooses for such a scene (the checks are off by default:
// see their Options).
inline MarkerDetector::Options SixMarkersTenDistractorsOptions(synth::SceneRenderer* renderer) {
  constexpr double kSignatureCoverage = 0.6;
  MarkerDetector::Options options;
  options.max_candidates = 20;
  cv::Mat first;
  std::vector<GroundTruthRow> rows;
  renderer->Render(0, &first, &rows);
  std::vector<Circle> discs;
  for (const GroundTruthRow& row : rows) discs.push_back(row.circle);
  options.hsv.signature = EstimateSignature({first}, {discs}, kSignatureCoverage);
  options.hsv.min_radius_px = 6;
  options.hsv.max_radius_px = 30;
  options.hough.min_radius_px = 6;
  options.hough.max_radius_px = 30;
  options.merged_blob_hough = true;
  options.min_shading_snr = MarkerDetector::Options::kShadingSnr;
  return options;
}

// How many visible markers have a candidate within `match_px` of their centre.
inline int CountFoundMarkers(const std::vector<GroundTruthRow>& truth,
                             const std::vector<CircleCandidate>& candidates, double match_px) {
  int found = 0;
  for (const GroundTruthRow& row : truth) {
    if (row.visible < 0.5) continue;
    for (const CircleCandidate& c : candidates) {
      if (std::hypot(c.circle.cx - row.circle.cx, c.circle.cy - row.circle.cy) <= match_px) {
        ++found;
        break;
      }
    }
  }
  return found;
}

// Candidates near no marker: farther than max(match_px, r/2) from every marker's centre.
inline int CountFalsePositives(const std::vector<GroundTruthRow>& truth,
                               const std::vector<CircleCandidate>& candidates, double match_px) {
  int false_positives = 0;
  for (const CircleCandidate& c : candidates) {
    bool matched = false;
    for (const GroundTruthRow& row : truth) {
      matched |= std::hypot(c.circle.cx - row.circle.cx, c.circle.cy - row.circle.cy) <=
                 std::max(match_px, 0.5 * row.circle.r);
    }
    false_positives += !matched;
  }
  return false_positives;
}

}  // namespace sphere::testing
