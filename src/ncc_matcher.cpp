#include "sphere/internal/ncc_matcher.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>

#include "sphere/internal/scratch_mat.hpp"

namespace sphere::internal {

namespace {

// Side of the square transform holding a width x height image: a power of two (RealFft2d).
int FftSide(int width, int height) {
  int n = 4;
  while (n < width || n < height) n *= 2;
  return n;
}

int Log2(int n) {
  int bits = 0;
  while ((1 << bits) < n) ++bits;
  return bits;
}

}  // namespace

RealFft2d& NccMatcher::FftOfSide(int n) {
  // Every smaller side too: a later, smaller image then finds its transform built.
  for (int side = 4; side <= n; side *= 2) {
    std::optional<RealFft2d>& fft = ffts_[Log2(side)];
    if (!fft) fft.emplace(side);
  }
  return *ffts_[Log2(n)];
}

void NccMatcher::Reserve(const cv::Size& largest_image, const cv::Size& largest_templ) {
  const auto w = static_cast<std::size_t>(std::max(largest_image.width, 1));
  const auto h = static_cast<std::size_t>(std::max(largest_image.height, 1));
  ScratchMat(&scores_storage_, largest_image, CV_32F);  // the map is never larger
  ReserveScratch(&image_, w * h);
  ReserveScratch(&weights_, static_cast<std::size_t>(std::max(largest_templ.area(), 1)));
  ReserveScratch(&sums_, (w + 1) * (h + 1));
  ReserveScratch(&squares_, (w + 1) * (h + 1));
  ReserveScratch(&numerators_, w * h);
  const int largest_side = FftSide(largest_image.width, largest_image.height);
  if (largest_side > kMaxFftSide) return;
  FftOfSide(largest_side);
  ScratchMat(&padded_image_storage_, cv::Size(largest_side, largest_side), CV_32F);
  ScratchMat(&padded_templ_storage_, cv::Size(largest_side, largest_side), CV_32F);
  ScratchMat(&correlation_storage_, cv::Size(largest_side, largest_side), CV_32F);
  for (cv::Mat* storage : {&image_spectrum_storage_, &templ_spectrum_storage_}) {
    ScratchMat(storage, cv::Size(largest_side / 2 + 1, largest_side), CV_32FC2);
  }
}

void NccMatcher::DirectNumerators(int width, int out_w, int out_h, int tw, int th,
                                  double templ_mean) {
  // Pixels and template as floats: products of two gray levels and their sums along one
  // template row stay below 2^24 (for templates up to 258 px wide), so float arithmetic is
  // exact there and the whole-template sums, in double, are exact integers.
  const std::size_t w = static_cast<std::size_t>(width);
  const std::size_t ow = static_cast<std::size_t>(out_w);
  for (int y = 0; y < out_h; ++y) {
    double* numerator = numerators_.data() + y * ow;
    std::fill(numerator, numerator + ow, 0.0);
    for (int ty = 0; ty < th; ++ty) {
      const float* weights = weights_.data() + static_cast<std::size_t>(ty) * tw;
      const float* pixels = image_.data() + (y + ty) * w;
      // One template row against kBlock neighbouring shifts at a time, their sums held in
      // registers across the row (independent sums, which the compiler vectorises); exact,
      // so the order of the additions does not matter.
      constexpr std::size_t kBlock = 16;
      std::size_t x0 = 0;
      for (; x0 + kBlock <= ow; x0 += kBlock) {
        float block[kBlock] = {};
        for (int tx = 0; tx < tw; ++tx) {
          const float weight = weights[tx];
          const float* from = pixels + x0 + tx;
          for (std::size_t k = 0; k < kBlock; ++k) block[k] += weight * from[k];
        }
        for (std::size_t k = 0; k < kBlock; ++k) numerator[x0 + k] += block[k];
      }
      for (; x0 < ow; ++x0) {
        float sum = 0.0f;
        for (int tx = 0; tx < tw; ++tx) sum += weights[tx] * pixels[x0 + tx];
        numerator[x0] += sum;
      }
    }
    // sum (I - mean I)(T - mean T) = sum I T - mean T sum I, the window sums from sums_.
    const std::size_t stride = w + 1;
    const double* s0 = sums_.data() + y * stride;
    const double* s1 = sums_.data() + (y + th) * stride;
    for (std::size_t x = 0; x < ow; ++x) {
      numerator[x] -= templ_mean * (s1[x + tw] - s1[x] - s0[x + tw] + s0[x]);
    }
  }
}

void NccMatcher::FftNumerators(int width, int height, int out_w, int out_h, int tw, int th,
                               double templ_mean, double image_mean) {
  // Correlation theorem: the correlation of the template with the image at every shift is
  // the inverse transform of conj(T) x I, in n log n instead of the template's area per
  // shift. Both are centred first (the template on its mean, the image on its own): the sum
  // of T - mean T against I - c is the wanted sum (the centred template sums to 0), and its
  // terms then cancel little, so single precision keeps ~1e-6 of the score. The image fits
  // in the n x n transform, so no shift wraps around.
  const int n = FftSide(width, height);
  RealFft2d& fft = FftOfSide(n);
  const cv::Size square(n, n);
  cv::Mat padded_image = ScratchMat(&padded_image_storage_, square, CV_32F);
  cv::Mat padded_templ = ScratchMat(&padded_templ_storage_, square, CV_32F);
  // Zeros beyond the image and the template (the headers are continuous). The transforms
  // are told where the zero rows start and do not read past the next even row, so only the
  // rows up to it are cleared: a new marker's look (~25 rows) in a 256-row square.
  const auto clear_rows = [n](cv::Mat* square_image, int rows) {
    const int cleared = std::min(n, rows + 1);
    std::fill(square_image->ptr<float>(), square_image->ptr<float>() + n * cleared, 0.0f);
  };
  clear_rows(&padded_image, height);
  clear_rows(&padded_templ, th);
  const auto mean_i = static_cast<float>(image_mean);
  const auto mean_t = static_cast<float>(templ_mean);
  for (int y = 0; y < height; ++y) {
    const float* from = image_.data() + static_cast<std::size_t>(y) * width;
    float* to = padded_image.ptr<float>(y);
    for (int x = 0; x < width; ++x) to[x] = from[x] - mean_i;
  }
  for (int y = 0; y < th; ++y) {
    const float* from = weights_.data() + static_cast<std::size_t>(y) * tw;
    float* to = padded_templ.ptr<float>(y);
    for (int x = 0; x < tw; ++x) to[x] = from[x] - mean_t;
  }
  const cv::Size half(n / 2 + 1, n);
  cv::Mat image_spectrum = ScratchMat(&image_spectrum_storage_, half, CV_32FC2);
  cv::Mat templ_spectrum = ScratchMat(&templ_spectrum_storage_, half, CV_32FC2);
  fft.Forward(padded_image, &image_spectrum, height);
  fft.Forward(padded_templ, &templ_spectrum, th);
  for (int y = 0; y < n; ++y) {
    cv::Vec2f* a = image_spectrum.ptr<cv::Vec2f>(y);
    const cv::Vec2f* b = templ_spectrum.ptr<cv::Vec2f>(y);
    for (int x = 0; x < half.width; ++x) {
      // a * conj(b)
      const float re = a[x][0] * b[x][0] + a[x][1] * b[x][1];
      const float im = a[x][1] * b[x][0] - a[x][0] * b[x][1];
      a[x] = cv::Vec2f(re, im);
    }
  }
  cv::Mat correlation = ScratchMat(&correlation_storage_, square, CV_32F);
  // Only the shifts of the map: its out_h rows.
  fft.Inverse(image_spectrum, &correlation, out_h);
  const std::size_t ow = static_cast<std::size_t>(out_w);
  for (int y = 0; y < out_h; ++y) {
    const float* from = correlation.ptr<float>(y);
    std::copy(from, from + out_w, numerators_.begin() + static_cast<std::ptrdiff_t>(y * ow));
  }
}

void NccMatcher::Match(const cv::Mat& image, const cv::Mat& templ, cv::Mat* scores) {
  CV_Assert(image.type() == CV_8UC1 && templ.type() == CV_8UC1);
  CV_Assert(!templ.empty() && templ.cols <= image.cols && templ.rows <= image.rows);
  const int width = image.cols, height = image.rows;
  const int tw = templ.cols, th = templ.rows;
  const int out_w = width - tw + 1, out_h = height - th + 1;
  *scores = ScratchMat(&scores_storage_, cv::Size(out_w, out_h), CV_32F);
  width_ = width;
  templ_cols_ = tw;
  templ_rows_ = th;
  have_sums_ = false;

  const std::size_t w = static_cast<std::size_t>(width);
  ResizeScratch(&image_, w * height);
  double image_sum = 0.0;
  for (int y = 0; y < height; ++y) {
    const std::uint8_t* row = image.ptr<std::uint8_t>(y);
    float* to = image_.data() + y * w;
    for (int x = 0; x < width; ++x) {
      to[x] = row[x];
      image_sum += row[x];
    }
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
    std::fill(scores->ptr<float>(), scores->ptr<float>() + scores->total(), 1.0f);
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
  have_sums_ = true;

  // The direct sums cost the template's area per shift, the transforms ~3 n^2 log n in all:
  // small looks are matched directly (and exactly), large ones through the spectrum.
  const std::size_t ow = static_cast<std::size_t>(out_w);
  ResizeScratch(&numerators_, ow * out_h);
  const int side = FftSide(width, height);
  const double direct_cost = static_cast<double>(out_w) * out_h * n;
  const double fft_cost = 3.0 * side * side * Log2(side) * kFftCostPerPoint;
  if (side > kMaxFftSide || direct_cost <= fft_cost) {
    DirectNumerators(width, out_w, out_h, tw, th, templ_mean);
  } else {
    FftNumerators(width, height, out_w, out_h, tw, th, templ_mean,
                  image_sum / (static_cast<double>(width) * height));
  }

  for (int y = 0; y < out_h; ++y) {
    float* out = scores->ptr<float>(y);
    const double* numerator = numerators_.data() + y * ow;
    const double* s0 = sums_.data() + y * stride;
    const double* s1 = sums_.data() + (y + th) * stride;
    const double* q0 = squares_.data() + y * stride;
    const double* q1 = squares_.data() + (y + th) * stride;
    for (std::size_t x = 0; x < ow; ++x) {
      const double window_sum = s1[x + tw] - s1[x] - s0[x + tw] + s0[x];
      const double window_squares = q1[x + tw] - q1[x] - q0[x + tw] + q0[x];
      const double spread2 = std::max(window_squares - window_sum * window_sum / n, 0.0);
      // A flat window has no shape to correlate with (and rounding would make one up).
      const double denominator = spread2 <= std::min(0.5, 10 * FLT_EPSILON * window_squares)
                                     ? 0.0
                                     : std::sqrt(spread2) * templ_norm;
      double score = 0.0;
      if (std::abs(numerator[x]) < denominator) {
        score = numerator[x] / denominator;
      } else if (std::abs(numerator[x]) < 1.125 * denominator) {
        score = numerator[x] > 0 ? 1.0 : -1.0;  // rounding just past +-1
      }
      out[x] = static_cast<float>(score);
    }
  }
}

double NccMatcher::WindowVariance(int x, int y) const {
  CV_Assert(have_sums_);
  const std::size_t stride = static_cast<std::size_t>(width_) + 1;
  const auto at = [&](const std::vector<double>& table, int row, int col) {
    return table[static_cast<std::size_t>(row) * stride + static_cast<std::size_t>(col)];
  };
  const auto window = [&](const std::vector<double>& table) {
    return at(table, y + templ_rows_, x + templ_cols_) - at(table, y + templ_rows_, x) -
           at(table, y, x + templ_cols_) + at(table, y, x);
  };
  const double sum = window(sums_), squares = window(squares_);
  const double n = std::max(1.0, static_cast<double>(templ_cols_) * templ_rows_);
  const double mean = sum / n;
  return std::max(squares / n - mean * mean, 0.0);
}

}  // namespace sphere::internal
