// Detector speed against the budgets of issue 4: ROI detection + refinement <= 0.15 ms median
// for r <= 20 px; full-frame 848x480 <= 5 ms (BM_FullFrameSixMarkersTenDistractors).
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "../detector_test_scenes.hpp"
#include "../support/full_frame_scene.hpp"
#include "sphere/marker_detector.hpp"

namespace {

cv::Mat Scene(int width, int height, const std::vector<sphere::Circle>& circles) {
  cv::RNG rng(1);
  cv::Mat bgr;
  sphere::test_scenes::DrawClutter(&bgr, width, height, 60, true, &rng);
  for (const sphere::Circle& c : circles) {
    sphere::test_scenes::DrawnSphere s;
    s.circle = c;
    sphere::test_scenes::DrawShadedSphere(&bgr, s);
  }
  sphere::test_scenes::Degrade(&bgr, 0.6, 2.0, &rng);
  return bgr;
}

void BM_RoiDetectAndRefine(benchmark::State& state) {
  const double r = static_cast<double>(state.range(0));
  const sphere::Circle truth{424.3, 240.6, r};
  const cv::Mat frame = Scene(848, 480, {truth});
  sphere::MarkerDetector detector{sphere::MarkerDetector::Options{}};
  const int half = static_cast<int>(1.6 * r) + 6;
  const cv::Rect roi(static_cast<int>(truth.cx) - half, static_cast<int>(truth.cy) - half, 2 * half,
                     2 * half);
  std::vector<sphere::CircleCandidate> out;
  out.reserve(16);
  const sphere::Circle prior{truth.cx + 0.8, truth.cy - 0.6, r * 1.03};
  for (auto _ : state) {
    detector.Detect(frame, roi, prior, 2.0, &out);
    benchmark::DoNotOptimize(out.data());
  }
  state.counters["found"] = static_cast<double>(out.size());
  state.counters["score"] = out.empty() ? 0.0 : out[0].score;
  state.counters["edge_support"] = out.empty() ? 0.0 : out[0].edge_support;
  state.counters["colour"] = out.empty() ? 0.0 : out[0].colour_score;
  state.counters["budget_ms"] = 0.15;
}
BENCHMARK(BM_RoiDetectAndRefine)
    ->Arg(6)
    ->Arg(12)
    ->Arg(20)
    ->Unit(benchmark::kMillisecond)
    ->Repetitions(5)
    ->ReportAggregatesOnly(true);

// The slow path: a prior so far off (0.5 r, as after a missed frame) that the fit from it is
// rejected, so the mask (and Hough, unless a mask candidate settles it) runs.
void BM_RoiDetectFarPrior(benchmark::State& state) {
  const double r = static_cast<double>(state.range(0));
  const sphere::Circle truth{424.3, 240.6, r};
  const cv::Mat frame = Scene(848, 480, {truth});
  sphere::MarkerDetector detector{sphere::MarkerDetector::Options{}};
  const int half = static_cast<int>(1.6 * r) + 6;
  const cv::Rect roi(static_cast<int>(truth.cx) - half, static_cast<int>(truth.cy) - half, 2 * half,
                     2 * half);
  std::vector<sphere::CircleCandidate> out;
  out.reserve(16);
  const sphere::Circle prior{truth.cx + 0.4 * r, truth.cy - 0.3 * r, r * 1.03};
  for (auto _ : state) {
    detector.Detect(frame, roi, prior, 0.2 * r, &out);
    benchmark::DoNotOptimize(out.data());
  }
  state.counters["found"] = static_cast<double>(out.size());
  state.counters["error_px"] =
      out.empty() ? -1.0 : std::hypot(out[0].circle.cx - truth.cx, out[0].circle.cy - truth.cy);
  state.counters["budget_ms"] = 0.15;
}
BENCHMARK(BM_RoiDetectFarPrior)
    ->Arg(6)
    ->Arg(12)
    ->Arg(20)
    ->Unit(benchmark::kMillisecond)
    ->Repetitions(5)
    ->ReportAggregatesOnly(true);

// Issue 4's full-frame budget, timed on its acceptance scene and configuration
// (FullFrameSixMarkersTenDistractors: 6 gray markers, 10 coloured distractor balls, the
// signature learned from frame 0): each iteration detects one of its 8 rendered frames in turn.
// candidates_per_frame is how many it returns (max_candidates is 20); found_per_frame counts
// markers with a candidate within 1.5 px of the truth (of markers_per_frame visible);
// false_positives_per_frame, candidates near no marker (the acceptance allows 1).
void BM_FullFrameSixMarkersTenDistractors(benchmark::State& state) {
  constexpr int kFrames = 8;
  constexpr double kFoundWithinPx = 1.5;
  sphere::synth::SceneRenderer renderer(sphere::testing::SixMarkersTenDistractorsScene(kFrames));
  sphere::MarkerDetector detector(sphere::testing::SixMarkersTenDistractorsOptions(&renderer));
  std::vector<cv::Mat> frames(kFrames);
  std::vector<std::vector<sphere::GroundTruthRow>> truth(kFrames);
  for (int f = 0; f < kFrames; ++f) renderer.Render(f, &frames[f], &truth[f]);
  std::vector<sphere::CircleCandidate> out;
  out.reserve(64);
  int frame = 0;
  for (auto _ : state) {
    detector.Detect(frames[frame], cv::Rect(0, 0, frames[frame].cols, frames[frame].rows),
                    std::nullopt, 0, &out);
    benchmark::DoNotOptimize(out.data());
    frame = (frame + 1) % kFrames;
  }
  int found = 0, visible = 0, false_positives = 0, candidates = 0;
  for (int f = 0; f < kFrames; ++f) {
    detector.Detect(frames[f], cv::Rect(0, 0, frames[f].cols, frames[f].rows), std::nullopt, 0,
                    &out);
    candidates += static_cast<int>(out.size());
    for (const sphere::GroundTruthRow& row : truth[f]) visible += row.visible >= 0.5;
    found += sphere::testing::CountFoundMarkers(truth[f], out, kFoundWithinPx);
    false_positives += sphere::testing::CountFalsePositives(truth[f], out, kFoundWithinPx);
  }
  state.counters["markers_per_frame"] = static_cast<double>(visible) / kFrames;
  state.counters["candidates_per_frame"] = static_cast<double>(candidates) / kFrames;
  state.counters["found_per_frame"] = static_cast<double>(found) / kFrames;
  state.counters["false_positives_per_frame"] = static_cast<double>(false_positives) / kFrames;
  state.counters["budget_ms"] = 5.0;
}
BENCHMARK(BM_FullFrameSixMarkersTenDistractors)
    ->Unit(benchmark::kMillisecond)
    ->Repetitions(5)
    ->ReportAggregatesOnly(true);

// What a user meets with no signature given (the tracker without a calibration: the default gray
// signature and options): a full-frame search of gray markers on gray clutter. The markers merge
// with the clutter's mask into one component and the refined candidates are used up by clutter
// blobs first, so this row times that frame's cost but finds no marker (markers_found counts
// candidates within 1.5 px of a drawn marker; candidates is how many were returned); issue 4's
// budget is timed on its acceptance scene above.
void BM_FullFrame848x480(benchmark::State& state) {
  std::vector<sphere::Circle> circles;
  for (int i = 0; i < 6; ++i)
    circles.push_back({100.0 + 120 * i, 120.0 + 40 * (i % 3), 10.0 + 2 * i});
  const cv::Mat frame = Scene(848, 480, circles);
  sphere::MarkerDetector::Options options;
  options.max_candidates = 10;
  options.source = static_cast<sphere::DetectorSource>(state.range(0));
  // Arg 2 (kBoth) also runs Hough, which full_frame_hough = false skips in full frame.
  options.full_frame_hough = state.range(1) != 0;
  sphere::MarkerDetector detector(options);
  std::vector<sphere::CircleCandidate> out;
  out.reserve(64);
  for (auto _ : state) {
    detector.Detect(frame, cv::Rect(0, 0, frame.cols, frame.rows), std::nullopt, 0, &out);
    benchmark::DoNotOptimize(out.data());
  }
  int markers_found = 0;
  for (const sphere::Circle& c : circles) {
    for (const sphere::CircleCandidate& k : out) {
      if (std::hypot(k.circle.cx - c.cx, k.circle.cy - c.cy) <= 1.5) {
        ++markers_found;
        break;
      }
    }
  }
  state.counters["candidates"] = static_cast<double>(out.size());
  state.counters["markers_found"] = markers_found;
  state.counters["budget_ms"] = 5.0;
}
BENCHMARK(BM_FullFrame848x480)
    ->Args({0, 0})
    ->Args({2, 0})
    ->Args({2, 1})
    ->Unit(benchmark::kMillisecond)
    ->Repetitions(5)
    ->ReportAggregatesOnly(true);

}  // namespace

namespace {
void BM_RefineOnly(benchmark::State& state) {
  const double r = static_cast<double>(state.range(0));
  const sphere::Circle truth{60.3, 60.6, r};
  const cv::Mat frame = Scene(120, 120, {truth});
  cv::Mat gray;
  cv::cvtColor(frame, gray, cv::COLOR_BGR2GRAY);
  sphere::CircleRefiner refiner{sphere::CircleRefiner::Options{}};
  sphere::RefinedCircle out;
  const sphere::Circle seed{truth.cx + 0.8, truth.cy - 0.6, r * 1.03};
  for (auto _ : state) {
    benchmark::DoNotOptimize(refiner.Refine(gray, seed, &out));
  }
}
BENCHMARK(BM_RefineOnly)->Arg(6)->Arg(20)->Arg(45)->Unit(benchmark::kMicrosecond);
}  // namespace
