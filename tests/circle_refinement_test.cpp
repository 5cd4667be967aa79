#include "sphere/circle_refinement.hpp"

#include <algorithm>
#include <cstdlib>
#include <cmath>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "detector_test_scenes.hpp"

namespace sphere {
namespace {

using test_scenes::DrawnSphere;

struct ErrorStats {
  double median = 0, p95 = 0, mean_along_light = 0, median_radius = 0;
};

double Quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1) + 0.5)];
}

// Refines `trials` drawn spheres (seeded) with `locator`, perturbing the seed circle.
ErrorStats RunDrawn(EdgeLocator locator, int trials, double noise, bool clutter,
                    std::uint64_t seed) {
  CircleRefiner::Options options;
  options.edge_locator = locator;
  CircleRefiner refiner(options);
  cv::RNG rng(seed);
  std::vector<double> errors, along, radius_errors;
  cv::Mat bgr, gray;
  for (int t = 0; t < trials; ++t) {
    DrawnSphere s;
    s.circle.r = rng.uniform(6.0, 30.0);
    const int size = static_cast<int>(4 * s.circle.r) + 20;
    s.circle.cx = size / 2.0 + rng.uniform(-0.5, 0.5);
    s.circle.cy = size / 2.0 + rng.uniform(-0.5, 0.5);
    const double angle = rng.uniform(0.0, 2 * CV_PI);
    s.light = cv::Vec3d(0.85 * std::cos(angle), 0.85 * std::sin(angle), 0.5);
    if (clutter) {
      test_scenes::DrawClutter(&bgr, size, size, 110, false, &rng);
    } else {
      bgr.create(size, size, CV_8UC3);
      bgr.setTo(cv::Scalar(100, 100, 100));
    }
    test_scenes::DrawShadedSphere(&bgr, s);
    test_scenes::Degrade(&bgr, 0.6, noise, &rng);
    cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
    Circle seed = s.circle;
    seed.cx += rng.uniform(-0.2, 0.2) * s.circle.r;
    seed.cy += rng.uniform(-0.2, 0.2) * s.circle.r;
    seed.r *= rng.uniform(0.8, 1.2);
    RefinedCircle fit;
    if (!refiner.Refine(gray, seed, &fit)) {
      errors.push_back(1e3);
      continue;
    }
    const double ex = fit.circle.cx - s.circle.cx, ey = fit.circle.cy - s.circle.cy;
    errors.push_back(std::hypot(ex, ey));
    // Unit in-plane light direction: positive = toward the lit side.
    along.push_back((ex * std::cos(angle) + ey * std::sin(angle)));
    if (std::getenv("DBG")) std::printf("t%d r=%.1f seed=(%.1f %.1f %.1f) err=%.3f along=%.3f rr=%.3f sup=%.2f res=%.2f\n", t, s.circle.r, seed.cx - s.circle.cx, seed.cy - s.circle.cy, seed.r, errors.back(), along.back(), fit.circle.r - s.circle.r, fit.edge_support, fit.fit_residual_px);
    radius_errors.push_back(std::abs(fit.circle.r - s.circle.r));
  }
  ErrorStats st;
  st.median = Quantile(errors, 0.5);
  st.p95 = Quantile(errors, 0.95);
  double sum = 0;
  for (double a : along) sum += a;
  st.mean_along_light = along.empty() ? 0 : sum / static_cast<double>(along.size());
  st.median_radius = radius_errors.empty() ? 1e3 : Quantile(radius_errors, 0.5);
  return st;
}

TEST(CircleRefinerTest, MeasuresThenRemovesTheShadingBiasOnCleanFrames) {
  // The plain gradient-peak edge fit is pulled toward the lit side: measure it, then require
  // the photometric edge model to remove most of it.
  constexpr double kMinPlainBiasPx = 0.1;
  constexpr double kMaxModelBiasPx = 0.06;
  const ErrorStats plain = RunDrawn(EdgeLocator::kGradientPeak, 60, 0.0, false, 7);
  const ErrorStats model = RunDrawn(EdgeLocator::kShadedProfile, 60, 0.0, false, 7);
  std::printf("bias toward light: plain %.3f px, model %.3f px; median error %.3f / %.3f px\n",
              plain.mean_along_light, model.mean_along_light, plain.median, model.median);
  EXPECT_GT(plain.mean_along_light, kMinPlainBiasPx);
  EXPECT_LT(std::abs(model.mean_along_light), kMaxModelBiasPx);
}

TEST(CircleRefinerTest, SubPixelOnNoisyClutter) {
  constexpr double kMaxMedianCentreErrorPx = 0.25;
  constexpr double kMaxP95CentreErrorPx = 0.75;
  constexpr double kMaxMedianRadiusErrorPx = 0.3;
  const ErrorStats st = RunDrawn(EdgeLocator::kShadedProfile, 80, 4.0, true, 11);
  std::printf("clutter+noise: median %.3f p95 %.3f bias %.3f radius %.3f px\n", st.median, st.p95,
              st.mean_along_light, st.median_radius);
  EXPECT_LT(st.median, kMaxMedianCentreErrorPx);
  EXPECT_LT(st.p95, kMaxP95CentreErrorPx);
  EXPECT_LT(st.median_radius, kMaxMedianRadiusErrorPx);
}

TEST(CircleRefinerTest, HalfOccludedMarker) {
  constexpr double kMaxCentreErrorPx = 1.0;
  CircleRefiner refiner{CircleRefiner::Options{}};
  cv::RNG rng(5);
  for (int t = 0; t < 10; ++t) {
    cv::Mat bgr(120, 120, CV_8UC3, cv::Scalar(90, 90, 90));
    DrawnSphere s;
    s.circle = {60.3, 59.6, rng.uniform(10.0, 30.0)};
    test_scenes::DrawShadedSphere(&bgr, s);
    // An occluder covers the right half (a straight edge through the centre plus a margin).
    const int cut = static_cast<int>(std::lround(s.circle.cx + 0.05 * s.circle.r));
    cv::rectangle(bgr, cv::Point(cut, 0), cv::Point(119, 119), cv::Scalar(40, 40, 40), cv::FILLED);
    test_scenes::Degrade(&bgr, 0.6, 3.0, &rng);
    cv::Mat gray;
    cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
    Circle seed{s.circle.cx - 0.3 * s.circle.r, s.circle.cy + 0.1 * s.circle.r, s.circle.r * 0.8};
    RefinedCircle fit;
    ASSERT_TRUE(refiner.Refine(gray, seed, &fit)) << "trial " << t;
    EXPECT_LT(std::hypot(fit.circle.cx - s.circle.cx, fit.circle.cy - s.circle.cy),
              kMaxCentreErrorPx)
        << "trial " << t << " r=" << s.circle.r;
  }
}

TEST(CircleRefinerTest, FailsWithoutACircle) {
  CircleRefiner refiner{CircleRefiner::Options{}};
  cv::Mat flat(80, 80, CV_8UC1, cv::Scalar(100));
  RefinedCircle fit;
  EXPECT_FALSE(refiner.Refine(flat, Circle{40, 40, 10}, &fit));
}

TEST(CircleRefinerTest, RejectsBadOptions) {
  CircleRefiner::Options o;
  o.radial_samples = 4;
  EXPECT_THROW(CircleRefiner{o}, std::invalid_argument);
  o = {};
  o.search_band = 0;
  EXPECT_THROW(CircleRefiner{o}, std::invalid_argument);
  o = {};
  o.psf_sigma_px = -1;
  EXPECT_THROW(CircleRefiner{o}, std::invalid_argument);
}

TEST(CircleRefinerTest, EdgeLocatorSpellingRoundTrips) {
  for (EdgeLocator e : {EdgeLocator::kGradientPeak, EdgeLocator::kShadedProfile}) {
    EXPECT_EQ(EdgeLocatorFromString(ToString(e)), e);
  }
  EXPECT_EQ(EdgeLocatorFromString("peak"), std::nullopt);
}

}  // namespace
}  // namespace sphere
