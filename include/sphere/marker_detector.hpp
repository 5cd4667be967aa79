// The combined detector: HSV and/or Hough candidates, sub-pixel refinement, scoring.
#pragma once

#include <cstdint>
#include <optional>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/circle_candidate.hpp"
#include "sphere/circle_refinement.hpp"
#include "sphere/hough_detector.hpp"
#include "sphere/hsv_detector.hpp"

namespace sphere {

namespace internal {
class GrayRegions;  // internal/lazy_gray.hpp
}  // namespace internal

enum class DetectorSource { kHsv, kHough, kBoth };
// "hsv", "hough", "both".
const char* ToString(DetectorSource source);
std::optional<DetectorSource> DetectorSourceFromString(std::string_view text);

class MarkerDetector {
 public:
  struct Options {
    DetectorSource source = DetectorSource::kBoth;
    HsvDetector::Options hsv;      // used in ROI mode (and full frame, see downscale below)
    HoughDetector::Options hough;  // idem
    // Without the refiner's shading correction (~0.1 ms per corrected disc): a full-frame scan
    // refines ~10 raw candidates a frame, which put it from 4.9 to 6.3 ms (budget 5 ms). On
    // again once it runs only on the circles the detector accepts.
    CircleRefiner::Options refinement = [] {
      CircleRefiner::Options o;
      o.shading_correction = false;
      return o;
    }();
    int max_candidates = 3;   // 1..1000, written to `out`, best first
    double min_score = 0.35;  // 0..1, candidates scoring less are dropped
    // Score = weighted mean of the terms below (terms without data, e.g. no prior, drop out).
    double colour_weight = 1.0;       // >= 0, share of the disc matching the signature
    double edge_weight = 1.5;         // >= 0, edge support of the refined fit x residual term
    double size_weight = 0.5;         // >= 0, radius agreement with the prior
    double distance_weight = 1.0;     // >= 0, centre distance to the prior (in prior sigmas)
    double size_sigma_ratio = 0.25;   // > 0, 1-sigma radius tolerance as a share of prior r
    double residual_scale_px = 0.75;  // px, > 0, fit residual halving the edge term
    bool seed_from_prior = true;      // ROI mode: also refine from the prior circle itself
    bool full_frame_hough = false;    // kBoth in full-frame mode: also run Hough (slow: ~8 ms)
    // The two full-frame checks below are off by default: they find a marker on a surface of
    // its own colour and drop flat discs (six-marker scene 38 -> 48 of 48, 1.25 -> 0.25 false
    // per frame), but on dim, noisy footage they cost recall (held-out lowlight look 100 ->
    // 54 %). sphere_calibrate turns them on where the annotated frames say they help.
    bool merged_blob_hough = false;  // kBoth in full-frame mode without full_frame_hough: run
                                     // Hough inside the mask's merged components (see Detect)
    double min_shading_snr = 0.0;    // >= 0 (0: off; kShadingSnr is the measured choice),
                                     // full-frame mode: the interior's gray range (p90 - p10
                                     // within 0.7 r) in noise sigmas below which a candidate
                                     // is a flat disc, not a ball, when another candidate of
                                     // the frame is shaded (Detect)
    // Measured: synthetic markers 30..47 sigmas, a wheel hub 2..3, a panel corner 5, real balls
    // of the av1 clip 9..89.
    static constexpr double kShadingSnr = 6.0;
    // kBoth in full-frame mode without full_frame_hough: when the signature mask covers a
    // quarter of the frame or more (a light marker on a light table), the whole-frame Hough,
    // shrunk, proposes instead of the mask's merged components (see Detect). On by default:
    // it runs only on such frames, where the mask proposes nothing (av1: the mask covers
    // 0.69..0.71 of each frame; every synthetic detector scene 0.15 or less).
    bool unselective_mask_hough = true;
    bool keep_unrefined = true;  // an HSV blob whose refinement fails is kept (refined = false)
    double early_accept_score = 0.6;         // 0..1, ROI mode: a prior-seeded fit scoring this much
                                             // is returned alone, without running the detectors
    double prior_radius_sigma_ratio = 0.08;  // > 0, 1-sigma of the prior radius handed to the
                                             // refinement, as a share of prior r
    int full_frame_downscale = 2;        // 1..8, shrink factor for HSV and Hough when the roi is
                                         // larger than full_frame_min_pixels
    int full_frame_min_pixels = 160000;  // px^2, >= 1, roi area that counts as full frame
    int max_refined = 24;                // 1..1000, candidates refined per call (best raw first)
    void Validate() const;
  };

  explicit MarkerDetector(const Options& options);

  // ROI mode: `roi` is the search window from the tracker/filter; full-frame mode: roi = whole
  // frame. `prior` (optional): expected circle and its 1-sigma position uncertainty in px
  // (> 0), used for the size and distance terms of the score. Writes to `out` (cleared) the
  // top max_candidates, best first, each refined to sub-pixel. Candidates may extend past the
  // roi by their radius (refinement looks at the whole disc). Frames: gray, BGR or BGRA.
  // Throws std::invalid_argument for an empty or unusable frame or an roi not inside it.
  void Detect(const cv::Mat& frame, const cv::Rect& roi, const std::optional<Circle>& prior,
              double prior_sigma_px, std::vector<CircleCandidate>* out);
  // As above, with `frame_gray` = ToGray8(frame) (same size), which the caller already has:
  // the refinement reads its region instead of converting the region again (the engine's
  // windows of six markers cost ~4 % of a tracked frame in conversions). An empty or other-sized
  // `frame_gray` is ignored. With `gray_regions`, `frame_gray` is valid only where asked for:
  // the detector calls gray_regions->Ensure(region) before it reads a region of it.
  void Detect(const cv::Mat& frame, const cv::Mat& frame_gray, const cv::Rect& roi,
              const std::optional<Circle>& prior, double prior_sigma_px,
              std::vector<CircleCandidate>* out, internal::GrayRegions* gray_regions = nullptr);

  // Sizes the ROI-mode scratch for rois up to `largest_roi` holding markers up to
  // max_radius_px, so that no later ROI-mode call within them allocates.
  void Reserve(const cv::Size& largest_roi, double max_radius_px);

  const Options& options() const { return options_; }

 private:
  double Score(const CircleCandidate& c, const std::optional<Circle>& prior, double prior_sigma_px,
               bool have_colour) const;
  // Gray range of the disc's interior (p90 - p10 within 0.7 r) over the image noise there
  // (robust sigma of the second differences); +inf when the interior is clipped or too
  // small to tell. `circle` in frame coordinates, inside gray_region_.
  double ShadingSnr(const Circle& circle) const;
  void PrepareGray(const cv::Mat& frame, const cv::Rect& roi, double max_radius_px);
  bool RefineCandidate(const CircleCandidate& raw, const cv::Rect& region, double radius_sigma_px,
                       double centre_sigma_px, HsvDetector* hsv, const std::optional<Circle>& prior,
                       double prior_sigma_px, CircleCandidate* out);

  Options options_;
  HsvDetector roi_hsv_, full_hsv_;
  HoughDetector roi_hough_, full_hough_;
  HoughDetector merged_hough_;  // full frame: inside merged mask components (unshrunk)
  CircleRefiner refiner_;
  cv::Mat gray_;          // gray copy of gray_region_ of the current frame
  cv::Mat gray_storage_;  // gray_'s pixels (see internal::ScratchMat)
  cv::Rect gray_region_;
  const std::uint8_t* gray_source_ = nullptr;
  const cv::Mat* frame_gray_ = nullptr;  // the caller's ToGray8(frame), during Detect only
  internal::GrayRegions* gray_regions_ = nullptr;  // fills frame_gray_ in, during Detect only
  std::vector<CircleCandidate> raw_, refined_;
  std::vector<double> shading_snr_;  // ShadingSnr of each of refined_ (full frame; else +inf)
  // Full frame, the merged-component search: its windows, their circles, each one's end.
  std::vector<cv::Rect> merged_windows_;
  std::vector<CircleCandidate> merged_raw_;
  std::vector<std::size_t> merged_ends_;
  bool colour_informative_ = true;  // this call's window has signature pixels to score with
};

}  // namespace sphere
