// The combined tracker of one marker, as in the thesis: KCF gives the translation, the
// pyramidal-LK point tracker gives the scale (and a second translation estimate), and the
// result is the "estimated ROI" (centre and radius) the detector searches on the next frame.
// The detected circle, when there is one, re-seeds both (Reseed).
#pragma once

#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "sphere/kcf_tracker.hpp"
#include "sphere/point_tracker.hpp"
#include "sphere/types.hpp"

namespace sphere {

enum class TrackStatus {
  kTracking,       // estimate is usable
  kLost,           // neither KCF nor the points found the marker; estimate is the search centre
  kFrameMismatch,  // the frame is unusable or its size differs from Init's; nothing changed
};

// "tracking", "lost", "frame_mismatch".
const char* ToString(TrackStatus status);
// Inverse of ToString; std::nullopt for any other spelling.
std::optional<TrackStatus> TrackStatusFromString(std::string_view text);

struct TrackResult {
  Circle estimate;          // image px: the estimated ROI
  double confidence = 0.0;  // 0..1
  TrackStatus status = TrackStatus::kLost;
  std::string reason;    // empty while tracking (so tracking allocates nothing); else one sentence
  double kcf_psr = 0.0;  // KCF peak-to-sidelobe ratio on this frame
  int points_tracked = 0;  // LK points that passed the forward-backward check
};

class MarkerTracker {
 public:
  struct Options {
    KcfTracker::Options kcf;
    PointTracker::Options points;
    // [0, 1]: weight of the KCF centre when KCF and the points agree; the rest goes to the
    // points' median translation, which is finer than KCF's cells on large markers.
    double kcf_centre_weight = 0.5;
    // ratio, > 0: KCF and the points agree when their centres are within this share of r.
    double agreement_radius_fraction = 0.35;
    // px, > 0: the radius estimate is kept within [min_radius_px, max_radius_px].
    double min_radius_px = 2.0;
    double max_radius_px = 400.0;
    // > min_psr of kcf: PSR at which the KCF part of the confidence saturates at 1.
    double full_confidence_psr = 20.0;
    // Throws std::invalid_argument naming the first bad field, its value and the rule.
    void Validate() const;
  };

  // Default options (declared apart: a nested struct's default member initialisers are not
  // usable in a default argument inside the enclosing class).
  MarkerTracker();
  explicit MarkerTracker(const Options& options);

  // Starts tracking `circle` in `frame` (8/16-bit gray, BGR or BGRA). Throws
  // std::invalid_argument when the frame is unusable, the radius is not finite and > 0 (empty
  // box), or the circle's box lies outside the frame.
  void Init(const cv::Mat& frame, const Circle& circle);
  // Tracks to the next frame. `predicted_centre` (e.g. from the Kalman filter) centres the
  // search; std::nullopt uses the last position. A frame that is unusable or of another size
  // than Init's returns kFrameMismatch with a reason (no exception, state unchanged).
  TrackResult Update(const cv::Mat& frame,
                     const std::optional<cv::Point2d>& predicted_centre = std::nullopt);
  // The detected ROI seeds the next frame: KCF re-learns on it, the points are re-placed.
  void Reseed(const cv::Mat& frame, const Circle& detected);

  bool initialized() const { return initialized_; }
  const Circle& circle() const { return circle_; }
  const Options& options() const { return options_; }

 private:
  Options options_;
  KcfTracker kcf_;
  PointTracker points_;
  bool initialized_ = false;
  Circle circle_;
  cv::Size frame_size_;
};

}  // namespace sphere
