#include "sphere/hough_detector.hpp"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "detector_test_scenes.hpp"

namespace sphere {
namespace {

TEST(HoughDetectorTest, MethodSpellingRoundTrips) {
  for (HoughMethod m : {HoughMethod::kGradient, HoughMethod::kGradientAlt}) {
    EXPECT_EQ(HoughMethodFromString(ToString(m)), m);
  }
  EXPECT_EQ(HoughMethodFromString("alt"), std::nullopt);
}

TEST(HoughDetectorTest, RejectsBadOptionsAndInput) {
  HoughDetector::Options o;
  o.min_radius_px = 20;
  o.max_radius_px = 5;
  EXPECT_THROW(HoughDetector{o}, std::invalid_argument);
  o = {};
  o.dp = 0.5;
  EXPECT_THROW(HoughDetector{o}, std::invalid_argument);
  o = {};
  o.alt_perfectness = 1.5;
  EXPECT_THROW(HoughDetector{o}, std::invalid_argument);
  HoughDetector d{HoughDetector::Options{}};
  std::vector<CircleCandidate> out;
  EXPECT_THROW(d.Detect(cv::Mat(), cv::Rect(0, 0, 4, 4), &out), std::invalid_argument);
  const cv::Mat frame(50, 50, CV_8UC1, cv::Scalar(0));
  EXPECT_THROW(d.Detect(frame, cv::Rect(40, 40, 20, 20), &out), std::invalid_argument);
}

TEST(HoughDetectorTest, BothMethodsFindShadedSpheres) {
  // Hough seeds the refinement, whose contract is a seed within 0.5 r; shading pulls Hough's
  // centre toward the lit side, so ask for a third of that.
  constexpr double kMaxCentreErrorRadii = 0.3;
  cv::RNG rng(3);
  cv::Mat bgr;
  test_scenes::DrawClutter(&bgr, 320, 200, 80, false, &rng);
  const std::vector<Circle> truth{{70.4, 60.2, 14}, {200.7, 120.1, 25}, {270.2, 50.5, 9}};
  for (const Circle& c : truth) {
    test_scenes::DrawnSphere s;
    s.circle = c;
    test_scenes::DrawShadedSphere(&bgr, s);
  }
  test_scenes::Degrade(&bgr, 0.6, 2.0, &rng);
  cv::Mat bgra;
  cv::cvtColor(bgr, bgra, cv::COLOR_BGR2BGRA);
  for (HoughMethod method : {HoughMethod::kGradient, HoughMethod::kGradientAlt}) {
    HoughDetector::Options o;
    o.method = method;
    o.min_radius_px = 6;
    o.max_radius_px = 30;
    HoughDetector d(o);
    for (const cv::Mat* frame :
         {static_cast<const cv::Mat*>(&bgr), static_cast<const cv::Mat*>(&bgra)}) {
      std::vector<CircleCandidate> out;
      d.Detect(*frame, cv::Rect(0, 0, frame->cols, frame->rows), &out);
      for (const Circle& c : truth) {
        double best = 1e9;
        for (const CircleCandidate& k : out) {
          best = std::min(best, std::hypot(k.circle.cx - c.cx, k.circle.cy - c.cy));
        }
        EXPECT_LT(best, kMaxCentreErrorRadii * c.r) << ToString(method) << " r=" << c.r;
      }
    }
  }
}

// The rim re-fit (Options::rim_refit) on scenes it was not designed on: random clutter,
// sizes and light directions (the light's elevation too, so the lit arc spans more or less
// than half the rim). Measured on seeds 101..120 (60 spheres): within 0.3 r, GRADIENT 0.75 ->
// 0.93, ALT 0.35 -> 0.87.
TEST(HoughDetectorTest, RimRefitBringsCirclesOntoShadedSpheres) {
  constexpr double kMaxCentreErrorRadii = 0.3;  // as BothMethodsFindShadedSpheres
  constexpr double kMinShareWithin = 0.8;
  constexpr int kScenes = 20;
  int within[2][2] = {{0, 0}, {0, 0}};  // [rim_refit][method]
  int spheres = 0;
  for (int seed = 101; seed < 101 + kScenes; ++seed) {
    cv::RNG rng(static_cast<std::uint64_t>(seed));
    cv::Mat bgr;
    test_scenes::DrawClutter(&bgr, 320, 200, 80, false, &rng);
    std::vector<Circle> truth;
    for (int i = 0; i < 3; ++i) {
      truth.push_back(Circle{50.0 + 100 * i + rng.uniform(-10.0, 10.0), rng.uniform(40.0, 160.0),
                             rng.uniform(8.0, 28.0)});
    }
    test_scenes::DrawnSphere s;
    s.light = cv::Vec3d(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(0.2, 1.0));
    for (const Circle& c : truth) {
      s.circle = c;
      test_scenes::DrawShadedSphere(&bgr, s);
    }
    test_scenes::Degrade(&bgr, 0.6, 2.0, &rng);
    spheres += static_cast<int>(truth.size());
    for (int refit = 0; refit < 2; ++refit) {
      for (int m = 0; m < 2; ++m) {
        HoughDetector::Options o;
        o.rim_refit = refit == 1;
        o.method = m == 0 ? HoughMethod::kGradient : HoughMethod::kGradientAlt;
        o.min_radius_px = 6;
        o.max_radius_px = 30;
        HoughDetector d(o);
        std::vector<CircleCandidate> out;
        d.Detect(bgr, cv::Rect(0, 0, bgr.cols, bgr.rows), &out);
        for (const Circle& c : truth) {
          double best = 1e9;
          for (const CircleCandidate& k : out) {
            best = std::min(best, std::hypot(k.circle.cx - c.cx, k.circle.cy - c.cy));
          }
          within[refit][m] += best < kMaxCentreErrorRadii * c.r;
        }
      }
    }
  }
  for (int m = 0; m < 2; ++m) {
    const double without = static_cast<double>(within[0][m]) / spheres;
    const double with = static_cast<double>(within[1][m]) / spheres;
    std::printf("%s: within 0.3 r %.2f without the re-fit, %.2f with it (%d spheres)\n",
                m == 0 ? "gradient" : "gradient_alt", without, with, spheres);
    EXPECT_GE(with, kMinShareWithin);
    EXPECT_GT(with, without);
  }
}

TEST(HoughDetectorTest, RoiCoordinatesAreFrameCoordinates) {
  constexpr double kMaxCentreErrorPx = 1.5;
  cv::Mat bgr(200, 200, CV_8UC3, cv::Scalar::all(60));
  test_scenes::DrawnSphere s;
  s.circle = {140.5, 90.3, 15};
  test_scenes::DrawShadedSphere(&bgr, s);
  for (int downscale : {1, 2}) {
    HoughDetector::Options o;
    o.downscale = downscale;
    HoughDetector d(o);
    std::vector<CircleCandidate> out;
    d.Detect(bgr, cv::Rect(100, 50, 90, 90), &out);
    ASSERT_FALSE(out.empty());
    EXPECT_LT(std::hypot(out[0].circle.cx - s.circle.cx, out[0].circle.cy - s.circle.cy),
              kMaxCentreErrorPx)
        << "downscale " << downscale;
  }
}

}  // namespace
}  // namespace sphere
