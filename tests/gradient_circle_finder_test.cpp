// The allocation-free gradient Hough of the engine's search windows: the same circles as
// cv::HoughCircles(HOUGH_GRADIENT) with the same parameters, and no allocation per call.
#include "sphere/gradient_circle_finder.hpp"

#include <cmath>
#include <iostream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "detector_test_scenes.hpp"
#include "sphere/hough_detector.hpp"
#include "support/allocation_counter.hpp"

namespace sphere {
namespace {

// A search window around each of these spheres, cut from one cluttered, degraded frame.
struct Scene {
  cv::Mat bgr, gray;
  std::vector<Circle> spheres;
};

Scene ClutterWithSpheres(std::uint64_t seed) {
  Scene s;
  cv::RNG rng(seed);
  test_scenes::DrawClutter(&s.bgr, 640, 360, 90, false, &rng);
  for (int i = 0; i < 12; ++i) {
    const double r = rng.uniform(6.0, 26.0);
    const Circle c{60.0 + (i % 6) * 100 + rng.uniform(-8.0, 8.0),
                   80.0 + (i / 6) * 180 + rng.uniform(-8.0, 8.0), r};
    test_scenes::DrawnSphere d;
    d.circle = c;
    d.light = {rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 0.2), 0.6};
    test_scenes::DrawShadedSphere(&s.bgr, d);
    s.spheres.push_back(c);
  }
  test_scenes::Degrade(&s.bgr, 0.7, 3.0, &rng);
  cv::cvtColor(s.bgr, s.gray, cv::COLOR_BGR2GRAY);
  return s;
}

// A search window like the engine's: the sphere plus ~2 radii of margin, off-centre.
cv::Rect WindowAround(const Circle& c, const cv::Size& frame, int shift) {
  const int half = static_cast<int>(std::ceil(2.2 * c.r)) + 6;
  return cv::Rect(static_cast<int>(c.cx) - half + shift, static_cast<int>(c.cy) - half - shift,
                  2 * half, 2 * half) &
         cv::Rect(cv::Point(0, 0), frame);
}

double CentreDistance(const Circle& a, const Circle& b) {
  return std::hypot(a.cx - b.cx, a.cy - b.cy);
}

TEST(GradientCircleFinderTest, OptionsRejectBadValuesNamingTheField) {
  const auto expect_named = [](const GradientCircleFinder::Options& o, const std::string& field) {
    try {
      GradientCircleFinder finder(o);
      ADD_FAILURE() << "expected std::invalid_argument for " << field;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  GradientCircleFinder::Options o;
  o.dp = 0.5;
  expect_named(o, "dp");
  o = {};
  o.min_radius_px = 20;
  o.max_radius_px = 10;
  expect_named(o, "max_radius_px");
  o = {};
  o.canny_threshold = 0;
  expect_named(o, "canny_threshold");
  o = {};
  o.downscale = 9;
  expect_named(o, "downscale");
  GradientCircleFinder finder{GradientCircleFinder::Options{}};
  std::vector<GradientCircleFinder::Found> out;
  EXPECT_THROW(finder.Find(cv::Mat(), &out), std::invalid_argument);
  EXPECT_THROW(finder.Find(cv::Mat(20, 20, CV_8UC3), &out), std::invalid_argument);
}

// The same method as OpenCV's, down to its rounding, so on the engine's kind of window (a
// sphere over clutter, off centre) it finds exactly the circles OpenCV finds, in its order.
// Downscaled, OpenCV's INTER_AREA and this box average round alike for a factor of 2.
TEST(GradientCircleFinderTest, FindsTheCirclesOpenCvHoughGradientFinds) {
  constexpr double kMaxDifferencePx = 1e-3;
  constexpr double kMinIdenticalShare = 1.0;
  for (int downscale : {1, 2}) {
    int windows = 0, identical = 0, circles = 0;
    for (std::uint64_t seed : {1, 2, 3}) {
      const Scene scene = ClutterWithSpheres(seed);
      for (const Circle& sphere : scene.spheres) {
        for (int shift : {-5, 0, 7}) {
          const cv::Rect window = WindowAround(sphere, scene.gray.size(), shift);
          HoughDetector::Options o;
          o.max_radius_px = 40;
          o.downscale = downscale;
          HoughDetector opencv(o);
          o.allocation_free = true;
          HoughDetector own(o);
          std::vector<CircleCandidate> from_opencv, from_own;
          opencv.Detect(scene.gray, window, &from_opencv);
          own.Detect(scene.gray, window, &from_own);
          ++windows;
          circles += static_cast<int>(from_opencv.size());
          bool same = from_opencv.size() == from_own.size();
          for (std::size_t i = 0; same && i < from_own.size(); ++i) {
            const Circle& a = from_opencv[i].circle;
            const Circle& b = from_own[i].circle;
            same =
                CentreDistance(a, b) <= kMaxDifferencePx && std::abs(a.r - b.r) <= kMaxDifferencePx;
          }
          identical += same;
          if (!same) {
            std::cout << "downscale " << downscale << " seed " << seed << " window " << window
                      << ": " << from_opencv.size() << " vs " << from_own.size() << " circles";
            if (!from_opencv.empty() && !from_own.empty()) {
              const Circle& a = from_opencv.front().circle;
              const Circle& b = from_own.front().circle;
              std::cout << ", first opencv (" << a.cx << ", " << a.cy << ", " << a.r << ") own ("
                        << b.cx << ", " << b.cy << ", " << b.r << ")";
            }
            std::cout << "\n";
          }
        }
      }
    }
    std::cout << "downscale " << downscale << ": " << identical << " of " << windows
              << " windows give identical lists (" << circles << " circles from OpenCV)\n";
    EXPECT_GT(circles, windows) << "the scenes must hold circles to compare";
    EXPECT_GE(identical, kMinIdenticalShare * windows) << "downscale " << downscale;
  }
}

// Issue 7: nothing is allocated per call once the largest window was seen, whatever the
// window sizes in between (they follow the marker's radius and the filter's uncertainty).
TEST(GradientCircleFinderTest, AllocatesNothingOnceTheLargestWindowWasSeen) {
  constexpr std::int64_t kMaxAllocations = 0;
  const Scene scene = ClutterWithSpheres(6);
  GradientCircleFinder::Options o;
  o.max_radius_px = 40;
  GradientCircleFinder finder(o);
  std::vector<GradientCircleFinder::Found> out;
  out.reserve(static_cast<std::size_t>(o.max_circles));
  finder.Find(scene.gray(cv::Rect(0, 0, 160, 160)), &out);
  testing::AllocationCountingScope counting;
  int circles = 0;
  for (const Circle& sphere : scene.spheres) {
    finder.Find(scene.gray(WindowAround(sphere, scene.gray.size(), 0)), &out);
    circles += static_cast<int>(out.size());
  }
  counting.Finish();
  EXPECT_GT(circles, 0);
  EXPECT_LE(counting.HeapAllocations(), kMaxAllocations);
  EXPECT_LE(counting.MatAllocations(), kMaxAllocations);
}

}  // namespace
}  // namespace sphere
