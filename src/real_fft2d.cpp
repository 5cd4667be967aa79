#include "sphere/internal/real_fft2d.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace sphere::internal {

RealFft2d::RealFft2d(int n) : n_(n) {
  if (n < 4 || n > 1024 || (n & (n - 1)) != 0) {
    std::ostringstream msg;
    msg << "RealFft2d: size is " << n << "; it must be a power of two in [4, 1024]";
    throw std::invalid_argument(msg.str());
  }
  int bits = 0;
  while ((1 << bits) < n) ++bits;
  bit_reverse_.resize(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    int r = 0;
    for (int b = 0; b < bits; ++b) r |= ((i >> b) & 1) << (bits - 1 - b);
    bit_reverse_[static_cast<std::size_t>(i)] = r;
  }
  cos_.resize(static_cast<std::size_t>(n / 2));
  sin_.resize(static_cast<std::size_t>(n / 2));
  for (int k = 0; k < n / 2; ++k) {
    const double a = 2.0 * 3.14159265358979323846 * k / n;
    cos_[static_cast<std::size_t>(k)] = static_cast<float>(std::cos(a));
    sin_[static_cast<std::size_t>(k)] = static_cast<float>(-std::sin(a));
  }
  const std::size_t pair = static_cast<std::size_t>(n) * static_cast<std::size_t>(n / 2);
  const std::size_t half = static_cast<std::size_t>(n) * static_cast<std::size_t>(half_cols());
  pair_re_.resize(pair);
  pair_im_.resize(pair);
  half_re_.resize(half);
  half_im_.resize(half);
}

void RealFft2d::FftColumns(float* re, float* im, int width, int stride, bool inverse) const {
  const int n = n_;
  const std::size_t cols = static_cast<std::size_t>(width);
  const std::size_t w = static_cast<std::size_t>(stride);
  for (int i = 0; i < n; ++i) {
    const int j = bit_reverse_[static_cast<std::size_t>(i)];
    if (j > i) {
      std::swap_ranges(re + i * w, re + i * w + cols, re + j * w);
      std::swap_ranges(im + i * w, im + i * w + cols, im + j * w);
    }
  }
  const float sign = inverse ? -1.0f : 1.0f;
  for (int len = 2; len <= n; len <<= 1) {
    const int half = len >> 1;
    const int step = n / len;
    for (int start = 0; start < n; start += len) {
      for (int k = 0; k < half; ++k) {
        const float wr = cos_[static_cast<std::size_t>(k * step)];
        const float wi = sign * sin_[static_cast<std::size_t>(k * step)];
        float* __restrict ar = re + static_cast<std::size_t>(start + k) * w;
        float* __restrict ai = im + static_cast<std::size_t>(start + k) * w;
        float* __restrict br = re + static_cast<std::size_t>(start + k + half) * w;
        float* __restrict bi = im + static_cast<std::size_t>(start + k + half) * w;
        for (std::size_t m = 0; m < cols; ++m) {
          const float tr = br[m] * wr - bi[m] * wi;
          const float ti = br[m] * wi + bi[m] * wr;
          br[m] = ar[m] - tr;
          bi[m] = ai[m] - ti;
          ar[m] += tr;
          ai[m] += ti;
        }
      }
    }
  }
}

void RealFft2d::Forward(const cv::Mat& image, cv::Mat* spectrum, int nonzero_rows) {
  CV_Assert(image.type() == CV_32FC1 && image.rows == n_ && image.cols == n_);
  CV_Assert(nonzero_rows >= 1 && nonzero_rows <= n_);
  const int n = n_, pairs = n / 2, hc = half_cols();
  // Row pairs holding a nonzero row; the transforms of the others are 0.
  const int active = (nonzero_rows + 1) / 2;
  spectrum->create(n, hc, CV_32FC2);
  // Column j of the pair planes is the complex row (row 2j) + i (row 2j + 1), indexed by x.
  for (int j = 0; j < active; ++j) {
    const float* a = image.ptr<float>(2 * j);
    const float* b = image.ptr<float>(2 * j + 1);
    for (int c = 0; c < n; ++c) {
      pair_re_[static_cast<std::size_t>(c * pairs + j)] = a[c];
      pair_im_[static_cast<std::size_t>(c * pairs + j)] = b[c];
    }
  }
  FftColumns(pair_re_.data(), pair_im_.data(), active, pairs, false);
  // With Z = FFT(a + i b): A[k] = (Z[k] + conj Z[-k]) / 2, B[k] = (Z[k] - conj Z[-k]) / 2i.
  for (int k = 0; k < hc; ++k) {
    const int m = (n - k) & (n - 1);
    const float* zr = pair_re_.data() + k * pairs;
    const float* zi = pair_im_.data() + k * pairs;
    const float* mr = pair_re_.data() + m * pairs;
    const float* mi = pair_im_.data() + m * pairs;
    for (int j = 0; j < active; ++j) {
      const std::size_t ia = static_cast<std::size_t>(2 * j * hc + k);
      const std::size_t ib = ia + static_cast<std::size_t>(hc);
      half_re_[ia] = 0.5f * (zr[j] + mr[j]);
      half_im_[ia] = 0.5f * (zi[j] - mi[j]);
      half_re_[ib] = 0.5f * (zi[j] + mi[j]);
      half_im_[ib] = -0.5f * (zr[j] - mr[j]);
    }
    for (int j = active; j < pairs; ++j) {
      const std::size_t ia = static_cast<std::size_t>(2 * j * hc + k);
      const std::size_t ib = ia + static_cast<std::size_t>(hc);
      half_re_[ia] = half_im_[ia] = half_re_[ib] = half_im_[ib] = 0.0f;
    }
  }
  FftColumns(half_re_.data(), half_im_.data(), hc, hc, false);
  for (int r = 0; r < n; ++r) {
    float* out = spectrum->ptr<float>(r);
    const float* sr = half_re_.data() + r * hc;
    const float* si = half_im_.data() + r * hc;
    for (int k = 0; k < hc; ++k) {
      out[2 * k] = sr[k];
      out[2 * k + 1] = si[k];
    }
  }
}

void RealFft2d::Inverse(const cv::Mat& spectrum, cv::Mat* image, int needed_rows) {
  const int n = n_, pairs = n / 2, hc = half_cols();
  CV_Assert(spectrum.type() == CV_32FC2 && spectrum.rows == n && spectrum.cols == hc);
  CV_Assert(needed_rows >= 1 && needed_rows <= n);
  // Row pairs holding a needed row: each pair's inverse transform is independent of the others.
  const int active = (needed_rows + 1) / 2;
  image->create(n, n, CV_32FC1);
  for (int r = 0; r < n; ++r) {
    const float* in = spectrum.ptr<float>(r);
    float* sr = half_re_.data() + r * hc;
    float* si = half_im_.data() + r * hc;
    for (int k = 0; k < hc; ++k) {
      sr[k] = in[2 * k];
      si[k] = in[2 * k + 1];
    }
  }
  FftColumns(half_re_.data(), half_im_.data(), hc, hc, true);
  // Each row is now the Hermitian half of a real row's spectrum: two of them go through one
  // complex inverse FFT as Z = A + i B, whose real and imaginary parts are the two rows.
  for (int k = 0; k < n; ++k) {
    const bool mirrored = k >= hc;
    const int kk = mirrored ? n - k : k;
    const float conj = mirrored ? -1.0f : 1.0f;
    float* zr = pair_re_.data() + k * pairs;
    float* zi = pair_im_.data() + k * pairs;
    for (int j = 0; j < active; ++j) {
      const std::size_t ia = static_cast<std::size_t>(2 * j * hc + kk);
      const std::size_t ib = ia + static_cast<std::size_t>(hc);
      zr[j] = half_re_[ia] - conj * half_im_[ib];
      zi[j] = conj * half_im_[ia] + half_re_[ib];
    }
  }
  FftColumns(pair_re_.data(), pair_im_.data(), active, pairs, true);
  const float scale = 1.0f / (static_cast<float>(n) * static_cast<float>(n));
  for (int j = 0; j < active; ++j) {
    float* a = image->ptr<float>(2 * j);
    float* b = image->ptr<float>(2 * j + 1);
    for (int c = 0; c < n; ++c) {
      a[c] = pair_re_[static_cast<std::size_t>(c * pairs + j)] * scale;
      b[c] = pair_im_[static_cast<std::size_t>(c * pairs + j)] * scale;
    }
  }
}

double RealFft2d::FullSpectrumEnergy(const cv::Mat& spectrum) const {
  const int hc = half_cols();
  double sum = 0.0;
  for (int r = 0; r < spectrum.rows; ++r) {
    const float* p = spectrum.ptr<float>(r);
    for (int k = 0; k < hc; ++k) {
      const double e = static_cast<double>(p[2 * k]) * p[2 * k] +
                       static_cast<double>(p[2 * k + 1]) * p[2 * k + 1];
      sum += (k == 0 || k == hc - 1) ? e : 2.0 * e;
    }
  }
  return sum;
}

}  // namespace sphere::internal
