// The engine's look matching: the same correlation map as cv::matchTemplate(TM_CCOEFF_NORMED),
// computed on grow-only scratch without allocating per call.
#include "sphere/internal/ncc_matcher.hpp"

#include <cmath>
#include <iostream>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "support/allocation_counter.hpp"

namespace sphere {
namespace {

// A gray frame with smooth structure and noise, and a disc-like look cut from it.
cv::Mat TexturedFrame(int width, int height, std::uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat frame(height, width, CV_8UC1, cv::Scalar(90));
  for (int i = 0; i < 40; ++i) {
    cv::circle(frame, cv::Point(rng.uniform(0, width), rng.uniform(0, height)), rng.uniform(3, 20),
               cv::Scalar(rng.uniform(20, 235)), cv::FILLED, cv::LINE_AA);
  }
  cv::GaussianBlur(frame, frame, cv::Size(), 1.5);
  cv::Mat noise(height, width, CV_8UC1);
  rng.fill(noise, cv::RNG::NORMAL, 0, 4);
  frame += noise;
  return frame;
}

// The zero-mean normalised correlation of `look` with the window of `image` at (x, y), by
// its definition, in double precision.
double ReferenceScore(const cv::Mat& image, const cv::Mat& look, int x, int y) {
  const cv::Mat window = image(cv::Rect(x, y, look.cols, look.rows));
  const double n = static_cast<double>(look.total());
  const double mean_w = cv::sum(window)[0] / n, mean_t = cv::sum(look)[0] / n;
  double cross = 0.0, var_w = 0.0, var_t = 0.0;
  for (int j = 0; j < look.rows; ++j) {
    for (int i = 0; i < look.cols; ++i) {
      const double w = window.at<std::uint8_t>(j, i) - mean_w;
      const double t = look.at<std::uint8_t>(j, i) - mean_t;
      cross += w * t;
      var_w += w * w;
      var_t += t * t;
    }
  }
  return cross / std::sqrt(var_w * var_t);
}

// Scores as the definition gives them. Small looks are correlated directly, with exact integer
// sums (~3e-8 off the definition, float rounding of the score); large ones through the FFT,
// on centred data (~2e-5). OpenCV correlates by FFT on uncentred data and subtracts the means
// afterwards, which costs it up to ~1.4e-3 on some shifts (printed here for the record).
TEST(NccMatcherTest, ScoresAreTheDefinitionAndAgreeWithOpenCv) {
  constexpr double kMaxErrorToDefinition = 5e-5;
  constexpr double kMaxMeanDifferenceToOpenCv = 1e-4;
  internal::NccMatcher matcher;
  cv::Mat ours, theirs;
  double worst_ours = 0.0, worst_opencv = 0.0, sum_opencv = 0.0;
  std::size_t count = 0;
  for (std::uint64_t seed : {1, 2, 3}) {
    const cv::Mat frame = TexturedFrame(200, 160, seed);
    for (int side : {5, 13, 25, 41}) {
      const cv::Rect look(60, 40, side, side);
      const cv::Rect window(20, 10, 60 + 2 * side, 50 + 2 * side);
      matcher.Match(frame(window), frame(look), &ours);
      cv::matchTemplate(frame(window), frame(look), theirs, cv::TM_CCOEFF_NORMED);
      ASSERT_EQ(ours.size(), theirs.size());
      ASSERT_EQ(ours.type(), CV_32F);
      const cv::Mat image = frame(window);
      for (int y = 0; y < ours.rows; ++y) {
        for (int x = 0; x < ours.cols; ++x) {
          const double d = std::abs(ours.at<float>(y, x) - theirs.at<float>(y, x));
          worst_opencv = std::max(worst_opencv, d);
          sum_opencv += d;
          ++count;
          // The definition on a sparse grid (it costs a look's area per shift).
          if ((x % 3 == 0 && y % 3 == 0) || (x == look.x - window.x && y == look.y - window.y)) {
            const double reference = ReferenceScore(image, frame(look), x, y);
            worst_ours = std::max(worst_ours, std::abs(ours.at<float>(y, x) - reference));
          }
        }
      }
      // The look itself is found where it was cut, with a perfect score.
      cv::Point best;
      cv::minMaxLoc(ours, nullptr, nullptr, nullptr, &best);
      EXPECT_EQ(best, look.tl() - window.tl()) << "side " << side;
      EXPECT_NEAR(ours.at<float>(best), 1.0, kMaxErrorToDefinition);
    }
  }
  std::cout << "max |ours - definition| " << worst_ours << "; |ours - OpenCV| max " << worst_opencv
            << ", mean " << sum_opencv / count << " over " << count << " scores\n";
  EXPECT_LE(worst_ours, kMaxErrorToDefinition);
  EXPECT_LE(sum_opencv / count, kMaxMeanDifferenceToOpenCv);
}

TEST(NccMatcherTest, FlatTemplateAndFlatWindowFollowOpenCv) {
  internal::NccMatcher matcher;
  cv::Mat scores;
  const cv::Mat frame = TexturedFrame(80, 60, 4);
  const cv::Mat flat_look(9, 9, CV_8UC1, cv::Scalar(120));
  matcher.Match(frame, flat_look, &scores);
  EXPECT_EQ(cv::countNonZero(scores != 1.0f), 0) << "a flat template scores 1 everywhere";
  const cv::Mat flat_frame(40, 40, CV_8UC1, cv::Scalar(70));
  matcher.Match(flat_frame, frame(cv::Rect(10, 10, 9, 9)), &scores);
  EXPECT_EQ(cv::countNonZero(scores), 0) << "a flat window scores 0";
}

// The window variance the engine weighs a shift by (its contrast share) comes from the
// matcher's integral images instead of summing the window again: it must be the same double,
// bit for bit, as that sum, or the engine's choice of a look match (and its output) would move.
// Views of an odd offset, looks small (direct sums) and large (FFT), a saturated window.
TEST(NccMatcherTest, WindowVarianceIsTheWindowsOwnSumBitForBit) {
  constexpr int kMaxMismatches = 0;  // exact: the integral images hold exact integers
  auto summed_variance = [](const cv::Mat& image, const cv::Rect& rect) {
    double sum = 0.0, squares = 0.0;
    for (int y = rect.y; y < rect.y + rect.height; ++y) {
      for (int x = rect.x; x < rect.x + rect.width; ++x) {
        const double v = image.at<std::uint8_t>(y, x);
        sum += v;
        squares += v * v;
      }
    }
    const double n = static_cast<double>(rect.area());
    const double mean = sum / n;
    return std::max(squares / n - mean * mean, 0.0);
  };
  cv::Mat frame = TexturedFrame(300, 260, 6);
  frame(cv::Rect(200, 180, 60, 50)).setTo(255);
  internal::NccMatcher matcher;
  cv::Mat scores;
  int mismatches = 0, compared = 0;
  for (const int side : {9, 23, 61}) {
    const cv::Mat image = frame(cv::Rect(3, 7, 290, 250));
    matcher.Match(image, frame(cv::Rect(120, 100, side, side)), &scores);
    for (int y = 0; y < scores.rows; y += 3) {
      for (int x = 0; x < scores.cols; x += 3) {
        const double expected = summed_variance(image, cv::Rect(x, y, side, side));
        mismatches += matcher.WindowVariance(x, y) != expected;
        ++compared;
      }
    }
  }
  EXPECT_GT(compared, 10000);
  EXPECT_LE(mismatches, kMaxMismatches);
}

// Issue 7: once the largest window and look were seen, matching allocates nothing.
TEST(NccMatcherTest, AllocatesNothingOnceTheLargestSizesWereSeen) {
  constexpr std::int64_t kMaxAllocations = 0;
  const cv::Mat frame = TexturedFrame(200, 160, 5);
  internal::NccMatcher matcher;
  cv::Mat scores;
  matcher.Match(frame(cv::Rect(0, 0, 140, 140)), frame(cv::Rect(50, 50, 31, 31)), &scores);
  testing::AllocationCountingScope counting;
  double best_sum = 0.0;
  for (int side = 7; side <= 31; side += 4) {
    const cv::Rect window(10, 5, 60 + 2 * side, 60 + 2 * side);
    matcher.Match(frame(window), frame(cv::Rect(60, 50, side, side)), &scores);
    double best = 0.0;
    cv::minMaxLoc(scores, nullptr, &best);
    best_sum += best;
  }
  counting.Finish();
  EXPECT_GT(best_sum, 0.0);
  EXPECT_LE(counting.HeapAllocations(), kMaxAllocations);
  EXPECT_LE(counting.MatAllocations(), kMaxAllocations);
}

}  // namespace
}  // namespace sphere
