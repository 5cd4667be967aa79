// Circle Hough detector: cv::HoughCircles on an ROI or the whole frame.
#pragma once

#include <optional>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/circle_candidate.hpp"
#include "sphere/gradient_circle_finder.hpp"

namespace sphere {

enum class HoughMethod {
  kGradient,     // cv::HOUGH_GRADIENT (Yuen et al. 1990 two-stage gradient Hough)
  kGradientAlt,  // cv::HOUGH_GRADIENT_ALT (more accurate, uses circle "perfectness")
};
// "gradient", "gradient_alt".
const char* ToString(HoughMethod method);
std::optional<HoughMethod> HoughMethodFromString(std::string_view text);

class HoughDetector {
 public:
  struct Options {
    HoughMethod method = HoughMethod::kGradient;
    double dp = 1.0;                      // accumulator resolution divisor, 1..4
    double min_dist_px = 8.0;             // px, > 0, minimum distance between circle centres
    double canny_threshold = 60.0;        // upper Canny threshold, 1..1000 (lower is half)
    double accumulator_threshold = 16.0;  // kGradient: votes for a centre, 1..1000
    double alt_perfectness = 0.7;         // kGradientAlt: circle perfectness, (0, 1]
    double min_radius_px = 4;             // px, > 0, <= max_radius_px
    double max_radius_px = 60;            // px, <= 1000
    double blur_sigma_px = 1.0;           // px, 0 (no blur)..10, Gaussian pre-blur
    int downscale = 1;                    // 1..8, the ROI is shrunk by this factor first
    int max_candidates = 32;              // 1..10000, strongest circles kept
    // kGradient only: run the method on member scratch (GradientCircleFinder, no allocation
    // per call in steady state) instead of cv::HoughCircles. The engine's search windows use
    // it; full-frame and calibration runs keep OpenCV's implementations.
    bool allocation_free = false;
    // Each circle is re-fitted to the edge points of its rim that share one polarity (see
    // Detect): on a shaded sphere the vote peak sits between the lit rim, the terminator and
    // the shadow's edge, 2..4 px off for r 9..15.
    bool rim_refit = true;
    void Validate() const;
  };

  explicit HoughDetector(const Options& options);

  // Appends circles found in `roi` of `frame` (gray, BGR or BGRA) to `out`, in frame
  // coordinates, strongest first. Only `circle` is set. Throws std::invalid_argument for an
  // empty or unusable frame or an roi not inside the frame.
  void Detect(const cv::Mat& frame, const cv::Rect& roi, std::vector<CircleCandidate>* out);

  // Sizes the per-call scratch for rois up to `largest_roi`, so that no later call within it
  // allocates (with allocation_free; cv::HoughCircles allocates on every call regardless).
  void Reserve(const cv::Size& largest_roi);

  const Options& options() const { return options_; }

 private:
  // Sub-pixel edge of each polarity on one ray, rho in px from the circle's centre.
  struct RayEdges {
    double rho_rising = 0, rising = 0;    // outward brightening (the inside is darker)
    double rho_falling = 0, falling = 0;  // outward darkening (the inside is brighter)
  };
  // Hough's circles in frame coordinates, appended to `out` (Detect without the re-fit).
  void FindCircles(const cv::Mat& frame, const cv::Rect& roi, std::vector<CircleCandidate>* out);
  // Re-fits `circle` (roi coordinates of gray_) to its rim and sets `evidence` (the inlier
  // edges' summed strength); false leaves both unchanged.
  bool RefitToRim(Circle* circle, double* evidence);
  struct RankedCircle {
    double evidence = 0;
    std::size_t index = 0;  // Hough's rank
    CircleCandidate candidate;
  };
  void SampleRim(const Circle& around, double band_px);

  Options options_;
  cv::Mat gray_, small_, blurred_;
  cv::Mat gray_storage_, small_storage_, blurred_storage_;  // see internal::ScratchMat
  std::vector<cv::Vec3f> circles_;
  std::optional<GradientCircleFinder> finder_;  // with options.allocation_free and kGradient
  std::vector<GradientCircleFinder::Found> found_;
  std::vector<RayEdges> rim_rays_;
  std::vector<float> rim_profile_;                             // gray samples along the current ray
  std::vector<double> rim_x_, rim_y_, rim_w_, rim_strengths_;  // edge points, strengths
  std::vector<int> rim_point_of_ray_;                          // index into rim_x_, -1: none
  std::vector<RankedCircle> rim_order_;
};

}  // namespace sphere
