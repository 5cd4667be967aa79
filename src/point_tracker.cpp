#include "sphere/point_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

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

// Maps the patch to a fixed mean and contrast, then fades the background, in one pass.
// Contrast: LK assumes constant brightness, which mains flicker (alternating frame to frame at
// 240 fps) and gain changes break; normalising both patches the same way restores it.
// Background: faded to the mean of the band just outside the marker, so the marker's own edge
// keeps its contrast and the blend creates no new edge.
void PointTracker::NormalizeAndSuppressBackground(cv::Mat* patch) const {
  cv::Scalar mean, stddev;
  cv::meanStdDev(*patch, mean, stddev);
  const float alpha = static_cast<float>(40.0 / std::max(stddev[0], 1.0));
  const float beta = static_cast<float>(128.0 - alpha * mean[0]);
  const bool fade = !background_weight_.empty();
  float fill = 0.0f;
  if (fade) {
    double band_sum = 0.0;
    for (const int i : band_pixels_) band_sum += patch->data[i];
    const double band_mean =
        band_pixels_.empty() ? mean[0] : band_sum / static_cast<double>(band_pixels_.size());
    fill = std::clamp(static_cast<float>(alpha * band_mean + beta), 0.0f, 255.0f);
  }
  const int rows = patch->rows, cols = patch->cols;
  for (int r = 0; r < rows; ++r) {
    unsigned char* row = patch->ptr<unsigned char>(r);
    if (fade) {
      const float* w = background_weight_.ptr<float>(r);
      for (int c = 0; c < cols; ++c) {
        const float v = std::clamp(alpha * row[c] + beta, 0.0f, 255.0f);
        row[c] = static_cast<unsigned char>(w[c] * v + (1.0f - w[c]) * fill + 0.5f);
      }
    } else {
      for (int c = 0; c < cols; ++c) {
        row[c] = static_cast<unsigned char>(std::clamp(alpha * row[c] + beta, 0.0f, 255.0f) + 0.5f);
      }
    }
  }
}

void PointTracker::ToEdgeStrength(cv::Mat* patch) {
  if (!options_.track_gradient_magnitude) return;
  // 3x3 Sobel (reflect-101 border, as cv::Sobel) by hand on a padded copy: cv::Sobel builds
  // and allocates a filter engine on every call, which on a 48x48 patch costs more than the
  // filtering.
  const int rows = patch->rows, cols = patch->cols;
  edge_source_.create(rows + 2, cols + 2, CV_8U);
  auto reflect = [](int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); };
  for (int r = -1; r <= rows; ++r) {
    const unsigned char* s = patch->ptr<unsigned char>(reflect(r, rows));
    unsigned char* d = edge_source_.ptr<unsigned char>(r + 1);
    std::copy(s, s + cols, d + 1);
    d[0] = s[1];
    d[cols + 1] = s[cols - 2];
  }
  for (int r = 0; r < rows; ++r) {
    const unsigned char* a = edge_source_.ptr<unsigned char>(r) + 1;
    const unsigned char* b = edge_source_.ptr<unsigned char>(r + 1) + 1;
    const unsigned char* c = edge_source_.ptr<unsigned char>(r + 2) + 1;
    unsigned char* out = patch->ptr<unsigned char>(r);
    for (int x = 0; x < cols; ++x) {
      const int gx = (a[x + 1] - a[x - 1]) + 2 * (b[x + 1] - b[x - 1]) + (c[x + 1] - c[x - 1]);
      const int gy = (c[x - 1] - a[x - 1]) + 2 * (c[x] - a[x]) + (c[x + 1] - a[x + 1]);
      // |gx| + |gy| (L1) is enough for LK and cheaper than the Euclidean norm; 8-bit with a
      // fixed scale so both patches of a comparison are mapped alike.
      out[x] = static_cast<unsigned char>(std::min((std::abs(gx) + std::abs(gy)) / 4, 255));
    }
  }
}

void PointTracker::Options::Validate() const {
  if (rim_points < 4 || rim_points > 64) ThrowOption("rim_points", rim_points, "lie in [4, 64]");
  if (!(rim_ring_fraction > 0.0 && rim_ring_fraction <= 1.5)) {
    ThrowOption("rim_ring_fraction", rim_ring_fraction, "lie in (0, 1.5]");
  }
  if (inner_points < 0 || inner_points > 64) {
    ThrowOption("inner_points", inner_points, "lie in [0, 64]");
  }
  if (!(inner_ring_fraction > 0.0 && inner_ring_fraction < 1.0)) {
    ThrowOption("inner_ring_fraction", inner_ring_fraction, "lie in (0, 1)");
  }
  if (!(normalized_radius_px >= 4.0 && normalized_radius_px <= 32.0)) {
    ThrowOption("normalized_radius_px", normalized_radius_px, "lie in [4, 32]");
  }
  if (background_fade_start != 0.0 &&
      !(background_fade_start >= 1.0 && background_fade_end > background_fade_start &&
        background_fade_end * normalized_radius_px <= 0.5 * patch_size)) {
    ThrowOption("background_fade_start", background_fade_start,
                "be 0 (off) or >= 1 and < background_fade_end, with background_fade_end * "
                "normalized_radius_px <= patch_size / 2");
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
  if (!(max_photometric_error_ratio > 1.0)) {
    ThrowOption("max_photometric_error_ratio", max_photometric_error_ratio, "be > 1");
  }
  if (!(outlier_factor > 1.0) || !std::isfinite(outlier_factor)) {
    ThrowOption("outlier_factor", outlier_factor, "be finite and > 1");
  }
  if (!(outlier_floor_patch_px > 0.0) || !std::isfinite(outlier_floor_patch_px)) {
    ThrowOption("outlier_floor_patch_px", outlier_floor_patch_px, "be finite and > 0");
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
  offsets_.reserve(n);
  ref_patch_pts_.reserve(n);
  active_.reserve(n);
  track_ref_pts_.reserve(n);
  cur_patch_pts_.reserve(n);
  back_patch_pts_.reserve(n);
  track_index_.reserve(n);
  status_.reserve(n);
  errors_.reserve(n);
  kept_offsets_.reserve(n);
  kept_points_.reserve(n);
  dx_.reserve(n);
  dy_.reserve(n);
  ratios_.reserve(n * (n - 1) / 2);
  kept_index_.reserve(n);
  residuals_.reserve(n);
  sorted_residuals_.reserve(n);
  if (options_.background_fade_start > 0.0) {
    // Weight 1 inside background_fade_start * r, falling smoothly (cosine) to 0 at
    // background_fade_end * r, in patch px around the patch centre.
    const int size = options_.patch_size;
    const double half = 0.5 * (size - 1);
    const double r0 = options_.background_fade_start * options_.normalized_radius_px;
    const double r1 = options_.background_fade_end * options_.normalized_radius_px;
    background_weight_.create(size, size, CV_32F);
    for (int r = 0; r < size; ++r) {
      for (int c = 0; c < size; ++c) {
        const double d = std::hypot(r - half, c - half);
        const double t = std::clamp((d - r0) / (r1 - r0), 0.0, 1.0);
        background_weight_.at<float>(r, c) =
            static_cast<float>(0.5 + 0.5 * std::cos(t * 3.141592653589793));
        if (d >= r0 && d <= r1) band_pixels_.push_back(r * size + c);
      }
    }
  }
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
  seed_radius_px_ = circle.r;
  ref_frame_ = FrameFor({circle.cx, circle.cy}, circle.r);
  internal::SamplePatch(frame, ref_frame_, &ref_patch_);
  NormalizeAndSuppressBackground(&ref_patch_);
  ToEdgeStrength(&ref_patch_);
  ref_pyramid_.Build(ref_patch_, options_.pyramid_levels);
  offsets_.clear();
  const double rim_r = options_.rim_ring_fraction * circle.r;
  for (int i = 0; i < options_.rim_points; ++i) {
    const double a = kTwoPi * i / options_.rim_points;
    offsets_.emplace_back(rim_r * std::cos(a), rim_r * std::sin(a));
  }
  // The inner ring is rotated by half a step so its points sit between the rim's.
  const double inner_r = options_.inner_ring_fraction * circle.r;
  for (int i = 0; i < options_.inner_points; ++i) {
    const double a = kTwoPi * (i + 0.5) / options_.inner_points;
    offsets_.emplace_back(inner_r * std::cos(a), inner_r * std::sin(a));
  }
  ref_patch_pts_.clear();
  for (const cv::Point2d& off : offsets_) {
    ref_patch_pts_.push_back(ref_frame_.ToPatch({circle.cx + off.x, circle.cy + off.y}));
  }
  active_.assign(offsets_.size(), 1);
  points_seeded_ = static_cast<int>(offsets_.size());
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

bool PointTracker::EstimateSimilarity(double* scale_from_seed, cv::Point2d* centre) {
  if (static_cast<int>(kept_points_.size()) < options_.min_points) return false;
  // MedianFlow's scale (Kalal et al. 2010): median ratio of pairwise distances, here between
  // the reference (at the seed radius) and now. Close pairs are dominated by tracking noise.
  ratios_.clear();
  const double min_dist_sq = (seed_radius_px_ / 3.0) * (seed_radius_px_ / 3.0);
  for (std::size_t i = 0; i < kept_points_.size(); ++i) {
    for (std::size_t j = i + 1; j < kept_points_.size(); ++j) {
      const cv::Point2d a = kept_offsets_[i] - kept_offsets_[j];
      const double ref_sq = a.dot(a);
      if (ref_sq < min_dist_sq) continue;
      const cv::Point2d b = kept_points_[i] - kept_points_[j];
      ratios_.push_back(std::sqrt(b.dot(b) / ref_sq));
    }
  }
  if (ratios_.empty()) return false;
  *scale_from_seed = Median(&ratios_);
  dx_.clear();
  dy_.clear();
  for (std::size_t i = 0; i < kept_points_.size(); ++i) {
    dx_.push_back(kept_points_[i].x - *scale_from_seed * kept_offsets_[i].x);
    dy_.push_back(kept_points_[i].y - *scale_from_seed * kept_offsets_[i].y);
  }
  *centre = {Median(&dx_), Median(&dy_)};
  return true;
}

PointTrackResult PointTracker::Update(const cv::Mat& frame) {
  return Update(frame, {circle_.cx, circle_.cy});
}

PointTrackResult PointTracker::Update(const cv::Mat& frame, const cv::Point2d& expected_centre) {
  PointTrackResult result;
  result.circle = circle_;
  if (!initialized_ || offsets_.empty()) return result;

  // The current patch is sampled at the current radius estimate, so the marker has the same
  // size in it as in the reference patch and LK only measures a small residual. Measuring
  // against the reference (instead of frame to frame) keeps per-frame errors from compounding
  // into scale drift; the reference is renewed on every reseed.
  const internal::PatchFrame cur_frame = FrameFor(expected_centre, circle_.r);
  internal::SamplePatch(frame, cur_frame, &cur_patch_);
  NormalizeAndSuppressBackground(&cur_patch_);
  ToEdgeStrength(&cur_patch_);

  // In patch coordinates a point of the reference sits where it would be if the estimate were
  // exact, which is the LK starting guess.
  track_ref_pts_.clear();
  track_index_.clear();
  for (std::size_t i = 0; i < offsets_.size(); ++i) {
    if (!active_[i]) continue;
    track_ref_pts_.push_back(ref_patch_pts_[i]);
    track_index_.push_back(i);
  }
  cur_pyramid_.Build(cur_patch_, options_.pyramid_levels);
  internal::LkSettings lk;
  lk.window_size = options_.window_size;
  // The backward pass starts at the reference point itself, its expected answer, so it needs
  // no pyramid: level 0 alone saves a third of the LK work.
  internal::LkSettings lk_back = lk;
  lk_back.max_level = 0;
  const std::size_t count = track_ref_pts_.size();
  cur_patch_pts_.resize(count);
  back_patch_pts_.resize(count);
  status_.resize(count);
  errors_.resize(count);
  for (std::size_t k = 0; k < count; ++k) {
    // Forward from the reference into the current patch, then back (Kalal et al. 2010); both
    // start where the point would be if the estimate were exact.
    cur_patch_pts_[k] = track_ref_pts_[k];
    back_patch_pts_[k] = track_ref_pts_[k];
    float back_error = 0.0f;
    errors_[k] = 0.0f;
    status_[k] = internal::TrackLk(ref_pyramid_, cur_pyramid_, track_ref_pts_[k],
                                   &cur_patch_pts_[k], &errors_[k], lk) &&
                 internal::TrackLk(cur_pyramid_, ref_pyramid_, cur_patch_pts_[k],
                                   &back_patch_pts_[k], &back_error, lk_back);
  }
  // Photometric check: a point whose window changed much more than the others' (background
  // moving in behind the rim, an occluder) is not trusted, even if LK converged on it.
  float max_photometric = std::numeric_limits<float>::max();
  sorted_residuals_.clear();
  for (std::size_t k = 0; k < count; ++k) {
    if (status_[k]) sorted_residuals_.push_back(errors_[k]);
  }
  if (!sorted_residuals_.empty()) {
    max_photometric =
        static_cast<float>(options_.max_photometric_error_ratio * Median(&sorted_residuals_));
  }

  kept_offsets_.clear();
  kept_points_.clear();
  kept_index_.clear();
  const float max_fb_sq = static_cast<float>(options_.max_fb_error_px * options_.max_fb_error_px);
  const float limit = static_cast<float>(options_.patch_size - 1);
  for (std::size_t k = 0; k < track_index_.size(); ++k) {
    const cv::Point2f fb = back_patch_pts_[k] - track_ref_pts_[k];
    const cv::Point2f& q = cur_patch_pts_[k];
    const bool ok = status_[k] && fb.dot(fb) <= max_fb_sq && errors_[k] <= max_photometric &&
                    q.x >= 0.0f && q.y >= 0.0f && q.x <= limit && q.y <= limit;
    if (!ok) {
      if (options_.drop_failed_points) active_[track_index_[k]] = 0;
      continue;
    }
    kept_offsets_.push_back(offsets_[track_index_[k]]);
    kept_points_.push_back(cur_frame.ToImage(q));
    kept_index_.push_back(track_index_[k]);
  }
  result.points_tracked = static_cast<int>(kept_points_.size());

  bool ok = EstimateSimilarity(&scale_from_seed_, &centre_);
  // Points caught by an adjacent static edge (clutter touching the marker) move unlike the
  // rest; dropping those far off the similarity fit and fitting again keeps them from
  // biasing the scale. The residual threshold follows the median residual, with a floor at
  // LK's own precision (~0.1 patch px).
  for (int round = 0; ok && round < 2; ++round) {
    residuals_.clear();
    for (std::size_t i = 0; i < kept_points_.size(); ++i) {
      const cv::Point2d fit = centre_ + scale_from_seed_ * kept_offsets_[i];
      residuals_.push_back(cv::norm(kept_points_[i] - fit));
    }
    sorted_residuals_.assign(residuals_.begin(), residuals_.end());
    const double floor_px = options_.outlier_floor_patch_px / cur_frame.cells_per_px;
    const double threshold =
        std::max(floor_px, options_.outlier_factor * Median(&sorted_residuals_));
    std::size_t w = 0;
    for (std::size_t i = 0; i < kept_points_.size(); ++i) {
      if (residuals_[i] > threshold) {
        if (options_.drop_failed_points) active_[kept_index_[i]] = 0;
        continue;
      }
      kept_points_[w] = kept_points_[i];
      kept_offsets_[w] = kept_offsets_[i];
      kept_index_[w] = kept_index_[i];
      ++w;
    }
    if (w == kept_points_.size()) break;
    kept_points_.resize(w);
    kept_offsets_.resize(w);
    kept_index_.resize(w);
    ok = EstimateSimilarity(&scale_from_seed_, &centre_);
  }
  result.points_tracked = static_cast<int>(kept_points_.size());
  const double scale_from_seed = scale_from_seed_;
  const cv::Point2d centre = centre_;
  if (ok) {
    const double step = seed_radius_px_ * scale_from_seed / circle_.r;
    ok = step <= options_.max_scale_step && step >= 1.0 / options_.max_scale_step;
  }

  if (!ok) {
    // Keep the estimate where the caller expects the marker and start over from there.
    Seed(frame, Circle{expected_centre.x, expected_centre.y, circle_.r});
    result.circle = circle_;
    return result;
  }

  const Circle next{centre.x, centre.y, seed_radius_px_ * scale_from_seed};
  result.lost = false;
  result.translation = {next.cx - circle_.cx, next.cy - circle_.cy};
  result.scale = next.r / circle_.r;
  circle_ = next;
  result.circle = circle_;
  if (result.points_tracked < options_.min_tracked_fraction * points_seeded_) {
    Seed(frame, circle_);
  }
  return result;
}

PointTracker::PointTracker() : PointTracker(Options()) {}

}  // namespace sphere
