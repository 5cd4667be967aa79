// Zero-mean normalised cross-correlation of a template at every shift inside an image (what
// cv::matchTemplate computes with TM_CCOEFF_NORMED), on grow-only member scratch, so that a
// call per frame allocates nothing once the largest image and template were seen (or
// reserved).
#pragma once

#include <cmath>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/internal/real_fft2d.hpp"

namespace sphere::internal {

// The sums of a zero-mean normalised cross-correlation of template values a with image values
// b, added pair by pair in the caller's order: for a correlation over a mask or at resampled
// positions, which NccMatcher's map of whole windows at integer shifts does not cover. The
// sums are in double and in the order of the Add calls, so a caller's scores do not depend
// on how it was written.
struct NccSums {
  double sa = 0.0, sb = 0.0, saa = 0.0, sbb = 0.0, sab = 0.0, n = 0.0;

  void Add(double a, double b) {
    sa += a;
    sb += b;
    saa += a * a;
    sbb += b * b;
    sab += a * b;
    n += 1.0;
  }
  // In [-1, 1]; -1 when either side is flat or no pair was added (no shape to correlate).
  double Score() const {
    const double va = n > 0 ? saa - sa * sa / n : 0.0, vb = n > 0 ? sbb - sb * sb / n : 0.0;
    return va > 0 && vb > 0 ? (sab - sa * sb / n) / std::sqrt(va * vb) : -1.0;
  }
};

class NccMatcher {
 public:
  // Sets `*scores` to the (image.cols - templ.cols + 1) x (image.rows - templ.rows + 1) CV_32F
  // map of correlations in [-1, 1]: score(x, y) compares `templ` with the image window whose
  // top-left pixel is (x, y). Both images CV_8UC1 (views allowed), templ no larger than image.
  // A flat window scores 0 and a flat template 1 everywhere (as OpenCV). `*scores` is a view
  // into this matcher's storage, valid until the next call. Small templates are correlated
  // directly (exact to float rounding of the score), large ones through the 2-D FFT (~1e-6).
  void Match(const cv::Mat& image, const cv::Mat& templ, cv::Mat* scores);

  // Variance of the gray levels of the last Match's image window at shift (x, y) (inside the
  // map), of the template's size: the same double, bit for bit, as summing the window's
  // pixels and their squares and taking squares / n - mean^2 (floored at 0), because the
  // integral images Match builds hold exact integers. Why: a caller weighing shifts by their
  // contrast measured each window again, ~2.5 M instructions per wide match. Only after a
  // Match whose template was not flat (a flat one builds no integral images).
  double WindowVariance(int x, int y) const;

  // Sizes the scratch for images and templates up to these sizes, so that no later Match
  // within them allocates.
  void Reserve(const cv::Size& largest_image, const cv::Size& largest_templ);

 private:
  static constexpr int kMaxFftSide = 1024;         // RealFft2d's largest; beyond it, direct sums
  static constexpr double kFftCostPerPoint = 2.0;  // direct multiply-adds per transform point
                                                   // and log2 level, measured on this machine

  RealFft2d& FftOfSide(int n);
  // numerators_ (out_w x out_h) = sum over the template of (T - mean T) I at each shift.
  void DirectNumerators(int width, int out_w, int out_h, int tw, int th, double templ_mean);
  void FftNumerators(int width, int height, int out_w, int out_h, int tw, int th, double templ_mean,
                     double image_mean);

  int width_ = 0, templ_cols_ = 0, templ_rows_ = 0;  // the last Match's image and template
  bool have_sums_ = false;             // the last Match built sums_ and squares_ (WindowVariance)
  cv::Mat scores_storage_;             // see internal::ScratchMat
  std::vector<float> image_;           // the image as floats, row-major
  std::vector<float> weights_;         // the template as floats
  std::vector<double> sums_;           // (cols + 1) x (rows + 1) integral image of the pixels
  std::vector<double> squares_;        // and of their squares
  std::vector<double> numerators_;     // out_w x out_h, see DirectNumerators
  std::optional<RealFft2d> ffts_[11];  // by log2 of the side, built on first use (or Reserve)
  cv::Mat padded_image_storage_, padded_templ_storage_, correlation_storage_;
  cv::Mat image_spectrum_storage_, templ_spectrum_storage_;
};

}  // namespace sphere::internal
