// Own KCF (Henriques et al. 2015): sub-pixel translation on a moving ball, the PSR confidence,
// the radius-normalised template, and bad input.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "sphere/internal/real_fft2d.hpp"
#include "sphere/kcf_tracker.hpp"
#include "tracking_test_scene.hpp"

namespace sphere {
namespace {

constexpr double kMaxMedianCentreErrorPx = 0.25;
constexpr double kMaxCentreErrorPx = 1.0;
constexpr double kMinPsrOnTarget = 8.0;
// Float FFTs of a 32x32 image of unit-variance values: agreement to float rounding.
constexpr double kMaxFftRelativeError = 1e-5;

double Median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// The hand-written half-spectrum FFT against cv::dft: the same columns 0..n/2, and the inverse
// gives the image back.
TEST(RealFft2d, MatchesCvDftAndInvertsExactly) {
  for (const int n : {16, 32, 64}) {
    cv::Mat image(n, n, CV_32F);
    cv::RNG rng(static_cast<std::uint64_t>(n));
    rng.fill(image, cv::RNG::NORMAL, 0.0, 1.0);
    internal::RealFft2d fft(n);
    cv::Mat half, full, back;
    fft.Forward(image, &half);
    cv::dft(image, full, cv::DFT_COMPLEX_OUTPUT);
    const double scale = cv::norm(full, cv::NORM_INF);
    EXPECT_LE(cv::norm(half, full.colRange(0, n / 2 + 1), cv::NORM_INF),
              kMaxFftRelativeError * scale)
        << "n " << n;
    EXPECT_NEAR(fft.FullSpectrumEnergy(half), cv::norm(full, cv::NORM_L2SQR),
                kMaxFftRelativeError * cv::norm(full, cv::NORM_L2SQR));
    fft.Inverse(half, &back);
    EXPECT_LE(cv::norm(back, image, cv::NORM_INF), kMaxFftRelativeError * 10.0) << "n " << n;
  }
  EXPECT_THROW(internal::RealFft2d(24), std::invalid_argument);
}

// A zero-padded image's transform told where its zero rows start, and an inverse asked for
// its first rows only (what NccMatcher does), give the full transforms' values bit for bit:
// they skip work, not arithmetic, so the engine's output does not move.
TEST(RealFft2d, SkippingZeroRowsAndUnneededRowsChangesNoValue) {
  constexpr int kSide = 64;
  internal::RealFft2d fft(kSide);
  for (const int rows : {1, 7, 25, 40, 63, 64}) {
    cv::Mat image = cv::Mat::zeros(kSide, kSide, CV_32F);
    cv::RNG rng(static_cast<std::uint64_t>(rows));
    rng.fill(image.rowRange(0, rows).colRange(0, 50), cv::RNG::NORMAL, 0.0, 1.0);
    cv::Mat full, pruned, full_back, pruned_back;
    fft.Forward(image, &full);
    fft.Forward(image, &pruned, rows);
    // Compared as values: -0 == +0 (the skipped transforms of zero rows are +0).
    EXPECT_EQ(cv::countNonZero(full.reshape(1) != pruned.reshape(1)), 0) << "rows " << rows;
    fft.Inverse(full, &full_back);
    fft.Inverse(full, &pruned_back, rows);
    EXPECT_EQ(cv::countNonZero(full_back.rowRange(0, rows) != pruned_back.rowRange(0, rows)), 0)
        << "rows " << rows;
  }
}

TEST(KcfTracker, FollowsAMovingBallToSubPixelAccuracy) {
  const cv::Mat background = testing::MakeBackground({320, 240}, 3);
  KcfTracker kcf;
  Circle truth{80.3, 100.6, 11.0};
  kcf.Init(testing::DrawBall(background, truth), truth);
  std::vector<double> errors;
  double min_psr = 1e9;
  cv::Point2d estimate(truth.cx, truth.cy);
  for (int i = 1; i <= 60; ++i) {
    truth.cx += 2.37;  // px per frame, not a whole number of cells
    truth.cy += 0.81 * std::sin(i * 0.2);
    const KcfResult r = kcf.Update(testing::DrawBall(background, truth), estimate);
    ASSERT_FALSE(r.lost) << "frame " << i << " psr " << r.psr;
    estimate = r.centre;
    errors.push_back(std::hypot(r.centre.x - truth.cx, r.centre.y - truth.cy));
    min_psr = std::min(min_psr, r.psr);
  }
  const double median = Median(errors);
  const double worst = *std::max_element(errors.begin(), errors.end());
  std::printf("KCF centre error: median %.3f px, max %.3f px, min PSR %.1f\n", median, worst,
              min_psr);
  EXPECT_LE(median, kMaxMedianCentreErrorPx);
  EXPECT_LE(worst, kMaxCentreErrorPx);
  EXPECT_GE(min_psr, kMinPsrOnTarget);
}

TEST(KcfTracker, FindsAnOffsetMarkerFromAShiftedSearchCentre) {
  // Sign and scale of the displacement: the search starts 4 px left and 3 px above the ball.
  const cv::Mat background = testing::MakeBackground({200, 200}, 5);
  const Circle truth{100.0, 90.0, 15.0};
  const cv::Mat frame = testing::DrawBall(background, truth);
  KcfTracker kcf;
  kcf.Init(frame, truth);
  const KcfResult r = kcf.Detect(frame, {96.0, 87.0});
  ASSERT_FALSE(r.lost);
  EXPECT_NEAR(r.centre.x, truth.cx, kMaxCentreErrorPx);
  EXPECT_NEAR(r.centre.y, truth.cy, kMaxCentreErrorPx);
}

TEST(KcfTracker, ReportsLostWhenTheMarkerIsGone) {
  const cv::Mat background = testing::MakeBackground({200, 200}, 9);
  const Circle truth{100.0, 100.0, 12.0};
  KcfTracker kcf;
  kcf.Init(testing::DrawBall(background, truth), truth);
  const KcfResult on = kcf.Detect(testing::DrawBall(background, truth), {100.0, 100.0});
  const KcfResult off = kcf.Detect(background, {100.0, 100.0});
  std::printf("PSR with the marker %.1f (peak %.3f), without %.1f (peak %.3f)\n", on.psr, on.peak,
              off.psr, off.peak);
  EXPECT_FALSE(on.lost);
  EXPECT_TRUE(off.lost);
  EXPECT_GT(on.psr, off.psr);
}

TEST(KcfTracker, TemplateFollowsTheRadius) {
  // After set_radius_px the template is resampled at the new scale, so a ball twice as large
  // is still found where it is.
  const cv::Mat background = testing::MakeBackground({300, 300}, 13);
  KcfTracker kcf;
  const Circle small{150.0, 150.0, 10.0};
  kcf.Init(testing::DrawBall(background, small), small);
  const Circle big{152.0, 149.0, 20.0};
  kcf.set_radius_px(big.r);
  const KcfResult r = kcf.Detect(testing::DrawBall(background, big), {150.0, 150.0});
  ASSERT_FALSE(r.lost);
  EXPECT_NEAR(r.centre.x, big.cx, kMaxCentreErrorPx);
  EXPECT_NEAR(r.centre.y, big.cy, kMaxCentreErrorPx);
}

TEST(KcfTracker, AcceptsColourFrames) {
  const cv::Mat background = testing::MakeBackground({200, 200}, 17);
  const Circle truth{90.0, 110.0, 12.0};
  cv::Mat bgr;
  cv::cvtColor(testing::DrawBall(background, truth), bgr, cv::COLOR_GRAY2BGR);
  KcfTracker kcf;
  kcf.Init(bgr, truth);
  const KcfResult r = kcf.Detect(bgr, {92.0, 108.0});
  ASSERT_FALSE(r.lost);
  EXPECT_NEAR(r.centre.x, truth.cx, kMaxCentreErrorPx);
}

TEST(KcfTracker, InitRejectsAnEmptyBoxOrOneOutsideTheFrame) {
  const cv::Mat frame = testing::MakeBackground({100, 80}, 1);
  KcfTracker kcf;
  EXPECT_THROW(kcf.Init(frame, Circle{50, 40, 0.0}), std::invalid_argument);
  EXPECT_THROW(kcf.Init(frame, Circle{50, 40, std::nan("")}), std::invalid_argument);
  EXPECT_THROW(kcf.Init(frame, Circle{-20, 40, 5.0}), std::invalid_argument);
  EXPECT_THROW(kcf.Init(frame, Circle{50, 200, 5.0}), std::invalid_argument);
  EXPECT_THROW(kcf.Init(cv::Mat(), Circle{50, 40, 5.0}), std::invalid_argument);
  EXPECT_FALSE(kcf.initialized());
  EXPECT_TRUE(kcf.Update(frame, {50, 40}).lost);
}

TEST(KcfTracker, OptionsNameTheBadField) {
  KcfTracker::Options o;
  o.template_size = 48;
  try {
    KcfTracker kcf(o);
    FAIL() << "template_size 48 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("template_size"));
  }
  o = {};
  o.lambda = 0.0;
  EXPECT_THROW(KcfTracker{o}, std::invalid_argument);
  o = {};
  o.interp_factor = 1.5;
  EXPECT_THROW(KcfTracker{o}, std::invalid_argument);
}

}  // namespace
}  // namespace sphere
