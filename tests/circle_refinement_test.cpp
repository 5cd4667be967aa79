#include "sphere/circle_refinement.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <vector>

#include <gtest/gtest.h>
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
  double median = 0, p95 = 0;   // px, centre error
  double mean_along_light = 0;  // px, median centre error projected on the light direction
  double median_radius = 0;     // px, |radius error|
  double mean_edge_offset = 0;  // px, mean signed radial offset of the edge points from truth
};

double Quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1) + 0.5)];
}

ErrorStats RefineTrials(const std::vector<RenderedTrial>& trials, EdgeLocator locator) {
  CircleRefiner::Options options;
  options.edge_locator = locator;
  CircleRefiner refiner(options);
  std::vector<double> errors, along, radius_errors;
  double bin_sum[8] = {};
  int bin_n[8] = {};
  // The same per radius band: the bias is a function of r as well as of the angle (at small r
  // the profile's inside side reaches the specular lobe).
  constexpr int kRadiusBands = 3;
  constexpr double kBandUpperPx[kRadiusBands - 1] = {12.0, 20.0};
  double band_sum[kRadiusBands][8] = {};
  int band_n[kRadiusBands][8] = {};
  for (const RenderedTrial& t : trials) {
    RefinedCircle fit;
    const bool ok = refiner.Refine(t.gray, t.seed, &fit);
    {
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
        int band = 0;
        while (band < kRadiusBands - 1 && t.truth.r >= kBandUpperPx[band]) ++band;
        band_sum[band][b] += res;
        ++band_n[band][b];
      }
    }
    const double ex = fit.circle.cx - t.truth.cx, ey = fit.circle.cy - t.truth.cy;
    errors.push_back(ok ? std::hypot(ex, ey) : 1e3);
    along.push_back(ex * t.light_x + ey * t.light_y);
    radius_errors.push_back(std::abs(fit.circle.r - t.truth.r));
  }
  ErrorStats st;
  {
    int count = 0;
    for (int b = 0; b < 8; ++b) {
      st.mean_edge_offset += bin_sum[b];
      count += bin_n[b];
    }
    st.mean_edge_offset /= std::max(1, count);
    std::printf("%s: mean radial edge error vs truth by angle from the light (deg), count\n",
                ToString(locator));
    for (int b = 0; b < 8; ++b) {
      std::printf("  %4d: %+.3f px (%d)\n", b * 45 - 180 + 22, bin_sum[b] / std::max(1, bin_n[b]),
                  bin_n[b]);
    }
    const char* band_names[kRadiusBands] = {"r < 12", "12 <= r < 20", "r >= 20"};
    for (int band = 0; band < kRadiusBands; ++band) {
      std::printf("  %-12s:", band_names[band]);
      for (int b = 0; b < 8; ++b) {
        std::printf(" %+.3f (%d)", band_sum[band][b] / std::max(1, band_n[band][b]),
                    band_n[band][b]);
      }
      std::printf("\n");
    }
  }
  st.median = Quantile(errors, 0.5);
  st.p95 = Quantile(errors, 0.95);
  st.mean_along_light = Quantile(along, 0.5);
  st.median_radius = Quantile(radius_errors, 0.5);
  return st;
}

// Clean renderer frames (no codec), seeds within 10 % of r. Measured: the plain gradient-peak
// edges sit inside the rim (the Lambert limb darkens steeply toward the rim, so the gradient
// maximum slides inward), most on the flanks where the diffuse term fades; the shaded-profile
// model puts them back on the rim, and its centre carries no bias along the light.
TEST(CircleRefinerTest, RendererShadingBiasMeasuredAndRemoved) {
  constexpr double kMinPlainInwardShiftPx = 0.05;
  constexpr double kMaxModelEdgeOffsetPx = 0.1;
  constexpr double kMaxModelBiasAlongLightPx = 0.05;
  constexpr double kSeedSpread = 0.1;
  const std::vector<RenderedTrial> trials = RenderTrials(12, 4, false, 3, kSeedSpread);
  const ErrorStats plain = RefineTrials(trials, EdgeLocator::kGradientPeak);
  const ErrorStats model = RefineTrials(trials, EdgeLocator::kShadedProfile);
  std::printf(
      "renderer, clean: edge offset plain %+.3f / model %+.3f px; centre bias toward light "
      "plain %+.3f / model %+.3f px; median centre error %.3f / %.3f px\n",
      plain.mean_edge_offset, model.mean_edge_offset, plain.mean_along_light,
      model.mean_along_light, plain.median, model.median);
  EXPECT_LT(plain.mean_edge_offset, -kMinPlainInwardShiftPx);
  EXPECT_LT(std::abs(model.mean_edge_offset), kMaxModelEdgeOffsetPx);
  EXPECT_LT(std::abs(model.mean_along_light), kMaxModelBiasAlongLightPx);
  EXPECT_LE(model.median, plain.median);
}

// Issue 4's single-gray-marker thresholds for the refinement alone, from seeds within 10 % of
// r (a tracker's prediction), through H.264. MarkerDetectorAcceptance runs the same in ROI mode.
TEST(CircleRefinerTest, RendererGrayMarkerH264) {
  constexpr double kMaxMedianCentreErrorPx = 0.25;
  constexpr double kMaxP95CentreErrorPx = 0.75;
  constexpr double kMaxMedianRadiusErrorPx = 0.3;
  constexpr double kSeedSpread = 0.1;
  const std::vector<RenderedTrial> trials = RenderTrials(16, 8, true, 4, kSeedSpread);
  const ErrorStats st = RefineTrials(trials, EdgeLocator::kShadedProfile);
  const ErrorStats plain = RefineTrials(trials, EdgeLocator::kGradientPeak);
  std::printf(
      "renderer, H.264: model median %.3f p95 %.3f radius %.3f px; plain median %.3f p95 "
      "%.3f radius %.3f px\n",
      st.median, st.p95, st.median_radius, plain.median, plain.p95, plain.median_radius);
  EXPECT_LE(st.median, kMaxMedianCentreErrorPx);
  EXPECT_LE(st.p95, kMaxP95CentreErrorPx);
  EXPECT_LE(st.median_radius, kMaxMedianRadiusErrorPx);
}

// The refinement contract: a seed off by 25 % of r in centre and radius still converges.
TEST(CircleRefinerTest, RendererFarSeedsConverge) {
  constexpr double kMaxMedianCentreErrorPx = 0.5;
  constexpr double kMinConvergedShare = 0.9;
  constexpr double kConvergedPx = 1.0;
  const std::vector<RenderedTrial> trials = RenderTrials(12, 4, false, 9, 0.25);
  CircleRefiner refiner{CircleRefiner::Options{}};
  std::vector<double> errors;
  int converged = 0;
  for (const RenderedTrial& t : trials) {
    RefinedCircle fit;
    const bool ok = refiner.Refine(t.gray, t.seed, &fit);
    const double e = ok ? std::hypot(fit.circle.cx - t.truth.cx, fit.circle.cy - t.truth.cy) : 1e3;
    errors.push_back(e);
    converged += e <= kConvergedPx;
  }
  const double share = static_cast<double>(converged) / static_cast<double>(trials.size());
  std::printf("far seeds: %.3f converged within %.1f px, median %.3f px\n", share, kConvergedPx,
              Quantile(errors, 0.5));
  EXPECT_GE(share, kMinConvergedShare);
  EXPECT_LE(Quantile(errors, 0.5), kMaxMedianCentreErrorPx);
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

// A tracker at 240 fps predicts a marker to a fraction of a pixel: that confidence must narrow
// the search, not make it fail. Before the band's floor, a centre sigma of 0.5 px gave the
// first pass fewer samples per ray than a gradient peak needs, every ray failed, and Refine
// returned false for r >= ~8 px (the detector then fell back to mask and Hough candidates).
// Clean renderer frames: on H.264 the tracked path (no shading correction under a radius
// prior) is measured at median 0.43 px on these seeds, against ~0.3 px without the prior.
TEST(CircleRefinerTest, ConfidentPriorRefines) {
  constexpr double kCentreSigmaPx = 0.5;
  constexpr double kRadiusSigmaShare = 0.08;  // MarkerDetector's prior_radius_sigma_ratio
  constexpr double kPriorOffsetXPx = 0.3, kPriorOffsetYPx = -0.2, kPriorRadiusRatio = 1.02;
  constexpr double kMaxMedianCentreErrorPx = 0.25;
  constexpr double kMaxP95CentreErrorPx = 0.75;
  const std::vector<RenderedTrial> trials = RenderTrials(12, 2, false, 3, 0.0);
  CircleRefiner refiner{CircleRefiner::Options{}};
  std::vector<double> errors;
  int failures = 0;
  for (const RenderedTrial& t : trials) {
    const Circle prior{t.truth.cx + kPriorOffsetXPx, t.truth.cy + kPriorOffsetYPx,
                       t.truth.r * kPriorRadiusRatio};
    RefinedCircle fit;
    const bool ok =
        refiner.Refine(t.gray, prior, kRadiusSigmaShare * prior.r, kCentreSigmaPx, &fit);
    failures += !ok;
    EXPECT_TRUE(ok) << "r=" << t.truth.r;
    errors.push_back(ok ? std::hypot(fit.circle.cx - t.truth.cx, fit.circle.cy - t.truth.cy) : 1e3);
  }
  const double median = Quantile(errors, 0.5), p95 = Quantile(errors, 0.95);
  std::printf("confident prior (sigma %.1f px): %d of %zu failed, median %.3f p95 %.3f px\n",
              kCentreSigmaPx, failures, trials.size(), median, p95);
  EXPECT_LE(median, kMaxMedianCentreErrorPx);
  EXPECT_LE(p95, kMaxP95CentreErrorPx);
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
  o = {};
  o.max_normal_angle_deg = 2;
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
