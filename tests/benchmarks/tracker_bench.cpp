// Speed of the trackers and the filter, against the budgets of issue 5:
//   a MarkerTracker step per marker <= 0.15 ms median at r <= 20 px;
//   Kalman predict + update <= 1 us.
// Run with --benchmark_repetitions=9 --benchmark_report_aggregates_only=true for medians.
#include <cmath>
#include <cstdlib>
#include <vector>

#include <benchmark/benchmark.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/tracking.hpp>

#include "sphere/kalman_filter.hpp"
#include "sphere/kcf_tracker.hpp"
#include "sphere/marker_tracker.hpp"
#include "sphere/point_tracker.hpp"

namespace sphere {
namespace {

constexpr double kTrackerBudgetMs = 0.15;
constexpr double kKalmanBudgetUs = 1.0;

// Two 848x480 frames of a shaded ball over texture, the second moved by (1.5, -0.8) px and
// grown by 1 %: alternating them is a steady-state tracking step without rendering costs.
struct Frames {
  std::vector<cv::Mat> frames;
  std::vector<Circle> circles;
};

Frames MakeFrames(double radius_px, bool colour) {
  cv::Mat noise(480, 848, CV_32F);
  cv::RNG rng(7);
  rng.fill(noise, cv::RNG::NORMAL, 90.0, 75.0);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 3.0);
  cv::Mat background;
  noise.convertTo(background, CV_8U);
  Frames out;
  const Circle a{424.3, 240.6, radius_px}, b{425.8, 239.8, radius_px * 1.01};
  for (const Circle& c : {a, b}) {
    cv::Mat f = background.clone();
    for (int y = static_cast<int>(c.cy - c.r - 2); y <= static_cast<int>(c.cy + c.r + 2); ++y) {
      for (int x = static_cast<int>(c.cx - c.r - 2); x <= static_cast<int>(c.cx + c.r + 2); ++x) {
        const double d = std::hypot(x - c.cx, y - c.cy);
        const double cover = std::clamp(c.r - d + 0.5, 0.0, 1.0);
        const double shade = 120.0 + 100.0 * std::max(0.0, 1.0 - d / c.r);
        auto& p = f.at<unsigned char>(y, x);
        p = cv::saturate_cast<unsigned char>(cover * shade + (1.0 - cover) * p);
      }
    }
    if (colour) cv::cvtColor(f, f, cv::COLOR_GRAY2BGR);
    out.frames.push_back(f);
    out.circles.push_back(c);
  }
  return out;
}

// OpenCV's own thread pool costs more than it saves on patches this small (and the engine runs
// one tracking thread); SPHERE_BENCH_CV_THREADS=N keeps N threads to compare.
const bool kSingleThreaded = [] {
  const char* n = std::getenv("SPHERE_BENCH_CV_THREADS");
  cv::setNumThreads(n != nullptr ? std::atoi(n) : 1);
  return true;
}();

void BM_KalmanPredictUpdate(benchmark::State& state) {
  KalmanFilter filter;
  filter.Init(CircleMeasurement{Circle{100, 100, 10}}, 0.0);
  double t = 0.0;
  CircleMeasurement m{Circle{100, 100, 10}, 0.4, 0.3};
  for (auto _ : state) {
    t += 1.0 / 240.0;
    m.circle.cx += 0.5;
    filter.Predict(t);
    filter.Update(m);
    benchmark::DoNotOptimize(filter.state());
  }
  state.counters["budget_us"] = kKalmanBudgetUs;
}
BENCHMARK(BM_KalmanPredictUpdate);

void BM_KalmanPredictGateUpdate(benchmark::State& state) {
  KalmanFilter filter;
  filter.Init(CircleMeasurement{Circle{100, 100, 10}}, 0.0);
  double t = 0.0;
  CircleMeasurement m{Circle{100, 100, 10}, 0.4, 0.3};
  for (auto _ : state) {
    t += 1.0 / 240.0;
    m.circle.cx += 0.5;
    filter.Predict(t);
    benchmark::DoNotOptimize(filter.Gate(m));
    filter.Update(m);
    benchmark::DoNotOptimize(filter.PositionSigmaPx());
  }
  state.counters["budget_us"] = kKalmanBudgetUs;
}
BENCHMARK(BM_KalmanPredictGateUpdate);

// state.range(0): radius px; state.range(1): 1 = BGR frames (as the engine gets), 0 = gray.
void BM_MarkerTrackerStep(benchmark::State& state) {
  const Frames f = MakeFrames(static_cast<double>(state.range(0)), state.range(1) != 0);
  MarkerTracker tracker;
  tracker.Init(f.frames[0], f.circles[0]);
  std::size_t i = 1;
  for (auto _ : state) {
    const TrackResult r = tracker.Update(f.frames[i]);
    benchmark::DoNotOptimize(r.estimate);
    i ^= 1u;
  }
  state.counters["budget_ms"] = kTrackerBudgetMs;
}
BENCHMARK(BM_MarkerTrackerStep)
    ->ArgsProduct({{7, 12, 20, 42}, {0, 1}})
    ->ArgNames({"r", "bgr"})
    ->Unit(benchmark::kMillisecond);

// The engine's pattern: track, then re-seed on the detected circle, every frame.
void BM_MarkerTrackerStepWithReseed(benchmark::State& state) {
  const Frames f = MakeFrames(static_cast<double>(state.range(0)), true);
  MarkerTracker tracker;
  tracker.Init(f.frames[0], f.circles[0]);
  std::size_t i = 1;
  for (auto _ : state) {
    const TrackResult r = tracker.Update(f.frames[i]);
    tracker.Reseed(f.frames[i], f.circles[i]);
    benchmark::DoNotOptimize(r.estimate);
    i ^= 1u;
  }
  state.counters["budget_ms"] = kTrackerBudgetMs;
}
BENCHMARK(BM_MarkerTrackerStepWithReseed)->Arg(20)->ArgName("r")->Unit(benchmark::kMillisecond);

void BM_KcfUpdate(benchmark::State& state) {
  const Frames f = MakeFrames(static_cast<double>(state.range(0)), false);
  KcfTracker kcf;
  kcf.Init(f.frames[0], f.circles[0]);
  std::size_t i = 1;
  cv::Point2d c(f.circles[0].cx, f.circles[0].cy);
  for (auto _ : state) {
    const KcfResult r = kcf.Update(f.frames[i], c);
    benchmark::DoNotOptimize(r.centre);
    i ^= 1u;
  }
}
BENCHMARK(BM_KcfUpdate)->Arg(20)->ArgName("r")->Unit(benchmark::kMillisecond);

void BM_PointTrackerUpdate(benchmark::State& state) {
  const Frames f = MakeFrames(static_cast<double>(state.range(0)), false);
  PointTracker::Options o;
  if (const char* v = std::getenv("LEVELS")) o.pyramid_levels = std::atoi(v);
  if (const char* v = std::getenv("WIN")) o.window_size = std::atoi(v);
  if (const char* v = std::getenv("NIN")) o.inner_points = std::atoi(v);
  if (const char* v = std::getenv("FADE")) o.background_fade_start = std::atof(v);
  PointTracker points(o);
  points.Init(f.frames[0], f.circles[0]);
  std::size_t i = 1;
  for (auto _ : state) {
    const PointTrackResult r = points.Update(f.frames[i]);
    benchmark::DoNotOptimize(r.circle);
    i ^= 1u;
  }
}
BENCHMARK(BM_PointTrackerUpdate)->Arg(20)->ArgName("r")->Unit(benchmark::kMillisecond);

// OpenCV's KCF on the same frames, for the report's comparison.
void BM_OpenCvTrackerKcfUpdate(benchmark::State& state) {
  const Frames f = MakeFrames(static_cast<double>(state.range(0)), true);
  cv::Ptr<cv::TrackerKCF> kcf = cv::TrackerKCF::create();
  const Circle& c = f.circles[0];
  kcf->init(f.frames[0],
            cv::Rect(cvRound(c.cx - c.r), cvRound(c.cy - c.r), cvRound(2 * c.r), cvRound(2 * c.r)));
  std::size_t i = 1;
  cv::Rect box;
  for (auto _ : state) {
    benchmark::DoNotOptimize(kcf->update(f.frames[i], box));
    i ^= 1u;
  }
}
BENCHMARK(BM_OpenCvTrackerKcfUpdate)->Arg(20)->ArgName("r")->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace sphere
