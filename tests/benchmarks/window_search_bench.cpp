// The two allocation-free searches of the engine's per-marker windows (issue 7) against the
// OpenCV calls they replace: the gradient Hough (GradientCircleFinder vs cv::HoughCircles, both
// through HoughDetector) and the look matching (NccMatcher vs cv::matchTemplate). Budget: the
// whole ROI path, these included, <= 0.25 ms per marker (design.md).
#include <benchmark/benchmark.h>

#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "../detector_test_scenes.hpp"
#include "sphere/hough_detector.hpp"
#include "sphere/internal/ncc_matcher.hpp"

namespace {

cv::Mat GrayScene(const sphere::Circle& sphere_circle) {
  cv::RNG rng(1);
  cv::Mat bgr;
  sphere::test_scenes::DrawClutter(&bgr, 848, 480, 70, false, &rng);
  sphere::test_scenes::DrawnSphere s;
  s.circle = sphere_circle;
  sphere::test_scenes::DrawShadedSphere(&bgr, s);
  sphere::test_scenes::Degrade(&bgr, 0.6, 2.0, &rng);
  cv::Mat gray;
  cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
  return gray;
}

// range(0): marker radius px; range(1): 0 cv::HoughCircles, 1 GradientCircleFinder.
void BM_RoiHough(benchmark::State& state) {
  const double r = static_cast<double>(state.range(0));
  const sphere::Circle truth{424.3, 240.6, r};
  const cv::Mat frame = GrayScene(truth);
  sphere::HoughDetector::Options o;
  o.allocation_free = state.range(1) == 1;
  sphere::HoughDetector hough(o);
  const int half = static_cast<int>(1.8 * r) + 6;  // the engine's window: 1.8 r and more
  const cv::Rect roi(static_cast<int>(truth.cx) - half, static_cast<int>(truth.cy) - half, 2 * half,
                     2 * half);
  std::vector<sphere::CircleCandidate> out;
  out.reserve(64);
  for (auto _ : state) {
    out.clear();
    hough.Detect(frame, roi, &out);
    benchmark::DoNotOptimize(out.data());
  }
  state.counters["circles"] = static_cast<double>(out.size());
  state.counters["budget_ms"] = 0.25;
}
BENCHMARK(BM_RoiHough)
    ->ArgsProduct({{6, 12, 20}, {0, 1}})
    ->ArgNames({"r", "own"})
    ->Unit(benchmark::kMicrosecond)
    ->Repetitions(5)
    ->ReportAggregatesOnly(true);

// range(0): marker radius px (look side 2 r + 1, window half 4 r as while the prediction is
// unreliable); range(1): 0 cv::matchTemplate, 1 NccMatcher.
void BM_LookMatch(benchmark::State& state) {
  const int r = static_cast<int>(state.range(0));
  const sphere::Circle truth{424.3, 240.6, static_cast<double>(r)};
  const cv::Mat frame = GrayScene(truth);
  const cv::Rect look(424 - r, 240 - r, 2 * r + 1, 2 * r + 1);
  const int half = 4 * r + r;
  const cv::Rect area(424 - half, 240 - half, 2 * half + 1, 2 * half + 1);
  const cv::Mat templ = frame(look).clone();
  sphere::internal::NccMatcher matcher;
  cv::Mat scores;
  const bool own = state.range(1) == 1;
  for (auto _ : state) {
    if (own) {
      matcher.Match(frame(area), templ, &scores);
    } else {
      cv::matchTemplate(frame(area), templ, scores, cv::TM_CCOEFF_NORMED);
    }
    benchmark::DoNotOptimize(scores.data);
  }
  state.counters["budget_ms"] = 0.25;
}
BENCHMARK(BM_LookMatch)
    ->ArgsProduct({{6, 12, 20}, {0, 1}})
    ->ArgNames({"r", "own"})
    ->Unit(benchmark::kMicrosecond)
    ->Repetitions(5)
    ->ReportAggregatesOnly(true);

}  // namespace
