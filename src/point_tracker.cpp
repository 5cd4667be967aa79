#include "sphere/point_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "sphere/frame_format.hpp"

namespace sphere {
namespace {

[[noreturn]] void ThrowOption(const char* field, double value, const char* rule) {
  std::ostringstream msg;
  msg << "PointTracker::Options::" << field << " is " << value << "; it must " << rule;
  throw std::invalid_argument(msg.str());
}

// Median by partial sort; reorders `values`, which must not be empty.
double Median(std::vector<double>* values) {
  auto mid = values->begin() + static_cast<std::ptrdiff_t>(values->size() / 2);
  std::nth_element(values->begin(), mid, values->end());
  double m = *mid;
  if (values->size() % 2 == 0) m = 0.5 * (m + *std::max_element(values->begin(), mid));
  return m;
}

constexpr double kTwoPi = 6.283185307179586;

}  // namespace

void PointTracker::Options::Validate() const {
  if (rim_points < 4 || rim_points > 64) ThrowOption("rim_points", rim_points, "lie in [4, 64]");
  if (inner_points < 0 || inner_points > 64) {
    ThrowOption("inner_points", inner_points, "lie in [0, 64]");
  }
  if (!(inner_ring_fraction > 0.0 && inner_ring_fraction < 1.0)) {
    ThrowOption("inner_ring_fraction", inner_ring_fraction, "lie in (0, 1)");
  }
  if (!(normalized_radius_px >= 4.0 && normalized_radius_px <= 32.0)) {
    ThrowOption("normalized_radius_px", normalized_radius_px, "lie in [4, 32]");
  }
  if (window_size < 5 || window_size > 31 || window_size % 2 == 0) {
    ThrowOption("window_size", window_size, "be odd and lie in [5, 31]");
  }
  if (patch_size < 16 || patch_size > 256 ||
      patch_size < 2.0 * normalized_radius_px + window_size) {
    ThrowOption("patch_size", patch_size,
                "lie in [16, 256] and exceed 2 * normalized_radius_px + window_size");
  }
  if (pyramid_levels < 0 || pyramid_levels > 5) {
    ThrowOption("pyramid_levels", pyramid_levels, "lie in [0, 5]");
  }
  if (!(max_fb_error_px > 0.0) || !std::isfinite(max_fb_error_px)) {
    ThrowOption("max_fb_error_px", max_fb_error_px, "be finite and > 0");
  }
  if (!(min_tracked_fraction > 0.0 && min_tracked_fraction <= 1.0)) {
    ThrowOption("min_tracked_fraction", min_tracked_fraction, "lie in (0, 1]");
  }
  if (min_points < 2) ThrowOption("min_points", min_points, "be >= 2");
  if (!(max_scale_step > 1.0) || !std::isfinite(max_scale_step)) {
    ThrowOption("max_scale_step", max_scale_step, "be finite and > 1");
  }
}

PointTracker::PointTracker(const Options& options) : options_(options) {
  options_.Validate();
  const std::size_t n = static_cast<std::size_t>(options_.rim_points + options_.inner_points);
  points_.reserve(n);
  prev_patch_pts_.reserve(n);
  next_patch_pts_.reserve(n);
  back_patch_pts_.reserve(n);
  status_.reserve(n);
  back_status_.reserve(n);
  errors_.reserve(n);
  kept_prev_.reserve(n);
  kept_next_.reserve(n);
  dx_.reserve(n);
  dy_.reserve(n);
  ratios_.reserve(n * (n - 1) / 2);
}

internal::PatchFrame PointTracker::FrameFor(const cv::Point2d& centre, double radius_px) const {
  internal::PatchFrame where;
  where.centre = centre;
  where.size = options_.patch_size;
  where.cells_per_px = options_.normalized_radius_px / radius_px;
  return where;
}

void PointTracker::Init(const cv::Mat& frame, const Circle& circle) {
  const std::string problem = DescribeFrameProblem(frame);
  if (!problem.empty()) throw std::invalid_argument("PointTracker::Init: " + problem);
  if (!(circle.r > 0.0) || !std::isfinite(circle.r) || !std::isfinite(circle.cx) ||
      !std::isfinite(circle.cy)) {
    std::ostringstream msg;
    msg << "PointTracker::Init: circle (" << circle.cx << ", " << circle.cy << ", r " << circle.r
        << ") is an empty box; the radius must be finite and > 0";
    throw std::invalid_argument(msg.str());
  }
  if (circle.cx + circle.r < -0.5 || circle.cy + circle.r < -0.5 ||
      circle.cx - circle.r > frame.cols - 0.5 || circle.cy - circle.r > frame.rows - 0.5) {
    std::ostringstream msg;
    msg << "PointTracker::Init: circle (" << circle.cx << ", " << circle.cy << ", r " << circle.r
        << ") lies outside the " << frame.cols << "x" << frame.rows << " frame";
    throw std::invalid_argument(msg.str());
  }
  Seed(frame, circle);
  initialized_ = true;
}

void PointTracker::Seed(const cv::Mat& frame, const Circle& circle) {
  circle_ = circle;
  prev_frame_ = FrameFor({circle.cx, circle.cy}, circle.r);
  internal::SamplePatch(frame, prev_frame_, &prev_patch_, &colour_scratch_);
  points_.clear();
  for (int i = 0; i < options_.rim_points; ++i) {
    const double a = kTwoPi * i / options_.rim_points;
    points_.emplace_back(circle.cx + circle.r * std::cos(a), circle.cy + circle.r * std::sin(a));
  }
  // The inner ring is rotated by half a step so its points sit between the rim's.
  const double inner_r = options_.inner_ring_fraction * circle.r;
  for (int i = 0; i < options_.inner_points; ++i) {
    const double a = kTwoPi * (i + 0.5) / options_.inner_points;
    points_.emplace_back(circle.cx + inner_r * std::cos(a), circle.cy + inner_r * std::sin(a));
  }
  points_seeded_ = static_cast<int>(points_.size());
}

void PointTracker::Reseed(const cv::Mat& frame, const Circle& circle) {
  if (!initialized_) {
    Init(frame, circle);
    return;
  }
  if (!(circle.r > 0.0) || !std::isfinite(circle.r)) return;
  Seed(frame, circle);
}

void PointTracker::SetEstimate(const Circle& circle) {
  if (circle.r > 0.0 && std::isfinite(circle.r)) circle_ = circle;
}

PointTrackResult PointTracker::Update(const cv::Mat& frame) {
  return Update(frame, {circle_.cx, circle_.cy});
}

PointTrackResult PointTracker::Update(const cv::Mat& frame, const cv::Point2d& expected_centre) {
  PointTrackResult result;
  result.circle = circle_;
  if (!initialized_ || points_.empty()) return result;

  // Both patches share the previous patch's scale: LK assumes the marker has the same size in
  // the two images it compares.
  internal::PatchFrame next_frame = prev_frame_;
  next_frame.centre = expected_centre;
  internal::SamplePatch(frame, next_frame, &next_patch_, &colour_scratch_);

  const cv::Point2d shift(expected_centre.x - circle_.cx, expected_centre.y - circle_.cy);
  prev_patch_pts_.clear();
  next_patch_pts_.clear();
  for (const cv::Point2d& p : points_) {
    prev_patch_pts_.push_back(prev_frame_.ToPatch(p));
    next_patch_pts_.push_back(next_frame.ToPatch(p + shift));
  }
  const cv::Size window(options_.window_size, options_.window_size);
  const cv::TermCriteria criteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 20, 0.01);
  cv::calcOpticalFlowPyrLK(prev_patch_, next_patch_, prev_patch_pts_, next_patch_pts_, status_,
                           errors_, window, options_.pyramid_levels, criteria,
                           cv::OPTFLOW_USE_INITIAL_FLOW);
  back_patch_pts_.assign(prev_patch_pts_.begin(), prev_patch_pts_.end());
  cv::calcOpticalFlowPyrLK(next_patch_, prev_patch_, next_patch_pts_, back_patch_pts_, back_status_,
                           errors_, window, options_.pyramid_levels, criteria,
                           cv::OPTFLOW_USE_INITIAL_FLOW);

  kept_prev_.clear();
  kept_next_.clear();
  const float max_fb_sq = static_cast<float>(options_.max_fb_error_px * options_.max_fb_error_px);
  const float limit = static_cast<float>(options_.patch_size - 1);
  for (std::size_t i = 0; i < points_.size(); ++i) {
    if (!status_[i] || !back_status_[i]) continue;
    const cv::Point2f fb = back_patch_pts_[i] - prev_patch_pts_[i];
    if (fb.dot(fb) > max_fb_sq) continue;
    const cv::Point2f& q = next_patch_pts_[i];
    if (!(q.x >= 0.0f && q.y >= 0.0f && q.x <= limit && q.y <= limit)) continue;
    kept_prev_.push_back(points_[i]);
    kept_next_.push_back(next_frame.ToImage(q));
  }
  result.points_tracked = static_cast<int>(kept_next_.size());

  bool ok = result.points_tracked >= options_.min_points;
  double scale = 1.0;
  cv::Point2d translation;
  if (ok) {
    dx_.clear();
    dy_.clear();
    for (std::size_t i = 0; i < kept_next_.size(); ++i) {
      dx_.push_back(kept_next_[i].x - kept_prev_[i].x);
      dy_.push_back(kept_next_[i].y - kept_prev_[i].y);
    }
    translation = {Median(&dx_), Median(&dy_)};
    // Pairs closer than a third of the radius give ratios dominated by tracking noise.
    ratios_.clear();
    const double min_dist_sq = (circle_.r / 3.0) * (circle_.r / 3.0);
    for (std::size_t i = 0; i < kept_prev_.size(); ++i) {
      for (std::size_t j = i + 1; j < kept_prev_.size(); ++j) {
        const cv::Point2d a = kept_prev_[i] - kept_prev_[j];
        const double prev_sq = a.dot(a);
        if (prev_sq < min_dist_sq) continue;
        const cv::Point2d b = kept_next_[i] - kept_next_[j];
        ratios_.push_back(std::sqrt(b.dot(b) / prev_sq));
      }
    }
    if (!ratios_.empty()) scale = Median(&ratios_);
    ok = !ratios_.empty() && scale <= options_.max_scale_step &&
         scale >= 1.0 / options_.max_scale_step;
  }

  if (!ok) {
    // Keep the estimate where the caller expects the marker and start over from there.
    Seed(frame, Circle{expected_centre.x, expected_centre.y, circle_.r});
    result.circle = circle_;
    return result;
  }

  result.lost = false;
  result.translation = translation;
  result.scale = scale;
  circle_ = Circle{circle_.cx + translation.x, circle_.cy + translation.y, circle_.r * scale};
  result.circle = circle_;
  points_.assign(kept_next_.begin(), kept_next_.end());

  if (result.points_tracked < options_.min_tracked_fraction * points_seeded_) {
    Seed(frame, circle_);
    return result;
  }
  // Re-sample the stored patch only when the marker's scale or place in it has drifted enough
  // to matter; otherwise the patch just tracked into serves as the next previous one.
  const double wanted_cells_per_px = options_.normalized_radius_px / circle_.r;
  const double offset_px =
      std::hypot(circle_.cx - next_frame.centre.x, circle_.cy - next_frame.centre.y);
  if (std::abs(wanted_cells_per_px / next_frame.cells_per_px - 1.0) > 0.03 ||
      offset_px * next_frame.cells_per_px > 0.125 * options_.patch_size) {
    prev_frame_ = FrameFor({circle_.cx, circle_.cy}, circle_.r);
    internal::SamplePatch(frame, prev_frame_, &prev_patch_, &colour_scratch_);
  } else {
    std::swap(prev_patch_, next_patch_);
    prev_frame_ = next_frame;
  }
  return result;
}

PointTracker::PointTracker() : PointTracker(Options()) {}

}  // namespace sphere
