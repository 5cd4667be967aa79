#include "sphere/hough_detector.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "sphere/frame_format.hpp"
#include "sphere/internal/detector_checks.hpp"
#include "sphere/internal/scratch_mat.hpp"

namespace sphere {

using internal::ThrowOption;

const char* ToString(HoughMethod method) {
  switch (method) {
    case HoughMethod::kGradient:
      return "gradient";
    case HoughMethod::kGradientAlt:
      return "gradient_alt";
  }
  return "gradient";
}

std::optional<HoughMethod> HoughMethodFromString(std::string_view text) {
  if (text == "gradient") return HoughMethod::kGradient;
  if (text == "gradient_alt") return HoughMethod::kGradientAlt;
  return std::nullopt;
}

void HoughDetector::Options::Validate() const {
  const char* p = "HoughDetector::Options.";
  auto name = [&](const char* f) { return std::string(p) + f; };
  if (!(dp >= 1 && dp <= 4)) ThrowOption(name("dp").c_str(), dp, "must be in 1..4");
  if (!(min_dist_px > 0)) ThrowOption(name("min_dist_px").c_str(), min_dist_px, "must be > 0");
  if (!(canny_threshold >= 1 && canny_threshold <= 1000)) {
    ThrowOption(name("canny_threshold").c_str(), canny_threshold, "must be in 1..1000");
  }
  if (!(accumulator_threshold >= 1 && accumulator_threshold <= 1000)) {
    ThrowOption(name("accumulator_threshold").c_str(), accumulator_threshold, "must be in 1..1000");
  }
  if (!(alt_perfectness > 0 && alt_perfectness <= 1)) {
    ThrowOption(name("alt_perfectness").c_str(), alt_perfectness, "must be in (0, 1]");
  }
  if (!(min_radius_px > 0)) {
    ThrowOption(name("min_radius_px").c_str(), min_radius_px, "must be > 0");
  }
  if (!(max_radius_px >= min_radius_px && max_radius_px <= 1000)) {
    ThrowOption(name("max_radius_px").c_str(), max_radius_px,
                "must be >= min_radius_px and <= 1000");
  }
  if (!(blur_sigma_px >= 0 && blur_sigma_px <= 10)) {
    ThrowOption(name("blur_sigma_px").c_str(), blur_sigma_px, "must be in 0..10");
  }
  if (downscale < 1 || downscale > 8) {
    ThrowOption(name("downscale").c_str(), downscale, "must be in 1..8");
  }
  if (max_candidates < 1 || max_candidates > 10000) {
    ThrowOption(name("max_candidates").c_str(), max_candidates, "must be in 1..10000");
  }
}

namespace {
GradientCircleFinder::Options FinderOptions(const HoughDetector::Options& o) {
  GradientCircleFinder::Options f;
  f.dp = o.dp;
  f.min_dist_px = o.min_dist_px;
  f.canny_threshold = o.canny_threshold;
  f.accumulator_threshold = o.accumulator_threshold;
  f.min_radius_px = o.min_radius_px;
  f.max_radius_px = o.max_radius_px;
  f.blur_sigma_px = o.blur_sigma_px;
  f.downscale = o.downscale;
  f.max_circles = o.max_candidates;
  return f;
}
}  // namespace

HoughDetector::HoughDetector(const Options& options) : options_(options) {
  options_.Validate();
  if (options_.allocation_free && options_.method == HoughMethod::kGradient) {
    finder_.emplace(FinderOptions(options_));
    found_.reserve(static_cast<std::size_t>(options_.max_candidates));
  }
}

void HoughDetector::Reserve(const cv::Size& largest_roi) {
  internal::ScratchMat(&gray_storage_, largest_roi, CV_8U);
  if (finder_) finder_->Reserve(largest_roi);
}

void HoughDetector::Detect(const cv::Mat& frame, const cv::Rect& roi,
                           std::vector<CircleCandidate>* out) {
  internal::CheckFrameAndRoi("HoughDetector::Detect", frame, roi);
  const int s = options_.downscale;
  gray_ = internal::ScratchMat(&gray_storage_, roi.size(), CV_8U);
  ToGray8(frame(roi), &gray_);
  if (finder_) {
    // Downscale and blur included; circles come back in roi coordinates, strongest first.
    finder_->Find(gray_, &found_);
    for (const GradientCircleFinder::Found& f : found_) {
      CircleCandidate c;
      c.circle = Circle{roi.x + f.circle.cx, roi.y + f.circle.cy, f.circle.r};
      if (c.circle.r < options_.min_radius_px || c.circle.r > options_.max_radius_px) continue;
      out->push_back(c);
    }
    return;
  }
  const cv::Mat* src = &gray_;
  if (s > 1) {
    small_ = internal::ScratchMat(
        &small_storage_, cv::Size(std::max(1, roi.width / s), std::max(1, roi.height / s)), CV_8U);
    cv::resize(gray_, small_, small_.size(), 0, 0, cv::INTER_AREA);
    src = &small_;
  }
  if (options_.blur_sigma_px > 0) {
    const double sigma = std::max(0.3, options_.blur_sigma_px / s);
    blurred_ = internal::ScratchMat(&blurred_storage_, src->size(), CV_8U);
    cv::GaussianBlur(*src, blurred_, cv::Size(), sigma, sigma, cv::BORDER_REPLICATE);
    src = &blurred_;
  }
  const int min_r = std::max(1, static_cast<int>(std::floor(options_.min_radius_px / s)));
  const int max_r = std::max(min_r, static_cast<int>(std::ceil(options_.max_radius_px / s)));
  const bool alt = options_.method == HoughMethod::kGradientAlt;
  circles_.clear();
  cv::HoughCircles(*src, circles_, alt ? cv::HOUGH_GRADIENT_ALT : cv::HOUGH_GRADIENT, options_.dp,
                   std::max(1.0, options_.min_dist_px / s), options_.canny_threshold,
                   alt ? options_.alt_perfectness : options_.accumulator_threshold, min_r, max_r);
  const std::size_t n =
      std::min(circles_.size(), static_cast<std::size_t>(options_.max_candidates));
  for (std::size_t i = 0; i < n; ++i) {
    CircleCandidate c;
    c.circle.cx = roi.x + s * circles_[i][0] + 0.5 * (s - 1);
    c.circle.cy = roi.y + s * circles_[i][1] + 0.5 * (s - 1);
    c.circle.r = s * circles_[i][2];
    if (c.circle.r < options_.min_radius_px || c.circle.r > options_.max_radius_px) continue;
    out->push_back(c);
  }
}

}  // namespace sphere
