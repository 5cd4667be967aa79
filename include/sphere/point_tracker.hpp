// Point tracker for a marker's translation and scale: pyramidal Lucas-Kanade (Bouguet 2000,
// internal/patch_lk.hpp, allocation-free) on points seeded on the marker, a forward-backward error
// check (Kalal, Mikolajczyk & Matas 2010), translation from the median displacement and scale from
// the median ratio of pairwise distances (MedianFlow, Kalal et al. 2010).
//
// Points are tracked in a small scale-normalised patch (the marker's radius maps to
// Options::normalized_radius_px), so the cost is the same for a 7 px and a 42 px marker.
//
// Key frame: points are tracked from the patch of the last seed (the reference) into the
// current frame's patch sampled at the current radius estimate, not frame to frame, so
// per-frame LK errors do not compound into scale drift (MedianFlow's frame-to-frame scale drifted
// by ~15 % over a 7 -> 42 px approach in our tests).
//
// Reseed policy: a point that fails the forward-backward check stays dropped; all points and
// the reference are renewed on the current estimate when fewer than
// Options::min_tracked_fraction of the seeded points survive, when tracking fails, or when
// Reseed() is called (the engine calls it with every detected circle).
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "sphere/internal/patch_lk.hpp"
#include "sphere/internal/patch_sampling.hpp"
#include "sphere/types.hpp"

namespace sphere {

struct PointTrackResult {
  cv::Point2d translation;  // image px, median displacement since the previous frame
  double scale = 1.0;       // ratio, median pairwise-distance ratio since the previous frame
  int points_tracked = 0;   // points that passed the forward-backward check
  bool lost = true;         // fewer than Options::min_points tracked, or not initialised
  Circle circle;            // the tracker's circle after this frame (previous one when lost)
};

class PointTracker {
 public:
  struct Options {
    // points, [4, 64]: points seeded on the marker's rim, where a ball has its strongest
    // gradients whatever its colour or shading.
    int rim_points = 16;
    // ratio, (0, 1.5]: radius of the rim ring over the marker radius. Slightly inside the rim,
    // the LK window holds the marker's edge but little of the (static) background, which
    // would otherwise hold the points back and make a growing marker look smaller.
    double rim_ring_fraction = 0.8;
    // points, [0, 64]: points on an inner ring at inner_ring_fraction * r, useful on shaded or
    // textured markers; untrackable ones are discarded by LK's eigenvalue test.
    int inner_points = 8;
    // ratio, (0, 1): radius of the inner ring over the marker radius.
    double inner_ring_fraction = 0.55;
    // patch px, [4, 32]: the marker radius in the normalised patch.
    double normalized_radius_px = 10.0;
    // patch px, [16, 256]: side of the normalised patch; must exceed 2 * normalized_radius_px
    // plus the LK window.
    int patch_size = 48;
    // ratios over the marker radius: the patch is faded to the local background level from
    // background_fade_start * r to background_fade_end * r, so the static background (clutter
    // right next to the marker) cannot hold the rim points back. 0 switches it off; else
    // 1 <= start < end and end * normalized_radius_px <= patch_size / 2.
    double background_fade_start = 1.15;
    double background_fade_end = 1.6;
    // Track on the gradient magnitude instead of the intensity: the rim of a marker is a ridge
    // of gradient magnitude whatever the background behind it, whereas in intensity its
    // edge reverses polarity when the marker passes from a bright to a dark background.
    bool track_gradient_magnitude = true;
    // patch px, odd, [5, 31]: LK window side.
    int window_size = 9;
    // [0, 5]: LK pyramid levels above the base. The patch is already centred on the expected
    // centre (KCF or the prediction), so one level covers the remaining motion.
    int pyramid_levels = 1;
    // patch px, > 0: largest forward-backward error of a kept point.
    double max_fb_error_px = 0.5;
    // ratio, > 1 (infinity: off): a point whose LK window differs from the reference by more
    // than this many times the median point's (mean absolute difference) is dropped.
    double max_photometric_error_ratio = 2.0;
    // ratio, > 1: a point whose residual to the similarity fit exceeds this many times the
    // median residual is dropped (until the next reseed).
    double outlier_factor = 3.0;
    // patch px, > 0: residuals below this are never outliers (LK's own noise level).
    double outlier_floor_patch_px = 0.15;
    // true: a point that fails a check stays dropped until the next reseed (it is likely on
    // an occluder or on background next to the rim). false: every reference point is tried
    // again on each frame; on the approach preset that gave larger scale errors (a point
    // that comes back after failing is usually still biased).
    bool drop_failed_points = true;
    // (0, 1]: reseed when fewer than this share of the seeded points survive.
    double min_tracked_fraction = 0.5;
    // points, >= 2: fewer tracked points than this is reported lost.
    int min_points = 4;
    // ratio, > 1: per-frame scale outside [1/max_scale_step, max_scale_step] is rejected (lost).
    double max_scale_step = 1.25;
    // Throws std::invalid_argument naming the first bad field, its value and the rule.
    void Validate() const;
  };

  // Default options (declared apart: a nested struct's default member initialisers are not
  // usable in a default argument inside the enclosing class).
  PointTracker();
  explicit PointTracker(const Options& options);

  // Seeds points on `circle` in `frame` (8/16-bit gray, BGR or BGRA). Throws
  // std::invalid_argument when the frame is unusable, the radius is not finite and > 0, or the
  // circle's box does not overlap the frame.
  void Init(const cv::Mat& frame, const Circle& circle);
  // Tracks the points into `frame`, searching around their last positions.
  PointTrackResult Update(const cv::Mat& frame);
  // Same, with the marker expected at `expected_centre` (e.g. from KCF or the Kalman filter):
  // the LK search starts from the points shifted there.
  PointTrackResult Update(const cv::Mat& frame, const cv::Point2d& expected_centre);
  // Re-places every point on `circle` in `frame` (a detected circle).
  void Reseed(const cv::Mat& frame, const Circle& circle);
  // Adopts `circle` as the current estimate (crop centre, reseed position) without moving the
  // points: the combined tracker calls it with its fused estimate.
  void SetEstimate(const Circle& circle);

  bool initialized() const { return initialized_; }
  const Circle& circle() const { return circle_; }
  int points_seeded() const { return points_seeded_; }
  const Options& options() const { return options_; }

 private:
  internal::PatchFrame FrameFor(const cv::Point2d& centre, double radius_px) const;
  void Seed(const cv::Mat& frame, const Circle& circle);
  void NormalizeAndSuppressBackground(cv::Mat* patch) const;
  void ToEdgeStrength(cv::Mat* patch);
  // Scale since the seed and centre from kept_offsets_/kept_points_; false when too few.
  bool EstimateSimilarity(double* scale_from_seed, cv::Point2d* centre);

  Options options_;
  bool initialized_ = false;
  Circle circle_;
  int points_seeded_ = 0;
  // Reference (key frame): the patch and points of the last seed, at the seed radius.
  double seed_radius_px_ = 0.0;
  internal::PatchFrame ref_frame_;
  cv::Mat ref_patch_, cur_patch_;
  std::vector<cv::Point2d> offsets_;        // image px from the seed centre, at the seed radius
  std::vector<cv::Point2f> ref_patch_pts_;  // the same points in the reference patch
  std::vector<unsigned char> active_;       // still tracked since the seed
  // Scratch, reused every frame.
  std::vector<cv::Point2f> track_ref_pts_, cur_patch_pts_, back_patch_pts_;
  std::vector<std::size_t> track_index_;
  std::vector<unsigned char> status_;
  std::vector<float> errors_;
  std::vector<cv::Point2d> kept_offsets_, kept_points_;
  std::vector<double> dx_, dy_, ratios_, residuals_, sorted_residuals_;
  std::vector<std::size_t> kept_index_;
  double scale_from_seed_ = 1.0;
  cv::Point2d centre_;
  cv::Mat background_weight_;     // fixed, from the options
  std::vector<int> band_pixels_;  // fixed: indices of the band just outside the marker
  cv::Mat edge_source_;
  internal::LkPyramid ref_pyramid_, cur_pyramid_;
};

}  // namespace sphere
