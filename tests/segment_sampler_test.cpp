// The refiner's ray sampler: its two- and four-lane loops give the scalar loop's bits.
#include "sphere/internal/segment_sampler.hpp"

#include <cstring>
#include <iostream>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

namespace sphere {
namespace {

using internal::SampleSegmentInside;
using internal::SegmentLanes;

// Samples of `count` steps from (x0, y0) by (sx, sy) on `image` with `lanes`.
std::vector<double> Samples(const cv::Mat& image, double x0, double y0, double sx, double sy,
                            int count, SegmentLanes lanes) {
  std::vector<double> out(static_cast<std::size_t>(count), -1.0);
  SampleSegmentInside(image.ptr<std::uint8_t>(0), image.step[0], image.cols, image.rows, x0, y0, sx,
                      sy, count, out.data(), lanes);
  return out;
}

// Random segments inside [0, cols - 1) x [0, rows - 1) of `image`, each endpoint drawn anywhere
// in it (the corners included: those are where the wide loads read past a pixel pair).
// Bit-for-bit equality, not a tolerance: the engine's output must not depend on the CPU.
void ExpectAllLanesAgree(const cv::Mat& image, int segments, std::uint64_t seed) {
  cv::RNG rng(seed);
  const double max_x = image.cols - 1 - 1e-9, max_y = image.rows - 1 - 1e-9;
  for (int s = 0; s < segments; ++s) {
    const int count = 1 + rng.uniform(0, 40);
    double x0 = rng.uniform(0.0, max_x), y0 = rng.uniform(0.0, max_y);
    double x1 = rng.uniform(0.0, max_x), y1 = rng.uniform(0.0, max_y);
    if (s % 8 == 0) {  // from the top-left corner to the bottom-right one
      x0 = 0, y0 = 0, x1 = max_x, y1 = max_y;
    }
    const double sx = count > 1 ? (x1 - x0) / count : 0.0;
    const double sy = count > 1 ? (y1 - y0) / count : 0.0;
    const auto scalar = Samples(image, x0, y0, sx, sy, count, SegmentLanes::kOne);
    const auto two = Samples(image, x0, y0, sx, sy, count, SegmentLanes::kTwo);
    const auto widest = Samples(image, x0, y0, sx, sy, count, SegmentLanes::kWidest);
    const std::size_t bytes = scalar.size() * sizeof(double);
    ASSERT_EQ(0, std::memcmp(scalar.data(), two.data(), bytes)) << "segment " << s;
    ASSERT_EQ(0, std::memcmp(scalar.data(), widest.data(), bytes)) << "segment " << s;
  }
}

cv::Mat NoiseImage(int width, int height, std::uint64_t seed) {
  cv::Mat image(height, width, CV_8UC1);
  cv::RNG rng(seed);
  rng.fill(image, cv::RNG::UNIFORM, 0, 256);
  return image;
}

TEST(SegmentSamplerTest, EveryLaneCountGivesTheScalarBitsOnAContinuousImage) {
  if (!internal::SegmentSamplerHasFourLanes()) std::cout << "(no AVX2 here: two lanes only)\n";
  ExpectAllLanesAgree(NoiseImage(61, 37, 1), 2000, 11);
}

TEST(SegmentSamplerTest, EveryLaneCountGivesTheScalarBitsOnAViewOfAFrame) {
  // The refiner samples views of the frame's gray (a window plus its margin), stride > cols.
  const cv::Mat frame = NoiseImage(128, 96, 2);
  ExpectAllLanesAgree(frame(cv::Rect(0, 0, 45, 30)), 1000, 12);
  ExpectAllLanesAgree(frame(cv::Rect(83, 66, 45, 30)), 1000, 13);
  ExpectAllLanesAgree(frame(cv::Rect(30, 20, 2, 2)), 200, 14);
}

}  // namespace
}  // namespace sphere
