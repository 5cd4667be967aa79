#include "sphere/hough_detector.hpp"

#include <cmath>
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
