#include "sphere/marker_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "sphere/frame_format.hpp"

namespace sphere {
namespace {

[[noreturn]] void ThrowOption(const char* field, double value, const char* rule) {
  std::ostringstream msg;
  msg << "MarkerTracker::Options::" << field << " is " << value << "; it must " << rule;
  throw std::invalid_argument(msg.str());
}

}  // namespace

const char* ToString(TrackStatus status) {
  switch (status) {
    case TrackStatus::kTracking:
      return "tracking";
    case TrackStatus::kLost:
      return "lost";
    case TrackStatus::kFrameMismatch:
      return "frame_mismatch";
  }
  return "lost";
}

std::optional<TrackStatus> TrackStatusFromString(std::string_view text) {
  for (TrackStatus s : {TrackStatus::kTracking, TrackStatus::kLost, TrackStatus::kFrameMismatch}) {
    if (text == ToString(s)) return s;
  }
  return std::nullopt;
}

void MarkerTracker::Options::Validate() const {
  kcf.Validate();
  points.Validate();
  if (!(kcf_centre_weight >= 0.0 && kcf_centre_weight <= 1.0)) {
    ThrowOption("kcf_centre_weight", kcf_centre_weight, "lie in [0, 1]");
  }
  if (!(agreement_radius_fraction > 0.0) || !std::isfinite(agreement_radius_fraction)) {
    ThrowOption("agreement_radius_fraction", agreement_radius_fraction, "be finite and > 0");
  }
  if (!(min_radius_px > 0.0) || !std::isfinite(min_radius_px)) {
    ThrowOption("min_radius_px", min_radius_px, "be finite and > 0");
  }
  if (!(max_radius_px > min_radius_px) || !std::isfinite(max_radius_px)) {
    ThrowOption("max_radius_px", max_radius_px, "be finite and > min_radius_px");
  }
  if (!(full_confidence_psr > kcf.min_psr) || !std::isfinite(full_confidence_psr)) {
    ThrowOption("full_confidence_psr", full_confidence_psr, "be finite and > kcf.min_psr");
  }
}

MarkerTracker::MarkerTracker(const Options& options)
    : options_(options), kcf_(options.kcf), points_(options.points) {
  options_.Validate();
}

void MarkerTracker::Init(const cv::Mat& frame, const Circle& circle) {
  const std::string problem = DescribeFrameProblem(frame);
  if (!problem.empty()) throw std::invalid_argument("MarkerTracker::Init: " + problem);
  if (!(circle.r > 0.0) || !std::isfinite(circle.r) || !std::isfinite(circle.cx) ||
      !std::isfinite(circle.cy)) {
    std::ostringstream msg;
    msg << "MarkerTracker::Init: circle (" << circle.cx << ", " << circle.cy << ", r " << circle.r
        << ") is an empty box; the radius must be finite and > 0";
    throw std::invalid_argument(msg.str());
  }
  if (circle.cx + circle.r < -0.5 || circle.cy + circle.r < -0.5 ||
      circle.cx - circle.r > frame.cols - 0.5 || circle.cy - circle.r > frame.rows - 0.5) {
    std::ostringstream msg;
    msg << "MarkerTracker::Init: circle (" << circle.cx << ", " << circle.cy << ", r " << circle.r
        << ") lies outside the " << frame.cols << "x" << frame.rows << " frame";
    throw std::invalid_argument(msg.str());
  }
  kcf_.Init(frame, circle);
  points_.Init(frame, circle);
  circle_ = circle;
  frame_size_ = frame.size();
  initialized_ = true;
}

TrackResult MarkerTracker::Update(const cv::Mat& frame,
                                  const std::optional<cv::Point2d>& predicted_centre) {
  TrackResult result;
  result.estimate = circle_;
  if (!initialized_) {
    result.reason = "MarkerTracker::Update called before Init";
    return result;
  }
  const std::string problem = DescribeFrameProblem(frame);
  if (!problem.empty() || frame.size() != frame_size_) {
    result.status = TrackStatus::kFrameMismatch;
    if (!problem.empty()) {
      result.reason = problem;
    } else {
      std::ostringstream msg;
      msg << "frame is " << frame.cols << "x" << frame.rows
          << " but the tracker was initialised on " << frame_size_.width << "x"
          << frame_size_.height;
      result.reason = msg.str();
    }
    return result;
  }

  const cv::Point2d search = predicted_centre.value_or(cv::Point2d(circle_.cx, circle_.cy));
  const KcfResult kcf = kcf_.Detect(frame, search);
  const PointTrackResult lk = points_.Update(frame, kcf.lost ? search : kcf.centre);
  result.kcf_psr = kcf.psr;
  result.points_tracked = lk.points_tracked;

  if (kcf.lost && lk.lost) {
    result.status = TrackStatus::kLost;
    result.estimate = Circle{search.x, search.y, circle_.r};
    std::ostringstream msg;
    msg << "KCF peak-to-sidelobe ratio " << kcf.psr << " < " << options_.kcf.min_psr << " and "
        << lk.points_tracked << " points tracked < " << options_.points.min_points;
    result.reason = msg.str();
    return result;
  }

  cv::Point2d centre;
  if (!kcf.lost && !lk.lost) {
    const cv::Point2d lk_centre(lk.circle.cx, lk.circle.cy);
    const cv::Point2d diff = kcf.centre - lk_centre;
    if (std::hypot(diff.x, diff.y) <= options_.agreement_radius_fraction * circle_.r) {
      const double w = options_.kcf_centre_weight;
      centre = w * kcf.centre + (1.0 - w) * lk_centre;
    } else {
      // Points that slid onto the background disagree with the appearance model; the model,
      // trained on the whole patch, is the more reliable of the two.
      centre = kcf.centre;
    }
  } else if (!kcf.lost) {
    centre = kcf.centre;
  } else {
    centre = {lk.circle.cx, lk.circle.cy};
  }
  const double radius = std::clamp(lk.lost ? circle_.r : circle_.r * lk.scale,
                                   options_.min_radius_px, options_.max_radius_px);
  circle_ = Circle{centre.x, centre.y, radius};
  points_.SetEstimate(circle_);
  kcf_.set_radius_px(radius);
  // Deferred: when the engine re-seeds on a detection of this frame next, that learning
  // replaces this one and the step saves three of its DFTs.
  if (!kcf.lost) kcf_.LearnDeferred(frame, circle_, options_.kcf.interp_factor);

  const double psr_part = std::clamp(
      (kcf.psr - options_.kcf.min_psr) / (options_.full_confidence_psr - options_.kcf.min_psr), 0.0,
      1.0);
  const double points_part =
      points_.points_seeded() > 0
          ? std::min(1.0, static_cast<double>(lk.points_tracked) / points_.points_seeded())
          : 0.0;
  result.confidence = 0.6 * psr_part + 0.4 * points_part;
  result.status = TrackStatus::kTracking;
  result.estimate = circle_;
  return result;
}

void MarkerTracker::Reseed(const cv::Mat& frame, const Circle& detected) {
  if (!initialized_) {
    Init(frame, detected);
    return;
  }
  if (!(detected.r > 0.0) || !std::isfinite(detected.r) || frame.size() != frame_size_ ||
      !DescribeFrameProblem(frame).empty()) {
    return;
  }
  kcf_.Reseed(frame, detected);
  points_.Reseed(frame, detected);
  circle_ = detected;
}

MarkerTracker::MarkerTracker() : MarkerTracker(Options()) {}

}  // namespace sphere
