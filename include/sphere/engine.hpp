// The engine: every marker on every frame, with identities (design.md, "Data flow").
//
// Per frame and marker, the thesis's loop:
//   1. the Kalman filter predicts the marker to the frame's timestamp;
//   2. the combined tracker (KCF + pyramidal LK) gives the estimated ROI;
//   3. the detector (HSV and Hough, then sub-pixel refinement) searches that ROI;
//   4. candidates of all markers are assigned to markers on a Mahalanobis cost (Hungarian), so
//      that nearby markers never swap;
//   5. an assigned marker is updated (`measured`) and its tracker re-seeded on the detected
//      circle; an unassigned one coasts on the prediction (`predicted`) for a bounded time,
//      then is `lost`; lost markers are re-acquired by a widening search, then full-frame
//      searches, and keep their identity.
//
// Thread rules: an Engine is used from one thread at a time. Create it, Init or Acquire on the
// first frame, then Process each following frame in time order.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/frame_result.hpp"
#include "sphere/kalman_filter.hpp"
#include "sphere/marker_detector.hpp"
#include "sphere/marker_tracker.hpp"
#include "sphere/types.hpp"

namespace sphere {

class Engine {
 public:
  struct Options {
    MarkerDetector::Options detection;
    MarkerTracker::Options tracking;
    KalmanFilter::Options filter = DefaultFilterOptions();

    // Run the KCF + LK tracker to centre the search ROI (the thesis's estimated ROI). Off, the
    // Kalman prediction alone centres it: faster, and enough when the motion is smooth.
    bool use_tracker = true;
    int max_markers = 6;                // markers acquired automatically, 1..64
    double search_sigmas = 4.0;         // ROI half-size covers this many position sigmas, > 0
    double search_radius_scale = 1.8;   // ROI half-size is at least this times the radius, >= 1
    double max_search_half_px = 160;    // px, cap of the widening search of a coasting marker, > 0
    double max_coast_s = 0.25;          // s, longest coast on the prediction before `lost`, >= 0
    double min_detection_score = 0.3;   // 0..1, weakest candidate that may update a marker
    double appearance_tolerance = 0.3;  // >= 0, relative change of a marker's mean gray
                                        // level allowed across a gap
    double min_appearance_tolerance = 12;  // gray levels, >= 0, floor of that tolerance
    double coast_drift_px_s = 800;         // px/s, > 0: how far from its prediction a coasting
                                           // marker may be found again, per second of coast
    double max_radius_change = 0.2;        // relative radius change a measurement may bring, > 0
    double min_position_sigma_px = 0.15;   // px, floor of a measurement's position sigma, > 0
    int full_frame_search_interval = 4;    // frames between full-frame searches while any marker
                                           // is lost, >= 1
    double acquisition_interval_s = 0.1;   // s, > 0: how often Acquire's missing markers are
                                           // searched for again
    int acquisition_tile_px = 160;         // px, >= 32: side of the tiles searched by Acquire
    double min_separation_radii = 1.0;     // new markers must be this many radii apart, > 0
    double min_inside_fraction = 0.5;      // 0..1, share of a disc in the frame to be measured
    double reacquire_speed_px_s = 2400;    // px/s, > 0: how fast a lost marker's search grows
    // px, > 0: a lost marker is taken back only this close to where it was lost; farther, a
    // look-alike (another ball, a bolt) is more likely than the marker itself.
    double max_reacquire_distance_px = 200;
    double min_reacquire_score = 0.5;             // 0..1, weakest candidate that may (re)acquire
    double max_reacquire_radius_log_ratio = 0.5;  // > 0, |ln(r_new / r_lost)| allowed
    // 0..1: a detection smaller than this share of the marker's whole-disc radius and off
    // its prediction, or one cut by the frame edge, is a partial disc (behind something,
    // leaving the frame): it does not change the whole-disc radius a coasting or lost marker
    // is searched for.
    double min_whole_disc_radius_ratio = 0.88;
    // 1/s, > 0: fastest relative change of a marker's whole-disc radius, |d ln r / dt| =
    // |v_z| / Z (2: a ball coming at 1 m/s from 0.5 m away).
    double max_radius_log_rate_per_s = 2.0;
    // Automatic acquisition ranks candidates by how much they look like a ball of the set
    // (see RankForAcquisition in engine.cpp). 0..1: a candidate whose rim contrast is below
    // this share of the clearest ball's is scored down in proportion.
    double acquisition_contrast_ratio = 0.5;
    // > 0: 1-sigma of ln(r / r_set), the spread of marker radii around the set's median (one
    // kind of marker on one body: depths within ~+-30 %); large values disable the term.
    double acquisition_radius_log_sigma = 0.4;
    bool record_for_smoothing = false;  // keep per-frame filter states for SmoothedTrajectory()

    // Fast markers and unreliable predictions (issue 6, the fast preset).
    // px/frame, > 0: above this speed the rims along the motion are ramps of motion blur
    // (a 180-degree shutter smears a rim over half the frame's travel v: a box of sigma
    // v / (2 sqrt 12), 1.15 px at 8 px/frame, which with the 0.8 px PSF gives 1.4 px, at the
    // default refinement.max_edge_sigma_px of 1.5; faster, the leading and trailing rims are
    // dropped and the fit rests on the rims across the motion), and the marker is refined
    // with blur_max_edge_sigma_px instead, so the leading and trailing rims count at their
    // 50 % crossing, which is the rim at mid-exposure. Such a marker is also followed by its
    // look (normalised cross-correlation with its last measured look, blur included), whose
    // shift is fused with the coarse fit of the smeared rim. (Measured on the exits preset,
    // markers at 8..10 px/frame: with 10, P@1 0.616, median 0.82 px; with 8, 0.754, 0.71 px.)
    // A compressed video smooths a moving rim further than optics and shutter do: single
    // fits from the true circle on H.264 frames were better with the sharp bound at 2..4
    // px/frame (athlete: median 0.22 vs 0.28 px) but with the wide one at 6..8 px/frame
    // (exits: P@1 0.89 vs 0.79, median 0.39 vs 0.43 px; without the codec the sharp bound
    // still wins there, P@1 0.96); 5 lies between. Engine on exits: with 8, P@1 0.768; with
    // 5, 0.833; other presets unchanged.
    double blur_speed_px_per_frame = 5.0;
    double blur_max_edge_sigma_px = 5.0;  // px, (0, 10]: the refinement's bound on fast markers
    // > 0: with use_tracker, a prediction whose position sigma exceeds this many radii (a new
    // marker's unknown velocity) has the marker's look searched for too; a fit far from a
    // strong match is refused.
    double look_prior_sigma_radii = 0.5;
    // px/frame, > 0: above this speed a marker's prediction follows its turn rate (the
    // heading change of its filtered velocity, averaged over the last measured frames): a
    // marker on an arc of radius R at speed v accelerates by v^2 / R towards the arc's centre
    // (~8 px/frame^2 at 20 px/frame on a 50 px-radius arc at 240 fps), which a straight-line
    // prediction misses by a / 2 per frame and by 2 a after two coasted frames. Below it, the
    // heading of a slow marker's velocity is mostly noise.
    double turn_min_speed_px_per_frame = 4.0;

    void Validate() const;

    // The filter's defaults for 240 fps human motion: before the first measurement the
    // velocity is unknown up to ~20 px/frame (a wrist in the push phase). Manoeuvres: a marker
    // at 5000 px/s on a 100 px arc (a hand at the end of a swing) accelerates at ~2.5e5
    // px/s^2, ~8x the 1-sigma level of position_accel_psd; the adaptive scale lets the
    // density grow 64x (1-sigma ~2.5e5 px/s^2) while innovations say so, and the gate stays
    // tight on smooth motion, where distractors wait.
    static KalmanFilter::Options DefaultFilterOptions() {
      KalmanFilter::Options o;
      o.initial_velocity_sigma_px_s = 4800.0;
      o.max_accel_psd_scale = 64.0;
      return o;
    }
  };

  // Throws std::invalid_argument naming the field when `options` is invalid.
  static std::unique_ptr<Engine> Create(const Options& options);
  ~Engine();
  Engine(const Engine&) = delete;
  Engine& operator=(const Engine&) = delete;

  // Starts tracking the given circles on `frame` (ids 0..n-1, or `ids` when given). Throws
  // std::invalid_argument when the frame is unusable, a circle is not inside the frame, or two
  // circles overlap (duplicates).
  // `first_frame_index` is the frame's index in the input, echoed in the results.
  void Init(const cv::Mat& frame, double time_s, const std::vector<Circle>& circles,
            const std::vector<int>& ids = {}, std::int64_t first_frame_index = 0);

  // Automatic acquisition: detects up to `count` markers on the full frame, best first, and
  // starts tracking them with ids 0..found-1. Returns how many were found; the first result of
  // Process reports markers_requested and markers_found. Throws std::invalid_argument for an
  // unusable frame or count outside 1..max_markers.
  int Acquire(const cv::Mat& frame, double time_s, int count, std::int64_t first_frame_index = 0);

  // Processes the next frame. The result is valid until the next call. Never throws for a bad
  // frame: a frame of another size or type than the first, or a timestamp not after the
  // previous one, gives a result with `error` set and every marker `lost` for that frame.
  // `frame_index` is the frame's index in the input (gaps allowed); -1 = previous + 1.
  const FrameResult& Process(const cv::Mat& frame, double time_s, std::int64_t frame_index = -1);

  // The result of Init/Acquire's frame, in the same form as Process's.
  const FrameResult& InitialResult() const;

  // With record_for_smoothing: the whole trajectory so far, Rauch-Tung-Striebel smoothed
  // between losses (offline pass). Rows are in frame order, then id order.
  std::vector<TrajectoryRow> SmoothedTrajectory() const;

  int MarkerCount() const;

 private:
  explicit Engine(const Options& options);
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sphere
