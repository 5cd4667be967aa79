#include "sphere/marker_detector.hpp"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "detector_test_scenes.hpp"

namespace sphere {
namespace {

TEST(MarkerDetectorTest, SourceSpellingRoundTrips) {
  for (DetectorSource s : {DetectorSource::kHsv, DetectorSource::kHough, DetectorSource::kBoth}) {
    EXPECT_EQ(DetectorSourceFromString(ToString(s)), s);
  }
  EXPECT_EQ(DetectorSourceFromString("all"), std::nullopt);
}

TEST(MarkerDetectorTest, RejectsBadOptionsAndInput) {
  MarkerDetector::Options o;
  o.hsv.min_radius_px = 50;
  o.hsv.max_radius_px = 10;
  EXPECT_THROW(MarkerDetector{o}, std::invalid_argument);
  o = {};
  o.hough.max_radius_px = 1;
  EXPECT_THROW(MarkerDetector{o}, std::invalid_argument);
  o = {};
  o.hsv.signature.val_max = 300;
  EXPECT_THROW(MarkerDetector{o}, std::invalid_argument);
  o = {};
  o.max_candidates = 0;
  EXPECT_THROW(MarkerDetector{o}, std::invalid_argument);
  MarkerDetector d{MarkerDetector::Options{}};
  std::vector<CircleCandidate> out;
  EXPECT_THROW(d.Detect(cv::Mat(), cv::Rect(0, 0, 4, 4), std::nullopt, 0, &out),
               std::invalid_argument);
  const cv::Mat frame(60, 60, CV_8UC3, cv::Scalar::all(0));
  EXPECT_THROW(d.Detect(frame, cv::Rect(50, 0, 20, 20), std::nullopt, 0, &out),
               std::invalid_argument);
}

TEST(MarkerDetectorTest, RoiModeWithPriorOnDrawnSphere) {
  constexpr double kMaxCentreErrorPx = 0.3;
  cv::RNG rng(9);
  cv::Mat bgr;
  test_scenes::DrawClutter(&bgr, 200, 160, 70, false, &rng);
  test_scenes::DrawnSphere s;
  s.circle = {101.3, 77.8, 16};
  test_scenes::DrawShadedSphere(&bgr, s);
  test_scenes::Degrade(&bgr, 0.6, 2.0, &rng);
  MarkerDetector d{MarkerDetector::Options{}};
  std::vector<CircleCandidate> out;
  const Circle prior{103, 76, 15};
  d.Detect(bgr, cv::Rect(70, 45, 64, 64), prior, 3.0, &out);
  ASSERT_FALSE(out.empty());
  EXPECT_TRUE(out[0].refined);
  EXPECT_LT(std::hypot(out[0].circle.cx - s.circle.cx, out[0].circle.cy - s.circle.cy),
            kMaxCentreErrorPx);
  EXPECT_GT(out[0].score, 0.5);
}

}  // namespace
}  // namespace sphere
