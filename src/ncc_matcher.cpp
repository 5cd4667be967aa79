#include "sphere/internal/ncc_matcher.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>

#include "sphere/internal/scratch_mat.hpp"

namespace sphere::internal {

void NccMatcher::Reserve(const cv::Size& largest_image, const cv::Size& largest_templ) {
  const auto w = static_cast<std::size_t>(std::max(largest_image.width, 1));
  const auto h = static_cast<std::size_t>(std::max(largest_image.height, 1));
  ScratchMat(&scores_storage_, largest_image, CV_32F);  // the map is never larger
  ReserveScratch(&image_, w * h);
  ReserveScratch(&weights_, static_cast<std::size_t>(std::max(largest_templ.area(), 1)));
  ReserveScratch(&sums_, (w + 1) * (h + 1));
  ReserveScratch(&squares_, (w + 1) * (h + 1));
  ReserveScratch(&row_sums_, w);
  ReserveScratch(&numerator_, w);
}

void NccMatcher::Match(const cv::Mat& image, const cv::Mat& templ, cv::Mat* scores) {
  CV_Assert(image.type() == CV_8UC1 && templ.type() == CV_8UC1);
  CV_Assert(!templ.empty() && templ.cols <= image.cols && templ.rows <= image.rows);
  const int width = image.cols, height = image.rows;
  const int tw = templ.cols, th = templ.rows;
  const int out_w = width - tw + 1, out_h = height - th + 1;
  *scores = ScratchMat(&scores_storage_, cv::Size(out_w, out_h), CV_32F);

  // Pixels and template as floats: products of two gray levels and their sums along one
  // template row stay below 2^24 (for templates up to 258 px wide), so float arithmetic is
  // exact there and the whole-template sums, in double, are exact integers.
  const std::size_t w = static_cast<std::size_t>(width);
  ResizeScratch(&image_, w * height);
  for (int y = 0; y < height; ++y) {
    const std::uint8_t* row = image.ptr<std::uint8_t>(y);
    std::copy(row, row + width, image_.begin() + static_cast<std::ptrdiff_t>(y * w));
  }
  ResizeScratch(&weights_, static_cast<std::size_t>(tw) * th);
  double templ_sum = 0.0, templ_squares = 0.0;
  for (int y = 0; y < th; ++y) {
    const std::uint8_t* row = templ.ptr<std::uint8_t>(y);
    for (int x = 0; x < tw; ++x) {
      weights_[static_cast<std::size_t>(y) * tw + x] = row[x];
      templ_sum += row[x];
      templ_squares += static_cast<double>(row[x]) * row[x];
    }
  }
  const double n = static_cast<double>(tw) * th;
  const double templ_variance = templ_squares / n - (templ_sum / n) * (templ_sum / n);
  if (templ_variance < DBL_EPSILON) {
    // A flat template matches every window equally: OpenCV's convention.
    scores->setTo(cv::Scalar::all(1.0));
    return;
  }
  const double templ_norm = std::sqrt(templ_variance * n);  // sqrt of sum (T - mean T)^2
  const double templ_mean = templ_sum / n;

  // Integral images of the pixels and their squares give every window's mean and variance.
  const std::size_t stride = w + 1;
  AssignScratch(&sums_, stride * (height + 1), 0.0);
  AssignScratch(&squares_, stride * (height + 1), 0.0);
  for (int y = 0; y < height; ++y) {
    double row_sum = 0.0, row_squares = 0.0;
    for (int x = 0; x < width; ++x) {
      const double v = image_[y * w + x];
      row_sum += v;
      row_squares += v * v;
      sums_[(y + 1) * stride + x + 1] = sums_[y * stride + x + 1] + row_sum;
      squares_[(y + 1) * stride + x + 1] = squares_[y * stride + x + 1] + row_squares;
    }
  }

  const std::size_t ow = static_cast<std::size_t>(out_w);
  ResizeScratch(&row_sums_, ow);
  ResizeScratch(&numerator_, ow);
  for (int y = 0; y < out_h; ++y) {
    std::fill(numerator_.begin(), numerator_.end(), 0.0);
    for (int ty = 0; ty < th; ++ty) {
      std::fill(row_sums_.begin(), row_sums_.end(), 0.0f);
      const float* weights = weights_.data() + static_cast<std::size_t>(ty) * tw;
      const float* pixels = image_.data() + (y + ty) * w;
      // One template row against every shift of this score row: independent sums per shift,
      // which the compiler vectorises.
      for (int tx = 0; tx < tw; ++tx) {
        const float weight = weights[tx];
        const float* from = pixels + tx;
        for (std::size_t x = 0; x < ow; ++x) row_sums_[x] += weight * from[x];
      }
      for (std::size_t x = 0; x < ow; ++x) numerator_[x] += row_sums_[x];
    }
    float* out = scores->ptr<float>(y);
    const double* s0 = sums_.data() + y * stride;
    const double* s1 = sums_.data() + (y + th) * stride;
    const double* q0 = squares_.data() + y * stride;
    const double* q1 = squares_.data() + (y + th) * stride;
    for (std::size_t x = 0; x < ow; ++x) {
      const double window_sum = s1[x + tw] - s1[x] - s0[x + tw] + s0[x];
      const double window_squares = q1[x + tw] - q1[x] - q0[x + tw] + q0[x];
      // sum (I - mean I)(T - mean T) = sum I T - mean T sum I.
      const double numerator = numerator_[x] - templ_mean * window_sum;
      const double spread2 = std::max(window_squares - window_sum * window_sum / n, 0.0);
      // A flat window has no shape to correlate with (and rounding would make one up).
      const double denominator = spread2 <= std::min(0.5, 10 * FLT_EPSILON * window_squares)
                                     ? 0.0
                                     : std::sqrt(spread2) * templ_norm;
      double score = 0.0;
      if (std::abs(numerator) < denominator) {
        score = numerator / denominator;
      } else if (std::abs(numerator) < 1.125 * denominator) {
        score = numerator > 0 ? 1.0 : -1.0;  // rounding just past +-1
      }
      out[x] = static_cast<float>(score);
    }
  }
}

}  // namespace sphere::internal
