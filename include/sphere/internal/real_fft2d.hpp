// Allocation-free 2-D DFT of small real square images whose side is a power of two, for the
// KCF tracker's 32x32 template. cv::dft plans the transform (factors, twiddles, a heap-allocated
// implementation object) on every call, which for a 32x32 patch costs about as much as the
// transform itself; here the tables are built once and every buffer is a member.
//
// A real image's spectrum is Hermitian, so only its columns 0..n/2 are kept ("half spectrum",
// n rows x (n/2 + 1) complex columns, the layout of FFTW's r2c). Rows are transformed two at a
// time as the real and imaginary parts of one complex row (the classic two-real-FFTs-in-one
// trick), so a 2-D transform costs n + 1 complex 1-D FFTs of length n instead of 2n. All 1-D
// FFTs of a pass run at once, along the first axis of a split-complex (separate real and
// imaginary planes) matrix, so each butterfly is a loop over a contiguous row that the
// compiler vectorises; this made a 32x32 transform ~8x cheaper than a scalar FFT per row.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

namespace sphere::internal {

class RealFft2d {
 public:
  // n: side, a power of two in [4, 1024].
  explicit RealFft2d(int n = 32);

  int size() const { return n_; }
  int half_cols() const { return n_ / 2 + 1; }

  // image: n x n CV_32FC1. spectrum: resized to n x (n/2 + 1) CV_32FC2 (row = vertical
  // frequency, column = horizontal frequency 0..n/2); unscaled, as cv::dft.
  // nonzero_rows (1..n): the caller promises that image rows from nonzero_rows on are 0 (a
  // small image zero-padded to the transform's side). Their 1-D transforms are then known to
  // be 0 and are skipped; the other rows go through the same arithmetic, so the spectrum is
  // the same bit for bit (up to the sign of exact zeros), only cheaper.
  void Forward(const cv::Mat& image, cv::Mat* spectrum, int nonzero_rows);
  void Forward(const cv::Mat& image, cv::Mat* spectrum) { Forward(image, spectrum, n_); }
  // Inverse of Forward, scaled by 1 / n^2 (cv::DFT_INVERSE | cv::DFT_SCALE |
  // cv::DFT_REAL_OUTPUT). `spectrum` must be the half spectrum of a real image.
  // needed_rows (1..n): only image rows 0..needed_rows-1 are computed (the same values as with
  // n); the rows after them (up to the next even row) are left unspecified.
  void Inverse(const cv::Mat& spectrum, cv::Mat* image, int needed_rows);
  void Inverse(const cv::Mat& spectrum, cv::Mat* image) { Inverse(spectrum, image, n_); }

  // Parseval: sum over the full spectrum of |X|^2, from the half spectrum (columns 1..n/2-1
  // stand for their mirror images too).
  double FullSpectrumEnergy(const cv::Mat& spectrum) const;

 private:
  // In-place radix-2 FFT along the first axis of the first `width` columns of an n x stride
  // split-complex matrix (every column at once); inverse uses conjugate twiddles and does not
  // scale. Each column's arithmetic does not depend on width.
  void FftColumns(float* re, float* im, int width, int stride, bool inverse) const;

  int n_ = 0;
  std::vector<int> bit_reverse_;
  std::vector<float> cos_, sin_;  // cos and -sin of 2 pi k / n, k < n / 2
  // Split-complex planes: pair_* is n x n/2 (row pairs as complex columns), half_* is
  // n x (n/2 + 1) (the half spectrum).
  std::vector<float> pair_re_, pair_im_, half_re_, half_im_;
};

}  // namespace sphere::internal
