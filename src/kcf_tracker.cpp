#include "sphere/kcf_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

#include "sphere/frame_format.hpp"

namespace sphere {
namespace {

[[noreturn]] void ThrowOption(const char* field, double value, const char* rule) {
  std::ostringstream msg;
  msg << "KcfTracker::Options::" << field << " is " << value << "; it must " << rule;
  throw std::invalid_argument(msg.str());
}

bool IsPowerOfTwo(int n) { return n > 0 && (n & (n - 1)) == 0; }

// Sum of |X|^2 over a full complex spectrum divided by N: Parseval's ||x||^2.
double SquaredNormFromSpectrum(const cv::Mat& spectrum) {
  double sum = 0.0;
  for (int r = 0; r < spectrum.rows; ++r) {
    const cv::Vec2f* row = spectrum.ptr<cv::Vec2f>(r);
    for (int c = 0; c < spectrum.cols; ++c) sum += row[c][0] * row[c][0] + row[c][1] * row[c][1];
  }
  return sum / static_cast<double>(spectrum.total());
}

// Index of a circular shift, wrapped to [-n/2, n/2).
int Wrap(int i, int n) { return i >= n / 2 ? i - n : i; }

// Sub-cell offset of the peak from its two neighbours. The response around a match is close
// to the Gaussian label, for which a parabola through the logarithms is exact; plain parabolic
// interpolation would pull the estimate towards the cell centre.
double PeakOffset(double a, double b, double c) {
  if (a > 0.0 && b > 0.0 && c > 0.0) {
    a = std::log(a);
    c = std::log(c);
    b = std::log(b);
  }
  const double denom = a - 2.0 * b + c;
  if (!(std::abs(denom) > 1e-12)) return 0.0;
  return std::clamp(0.5 * (a - c) / denom, -0.5, 0.5);
}

}  // namespace

void KcfTracker::Options::Validate() const {
  if (!IsPowerOfTwo(template_size) || template_size < 16 || template_size > 128) {
    ThrowOption("template_size", template_size, "be a power of two in [16, 128]");
  }
  if (!(padding >= 1.5 && padding <= 8.0)) ThrowOption("padding", padding, "lie in [1.5, 8]");
  if (!(kernel_sigma > 0.0) || !std::isfinite(kernel_sigma)) {
    ThrowOption("kernel_sigma", kernel_sigma, "be finite and > 0");
  }
  if (!(lambda > 0.0) || !std::isfinite(lambda)) ThrowOption("lambda", lambda, "be finite and > 0");
  if (!(output_sigma_factor > 0.0 && output_sigma_factor <= 0.5)) {
    ThrowOption("output_sigma_factor", output_sigma_factor, "lie in (0, 0.5]");
  }
  if (!(interp_factor > 0.0 && interp_factor <= 1.0)) {
    ThrowOption("interp_factor", interp_factor, "lie in (0, 1]");
  }
  if (!(reseed_interp_factor > 0.0 && reseed_interp_factor <= 1.0)) {
    ThrowOption("reseed_interp_factor", reseed_interp_factor, "lie in (0, 1]");
  }
  if (!(min_psr >= 0.0) || !std::isfinite(min_psr)) {
    ThrowOption("min_psr", min_psr, "be finite and >= 0");
  }
  if (!(min_peak >= 0.0 && min_peak < 1.0)) ThrowOption("min_peak", min_peak, "lie in [0, 1)");
  if (refine_passes < 0 || refine_passes > 3) {
    ThrowOption("refine_passes", refine_passes, "lie in [0, 3]");
  }
}

KcfTracker::KcfTracker(const Options& options) : options_(options) {
  options_.Validate();
  const int n = options_.template_size;
  cv::createHanningWindow(window_, cv::Size(n, n), CV_32F);
  // Gaussian regression target with its peak at shift (0, 0), wrapped circularly, so the
  // response's argmax is directly the displacement (paper, section 5.3).
  const double target_cells = n / options_.padding;
  const double sigma = options_.output_sigma_factor * target_cells;
  exclusion_half_width_ = std::max(2, static_cast<int>(std::ceil(2.5 * sigma)));
  cv::Mat label(n, n, CV_32F);
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < n; ++c) {
      const double dy = Wrap(r, n), dx = Wrap(c, n);
      label.at<float>(r, c) =
          static_cast<float>(std::exp(-0.5 * (dx * dx + dy * dy) / (sigma * sigma)));
    }
  }
  cv::dft(label, label_f_, cv::DFT_COMPLEX_OUTPUT);
}

internal::PatchFrame KcfTracker::FrameAt(const cv::Point2d& centre) const {
  internal::PatchFrame where;
  where.centre = centre;
  where.size = options_.template_size;
  where.cells_per_px = options_.template_size / (options_.padding * 2.0 * radius_px_);
  return where;
}

void KcfTracker::set_radius_px(double radius_px) {
  if (radius_px > 0.0 && std::isfinite(radius_px)) radius_px_ = radius_px;
}

void KcfTracker::ExtractFeatures(const cv::Mat& frame, const internal::PatchFrame& where,
                                 cv::Mat* spectrum, double* squared_norm) {
  internal::SamplePatch(frame, where, &patch8_);
  patch8_.convertTo(features_, CV_32F);
  // Contrast normalisation makes the model indifferent to the global gain and offset changes
  // of the brightness and low-light footage; the window suppresses the circular-shift seams.
  cv::Scalar mean, stddev;
  cv::meanStdDev(features_, mean, stddev);
  const double scale = 1.0 / std::max(stddev[0], 1.0);
  features_.convertTo(features_, CV_32F, scale, -mean[0] * scale);
  cv::multiply(features_, window_, features_);
  *squared_norm = features_.dot(features_);
  cv::dft(features_, *spectrum, cv::DFT_COMPLEX_OUTPUT);
}

void KcfTracker::GaussianCorrelation(const cv::Mat& xf, double xx, const cv::Mat& yf, double yy,
                                     cv::Mat* kf) {
  cv::mulSpectrums(xf, yf, product_, 0, /*conjB=*/true);
  cv::dft(product_, spatial_, cv::DFT_INVERSE | cv::DFT_SCALE | cv::DFT_REAL_OUTPUT);
  const double numel = static_cast<double>(spatial_.total());
  const double inv = -1.0 / (options_.kernel_sigma * options_.kernel_sigma * numel);
  for (int r = 0; r < spatial_.rows; ++r) {
    float* row = spatial_.ptr<float>(r);
    for (int c = 0; c < spatial_.cols; ++c) {
      const double d = std::max(0.0, xx + yy - 2.0 * row[c]);
      row[c] = static_cast<float>(d * inv);
    }
  }
  cv::exp(spatial_, spatial_);
  cv::dft(spatial_, *kf, cv::DFT_COMPLEX_OUTPUT);
}

void KcfTracker::Init(const cv::Mat& frame, const Circle& circle) {
  const std::string problem = DescribeFrameProblem(frame);
  if (!problem.empty()) throw std::invalid_argument("KcfTracker::Init: " + problem);
  if (!(circle.r > 0.0) || !std::isfinite(circle.r) || !std::isfinite(circle.cx) ||
      !std::isfinite(circle.cy)) {
    std::ostringstream msg;
    msg << "KcfTracker::Init: circle (" << circle.cx << ", " << circle.cy << ", r " << circle.r
        << ") is an empty box; the radius must be finite and > 0";
    throw std::invalid_argument(msg.str());
  }
  if (circle.cx + circle.r < -0.5 || circle.cy + circle.r < -0.5 ||
      circle.cx - circle.r > frame.cols - 0.5 || circle.cy - circle.r > frame.rows - 0.5) {
    std::ostringstream msg;
    msg << "KcfTracker::Init: circle (" << circle.cx << ", " << circle.cy << ", r " << circle.r
        << ") lies outside the " << frame.cols << "x" << frame.rows << " frame";
    throw std::invalid_argument(msg.str());
  }
  initialized_ = true;
  Learn(frame, circle, 1.0);
}

void KcfTracker::Learn(const cv::Mat& frame, const Circle& circle, double rate) {
  if (!initialized_) return;
  set_radius_px(circle.r);
  double xx = 0.0;
  ExtractFeatures(frame, FrameAt({circle.cx, circle.cy}), &xf_, &xx);
  GaussianCorrelation(xf_, xx, xf_, xx, &kf_);
  // alpha_f = y_f / (k_f + lambda), a complex division per frequency (paper, eq. 17).
  cv::Mat alphaf = product_;  // reuse the scratch spectrum
  alphaf.create(kf_.size(), CV_32FC2);
  const float lambda = static_cast<float>(options_.lambda);
  for (int r = 0; r < kf_.rows; ++r) {
    const cv::Vec2f* k = kf_.ptr<cv::Vec2f>(r);
    const cv::Vec2f* y = label_f_.ptr<cv::Vec2f>(r);
    cv::Vec2f* a = alphaf.ptr<cv::Vec2f>(r);
    for (int c = 0; c < kf_.cols; ++c) {
      const float kr = k[c][0] + lambda, ki = k[c][1];
      const float inv = 1.0f / (kr * kr + ki * ki);
      a[c][0] = (y[c][0] * kr + y[c][1] * ki) * inv;
      a[c][1] = (y[c][1] * kr - y[c][0] * ki) * inv;
    }
  }
  if (rate >= 1.0 || model_xf_.empty()) {
    xf_.copyTo(model_xf_);
    alphaf.copyTo(model_alphaf_);
  } else {
    cv::addWeighted(model_xf_, 1.0 - rate, xf_, rate, 0.0, model_xf_);
    cv::addWeighted(model_alphaf_, 1.0 - rate, alphaf, rate, 0.0, model_alphaf_);
  }
  model_xx_ = SquaredNormFromSpectrum(model_xf_);
}

KcfResult KcfTracker::DetectOnce(const cv::Mat& frame, const cv::Point2d& search_centre) {
  KcfResult result;
  result.centre = search_centre;
  if (!initialized_) return result;
  const internal::PatchFrame where = FrameAt(search_centre);
  double zz = 0.0;
  ExtractFeatures(frame, where, &zf_, &zz);
  GaussianCorrelation(zf_, zz, model_xf_, model_xx_, &kf_);
  cv::mulSpectrums(model_alphaf_, kf_, product_, 0);
  cv::dft(product_, response_, cv::DFT_INVERSE | cv::DFT_SCALE | cv::DFT_REAL_OUTPUT);

  double max_value = 0.0;
  cv::Point max_loc;
  cv::minMaxLoc(response_, nullptr, &max_value, nullptr, &max_loc);
  const int n = response_.rows;
  auto at = [&](int r, int c) {
    return static_cast<double>(response_.at<float>((r + n) % n, (c + n) % n));
  };
  const double dx = Wrap(max_loc.x, n) + PeakOffset(at(max_loc.y, max_loc.x - 1), max_value,
                                                    at(max_loc.y, max_loc.x + 1));
  const double dy = Wrap(max_loc.y, n) + PeakOffset(at(max_loc.y - 1, max_loc.x), max_value,
                                                    at(max_loc.y + 1, max_loc.x));

  // PSR (Bolme et al. 2010): peak against the mean and spread of the response outside a
  // window around it; a flat or multi-modal response means the marker was not found.
  double sum = 0.0, sum_sq = 0.0;
  int count = 0;
  const int w = exclusion_half_width_;
  for (int r = 0; r < n; ++r) {
    const int ddy = std::abs(Wrap((r - max_loc.y + n) % n, n));
    const float* row = response_.ptr<float>(r);
    for (int c = 0; c < n; ++c) {
      const int ddx = std::abs(Wrap((c - max_loc.x + n) % n, n));
      if (ddy <= w && ddx <= w) continue;
      sum += row[c];
      sum_sq += static_cast<double>(row[c]) * row[c];
      ++count;
    }
  }
  const double mean = sum / std::max(count, 1);
  const double var = std::max(0.0, sum_sq / std::max(count, 1) - mean * mean);
  result.peak = max_value;
  result.psr = std::max(0.0, (max_value - mean) / std::max(std::sqrt(var), 1e-6));
  result.lost = result.psr < options_.min_psr || result.peak < options_.min_peak;
  if (!result.lost) {
    result.centre = {search_centre.x + dx / where.cells_per_px,
                     search_centre.y + dy / where.cells_per_px};
  }
  return result;
}

KcfResult KcfTracker::Detect(const cv::Mat& frame, const cv::Point2d& search_centre) {
  KcfResult result = DetectOnce(frame, search_centre);
  // The cosine window, applied around the search centre, attenuates the far side of a marker
  // that moved and so biases the peak towards the centre (by ~1 % of the displacement here).
  // Searching again from the found centre removes most of it.
  for (int pass = 0; pass < options_.refine_passes && !result.lost; ++pass) {
    const double moved_cells =
        std::hypot(result.centre.x - search_centre.x, result.centre.y - search_centre.y) *
        FrameAt(search_centre).cells_per_px;
    if (moved_cells < 0.25) break;
    const KcfResult refined = DetectOnce(frame, result.centre);
    if (refined.lost) break;
    result = refined;
  }
  return result;
}

KcfResult KcfTracker::Update(const cv::Mat& frame, const cv::Point2d& search_centre) {
  const KcfResult result = Detect(frame, search_centre);
  if (!result.lost) {
    Learn(frame, Circle{result.centre.x, result.centre.y, radius_px_}, options_.interp_factor);
  }
  return result;
}

void KcfTracker::Reseed(const cv::Mat& frame, const Circle& circle) {
  if (!initialized_) {
    Init(frame, circle);
    return;
  }
  if (!(circle.r > 0.0) || !std::isfinite(circle.r)) return;
  Learn(frame, circle, options_.reseed_interp_factor);
}

KcfTracker::KcfTracker() : KcfTracker(Options()) {}

}  // namespace sphere
