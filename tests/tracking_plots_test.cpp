#include "sphere/tracking_plots.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

namespace sphere {
namespace {

// Share of pixels that are not background: a drawn plot has axes, text and curves, but is
// mostly white.
constexpr double kMinInkShare = 0.01;
constexpr double kMaxInkShare = 0.35;

double InkShare(const cv::Mat& bgr) {
  cv::Mat gray;
  cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
  return static_cast<double>(cv::countNonZero(gray < 250)) / static_cast<double>(gray.total());
}

// Number of pixels close to a BGR colour.
int CountColour(const cv::Mat& bgr, const cv::Scalar& colour) {
  cv::Mat near;
  cv::inRange(bgr, colour - cv::Scalar(20, 20, 20), colour + cv::Scalar(20, 20, 20), near);
  return cv::countNonZero(near);
}

std::vector<SequenceMetrics> TwoRuns() {
  std::vector<GroundTruthRow> truth;
  std::vector<TrajectoryRow> good, poor;
  for (int frame = 0; frame < 40; ++frame) {
    truth.push_back({frame, 0, {100, 100, 10}, 1.0});
    good.push_back(
        {frame, frame / 240.0, 0, {100.0 + 0.05 * frame, 100, 10}, MarkerStatus::kMeasured, 1});
    poor.push_back(
        {frame, frame / 240.0, 0, {100.0 + 0.5 * frame, 100, 11}, MarkerStatus::kMeasured, 1});
  }
  SequenceMetrics a = Evaluate(truth, good);
  a.name = "ours";
  SequenceMetrics b = Evaluate(truth, poor);
  b.name = "drifting";
  return {a, b};
}

TEST(TrackingPlotsTest, PrecisionAndSuccessPlotsDrawEachRunInItsColour) {
  const auto runs = TwoRuns();
  for (const cv::Mat& image : {DrawPrecisionPlot(runs), DrawSuccessPlot(runs)}) {
    EXPECT_EQ(image.type(), CV_8UC3);
    EXPECT_EQ(image.size(), cv::Size(800, 560));
    const double ink = InkShare(image);
    EXPECT_GT(ink, kMinInkShare);
    EXPECT_LT(ink, kMaxInkShare);
    EXPECT_GT(CountColour(image, {180, 119, 31}), 200);  // first palette colour: a curve
    EXPECT_GT(CountColour(image, {14, 127, 255}), 200);  // second
  }
}

TEST(TrackingPlotsTest, LinePlotHandlesEmptyConstantAndBrokenSeries) {
  EXPECT_EQ(DrawLinePlot("empty", "x", "y", {}).size(), cv::Size(800, 560));
  const double nan = std::nan("");
  const cv::Mat image = DrawLinePlot(
      "brightness study", "gain", "precision@2px",
      {{"constant", {1, 2, 3}, {0.5, 0.5, 0.5}}, {"gap", {0.15, 1, 2.3}, {0.9, nan, 0.8}}},
      {400, 300});
  EXPECT_EQ(image.size(), cv::Size(400, 300));
  EXPECT_GT(InkShare(image), kMinInkShare);
  // A tiny size is raised to the minimum instead of failing.
  EXPECT_GE(DrawLinePlot("t", "x", "y", {}, {10, 10}).cols, 240);
}

TEST(TrackingPlotsTest, WritesPngAndNamesAnUnwritablePath) {
  const auto runs = TwoRuns();
  const std::string dir = std::filesystem::temp_directory_path().string();
  const std::string path = dir + "/sphere_plots_test_precision.png";
  WritePng(path, DrawPrecisionPlot(runs));
  WritePng(dir + "/sphere_plots_test_success.png", DrawSuccessPlot(runs));
  const cv::Mat read = cv::imread(path);
  EXPECT_EQ(read.size(), cv::Size(800, 560));
  try {
    WritePng("/nonexistent/dir/p.png", read);
    FAIL() << "no exception";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("/nonexistent/dir/p.png"), std::string::npos);
  }
}

}  // namespace
}  // namespace sphere
