#include "sphere/circle_refinement.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "detector_renderer_trials.hpp"
#include "detector_test_scenes.hpp"
#include "sphere/synthetic_scene.hpp"

namespace sphere {
namespace {

using test_scenes::DrawnSphere;
using test_scenes::RenderedTrial;
using test_scenes::RenderTrials;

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
    if (std::getenv("FLAT")) s.ambient = 1.0;
    if (std::getenv("NOSHADOW")) s.shadow_strength = 0.0;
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
    if (std::getenv("DBG"))
      std::printf(
          "t%d r=%.1f seed=(%.1f %.1f %.1f) err=%.3f along=%.3f rr=%.3f sup=%.2f res=%.2f\n", t,
          s.circle.r, seed.cx - s.circle.cx, seed.cy - s.circle.cy, seed.r, errors.back(),
          along.back(), fit.circle.r - s.circle.r, fit.edge_support, fit.fit_residual_px);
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


double Spread() { return std::getenv("SPREAD") ? std::atof(std::getenv("SPREAD")) : 0.25; }

ErrorStats RefineTrials(const std::vector<RenderedTrial>& trials, EdgeLocator locator) {
  CircleRefiner::Options options;
  options.edge_locator = locator;
  CircleRefiner refiner(options);
  std::vector<double> errors, along, radius_errors;
  double bin_sum[8] = {};
  int bin_n[8] = {};
  for (const RenderedTrial& t : trials) {
    RefinedCircle fit;
    const double rs = std::getenv("RSIG") ? std::atof(std::getenv("RSIG")) * t.seed.r : 0.0;
    const bool ok = refiner.Refine(t.gray, t.seed, rs, &fit);
    if (std::getenv("DBGBINS")) {
      std::vector<cv::Point2d> pts;
      refiner.LastEdgePoints(&pts);
      for (const auto& p : pts) {
        const double dx = p.x - t.truth.cx, dy = p.y - t.truth.cy;
        const double res = std::hypot(dx, dy) - t.truth.r;
        if (std::abs(res) > 1.5) continue;
        double a = std::atan2(dy, dx) - std::atan2(t.light_y, t.light_x);
        while (a < -CV_PI) a += 2 * CV_PI;
        while (a >= CV_PI) a -= 2 * CV_PI;
        const int b = std::clamp(static_cast<int>((a + CV_PI) / (CV_PI / 4)), 0, 7);
        bin_sum[b] += res;
        ++bin_n[b];
      }
    }
    const double ex = fit.circle.cx - t.truth.cx, ey = fit.circle.cy - t.truth.cy;
    errors.push_back(ok ? std::hypot(ex, ey) : 1e3);
    along.push_back(ex * t.light_x + ey * t.light_y);
    radius_errors.push_back(std::abs(fit.circle.r - t.truth.r));
    if (std::getenv("DBG")) {
      std::printf("%s r=%.1f ok=%d err=%.3f along=%.3f dr=%.3f sup=%.2f res=%.2f\n",
                  ToString(locator), t.truth.r, ok, errors.back(), along.back(),
                  fit.circle.r - t.truth.r, fit.edge_support, fit.fit_residual_px);
      if (std::getenv("DBGIMG")) {
        const double zoom = 400.0 / (3.2 * t.truth.r);
        const cv::Rect box(static_cast<int>(t.truth.cx - 1.6 * t.truth.r),
                           static_cast<int>(t.truth.cy - 1.6 * t.truth.r),
                           static_cast<int>(3.2 * t.truth.r), static_cast<int>(3.2 * t.truth.r));
        const cv::Rect clipped = box & cv::Rect(0, 0, t.gray.cols, t.gray.rows);
        cv::Mat crop, big;
        t.gray(clipped).convertTo(crop, CV_32F, 1.0 / 255);
        cv::sqrt(crop, crop);
        crop.convertTo(crop, CV_8U, 255);
        cv::resize(crop, big, cv::Size(), zoom, zoom, cv::INTER_NEAREST);
        cv::cvtColor(big, big, cv::COLOR_GRAY2BGR);
        auto map = [&](double x, double y) {
          return cv::Point(static_cast<int>((x - clipped.x + 0.5) * zoom),
                           static_cast<int>((y - clipped.y + 0.5) * zoom));
        };
        auto draw = [&](const Circle& c, cv::Scalar col) {
          cv::circle(big, map(c.cx, c.cy), static_cast<int>(zoom * c.r), col, 1);
        };
        draw(t.truth, cv::Scalar(0, 255, 0));
        draw(fit.circle, cv::Scalar(0, 0, 255));
        std::vector<cv::Point2d> pts;
        refiner.LastEdgePoints(&pts);
        for (const auto& p : pts) cv::circle(big, map(p.x, p.y), 2, cv::Scalar(255, 0, 255), -1);
        static int k = 0;
        cv::imwrite("/tmp/trial_" + std::to_string(k++) + ".png", big);
      }
    }
  }
  if (std::getenv("DBGBINS")) {
    std::printf("%s: mean radial edge error vs truth by angle from the light (deg), count\n",
                ToString(locator));
    for (int b = 0; b < 8; ++b) {
      std::printf("  %4d: %+.3f px (%d)\n", b * 45 - 180 + 22, bin_sum[b] / std::max(1, bin_n[b]),
                  bin_n[b]);
    }
  }
  ErrorStats st;
  st.median = Quantile(errors, 0.5);
  st.p95 = Quantile(errors, 0.95);
  st.mean_along_light = Quantile(along, 0.5);
  st.median_radius = Quantile(radius_errors, 0.5);
  return st;
}

TEST(CircleRefinerTest, RendererShadingBiasMeasuredAndRemoved) {
  // Clean frames (no codec): the plain gradient-peak fit's centre shifts toward the lit side.
  constexpr double kMinPlainBiasPx = 0.1;
  constexpr double kMaxModelBiasPx = 0.05;
  const std::vector<RenderedTrial> trials = RenderTrials(12, 4, false, 3, Spread());
  const ErrorStats plain = RefineTrials(trials, EdgeLocator::kGradientPeak);
  const ErrorStats model = RefineTrials(trials, EdgeLocator::kShadedProfile);
  std::printf(
      "renderer, clean: bias toward light plain %.3f px, model %.3f px; median error "
      "%.3f / %.3f px\n",
      plain.mean_along_light, model.mean_along_light, plain.median, model.median);
  EXPECT_GT(plain.mean_along_light, kMinPlainBiasPx);
  EXPECT_LT(std::abs(model.mean_along_light), kMaxModelBiasPx);
}

TEST(CircleRefinerTest, RendererGrayMarkerH264) {
  constexpr double kMaxMedianCentreErrorPx = 0.25;
  constexpr double kMaxP95CentreErrorPx = 0.75;
  constexpr double kMaxMedianRadiusErrorPx = 0.3;
  const std::vector<RenderedTrial> trials = RenderTrials(16, 8, !std::getenv("NOCODEC"), 4, Spread());
  const ErrorStats st = RefineTrials(trials, EdgeLocator::kShadedProfile);
  if (std::getenv("DBG")) {
    const ErrorStats p = RefineTrials(trials, EdgeLocator::kGradientPeak);
    std::printf("plain on H.264: median %.3f p95 %.3f bias %.3f radius %.3f px\n", p.median, p.p95,
                p.mean_along_light, p.median_radius);
  }
  std::printf("renderer, H.264: median %.3f p95 %.3f bias %.3f radius %.3f px\n", st.median, st.p95,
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
