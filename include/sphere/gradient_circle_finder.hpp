// Circle finder for the engine's per-marker search windows: the gradient ("2-1") Hough
// transform that cv::HoughCircles(HOUGH_GRADIENT) implements, on member scratch buffers, so
// that a call per window and frame allocates nothing once the largest window was seen.
//
// Method (Kimme, Ballard and Sklansky 1975: vote only along the edge gradient; Yuen, Princen,
// Illingworth and Kittler 1990: the 2-1 Hough transform, centres first, then one radius per
// centre from the radial histogram of its supporting edge points):
//   1. optional integer box downscale and Gaussian pre-blur (replicated border);
//   2. 3x3 Sobel gradient, Canny edges (|dx|+|dy| magnitude, non-maximum suppression,
//      hysteresis between half the threshold and the threshold; Canny 1986);
//   3. every edge point votes for centres on the line through it along its gradient, both
//      ways, between the minimum and the maximum radius;
//   4. local maxima of the vote map above the threshold, strongest first, are centres;
//   5. per centre, the edge points at a radius in range are binned by distance; the window one
//      accumulator cell wide holding the most points per unit radius gives the radius, and its
//      point count, which must exceed the threshold, ranks the circle;
//   6. circles closer than min_dist_px to a stronger one are dropped.
// The full-frame and calibration paths keep OpenCV's two methods (HoughDetector); this one is
// the same method as HoughMethod::kGradient, so the same parameters apply.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/types.hpp"

namespace sphere {

class GradientCircleFinder {
 public:
  struct Options {
    double dp = 1.0;                      // accumulator cell size in (downscaled) px, 1..4
    double min_dist_px = 8.0;             // px, > 0, minimum distance between circle centres
    double canny_threshold = 60.0;        // upper Canny threshold on |dx|+|dy| of the 3x3 Sobel,
                                          // 1..1000 (the lower one is half of it)
    double accumulator_threshold = 16.0;  // votes a centre and edge points its radius need, 1..1000
    double min_radius_px = 4;             // px, > 0, <= max_radius_px
    double max_radius_px = 60;            // px, <= 1000
    double blur_sigma_px = 1.0;           // px, 0 (no blur)..10, Gaussian pre-blur
    int downscale = 1;                    // 1..8, the image is shrunk by this factor first
    int max_circles = 32;                 // 1..10000, strongest circles kept
    void Validate() const;
  };

  // A circle in the coordinates of the image passed to Find, and the edge points supporting
  // its radius (in the downscaled image).
  struct Found {
    Circle circle;
    int support = 0;
  };

  explicit GradientCircleFinder(const Options& options);

  // Writes to `circles` (cleared) the circles found in `gray` (CV_8UC1, any view, e.g. an ROI
  // of a frame), strongest first, at most max_circles. The image's own border is replicated
  // (pixels outside the view are not read). Allocates only when `gray` is larger than every
  // earlier image or `circles` must grow. Throws std::invalid_argument when `gray` is empty or
  // not CV_8UC1.
  void Find(const cv::Mat& gray, std::vector<Found>* circles);

  // Sizes the scratch for images up to `largest`, so that no later Find within it allocates.
  void Reserve(const cv::Size& largest);

  const Options& options() const { return options_; }

 private:
  void Downscale(const cv::Mat& gray);
  void Blur();
  void Gradient();
  void Edges(int low, int high);
  void Vote(int min_r, int max_r);
  void Centres(int threshold);
  void Radii(int min_r, int max_r, int threshold);

  Options options_;
  std::vector<std::int32_t> kernel_;  // Gaussian taps, fixed point with 8 fraction bits
  int width_ = 0, height_ = 0;        // working image size (after downscale)
  const std::uint8_t* source_ = nullptr;
  std::size_t source_step_ = 0;
  std::vector<std::uint8_t> small_, blurred_;
  std::vector<std::uint16_t> row_blurred_;           // horizontal blur pass, 8 fraction bits
  std::vector<std::int32_t> padded_row_, row_sums_;  // one row of a blur pass
  std::vector<std::int16_t> dx_, dy_;
  std::vector<std::int32_t> magnitude_;   // (width + 2) x (height + 2), zero border
  std::vector<std::uint8_t> edge_state_;  // same layout, see Edges
  std::vector<std::int32_t> edge_stack_;
  std::vector<cv::Point> edge_points_;
  int acc_cols_ = 0, acc_rows_ = 0;       // accumulator size, without its 1-cell zero border
  std::vector<std::int32_t> votes_;       // (acc_cols + 2) x (acc_rows + 2)
  std::vector<std::int32_t> centres_;     // indices into votes_
  std::vector<std::int32_t> bin_counts_;  // radial histogram of one centre
  std::vector<Found> estimated_;
};

}  // namespace sphere
