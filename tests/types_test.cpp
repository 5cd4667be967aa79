#include "sphere/types.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "sphere/frame_format.hpp"

namespace sphere {
namespace {

TEST(MarkerStatusTest, SpellingRoundTrips) {
  for (MarkerStatus s : {MarkerStatus::kMeasured, MarkerStatus::kPredicted, MarkerStatus::kLost}) {
    ASSERT_EQ(MarkerStatusFromString(ToString(s)), s);
  }
  EXPECT_EQ(MarkerStatusFromString("Measured"), std::nullopt);
  EXPECT_EQ(MarkerStatusFromString(""), std::nullopt);
}

TEST(FrameFormatTest, AcceptsGrayBgrBgraAnd16Bit) {
  EXPECT_EQ(DescribeFrameProblem(cv::Mat(4, 4, CV_8UC1)), "");
  EXPECT_EQ(DescribeFrameProblem(cv::Mat(4, 4, CV_8UC3)), "");
  EXPECT_EQ(DescribeFrameProblem(cv::Mat(4, 4, CV_8UC4)), "");
  EXPECT_EQ(DescribeFrameProblem(cv::Mat(4, 4, CV_16UC3)), "");
}

TEST(FrameFormatTest, RejectsWithAReason) {
  EXPECT_EQ(DescribeFrameProblem(cv::Mat()), "frame is empty");
  EXPECT_NE(DescribeFrameProblem(cv::Mat(4, 4, CV_8UC2)).find("2 channels"), std::string::npos);
  EXPECT_NE(DescribeFrameProblem(cv::Mat(4, 4, CV_32FC1)).find("depth"), std::string::npos);
}

TEST(FrameFormatTest, ConvertsToBgrAndGray) {
  cv::Mat bgra(2, 2, CV_8UC4, cv::Scalar(10, 20, 30, 255));
  cv::Mat bgr, gray;
  ToBgr8(bgra, &bgr);
  EXPECT_EQ(bgr.type(), CV_8UC3);
  EXPECT_EQ(bgr.at<cv::Vec3b>(1, 1), cv::Vec3b(10, 20, 30));
  cv::Mat wide(2, 2, CV_16UC1, cv::Scalar(256 * 200));
  ToGray8(wide, &gray);
  EXPECT_EQ(gray.type(), CV_8UC1);
  EXPECT_EQ(gray.at<unsigned char>(0, 0), 200);
}

}  // namespace
}  // namespace sphere
