// Pyramidal Lucas-Kanade (Bouguet, "Pyramidal implementation of the Lucas Kanade feature
// tracker", 2000) on the point tracker's small normalised patches, without allocation.
// cv::calcOpticalFlowPyrLK rebuilds both pyramids and the template's derivatives on every
// call, allocates them, and dispatches through parallel_for_; on a 48x48 patch with ~24 points
// that overhead was most of the point tracker's cost. Here a pyramid with its Scharr gradients
// is built once per patch (the reference's once per reseed) and reused by the forward and the
// backward pass.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

namespace sphere::internal {

// Float pyramid of an 8-bit patch with per-level Scharr gradients (intensity per px).
class LkPyramid {
 public:
  // levels: levels above the base, [0, 5]. Buffers are kept between calls of the same size.
  void Build(const cv::Mat& patch8, int levels);
  int levels() const { return levels_; }
  const cv::Mat& image(int level) const { return images_[static_cast<std::size_t>(level)]; }
  const cv::Mat& grad_x(int level) const { return grad_x_[static_cast<std::size_t>(level)]; }
  const cv::Mat& grad_y(int level) const { return grad_y_[static_cast<std::size_t>(level)]; }

 private:
  int levels_ = 0;
  std::vector<cv::Mat> images_, grad_x_, grad_y_;
  std::vector<cv::Mat> padded_, blurred_;  // scratch of the filters, per level
  std::vector<cv::Mat> storage_;           // pixels of all the images above (see ScratchMat)
};

struct LkSettings {
  int window_size = 9;       // px, odd
  int max_level = 5;         // highest pyramid level used (capped by the pyramids' levels)
  int max_iterations = 20;   // per level
  double epsilon_px = 0.01;  // stop when an update is smaller
  // (intensity/px)^2: smallest eigenvalue of the window's gradient matrix, per window pixel,
  // below which the point is untrackable (flat, or an edge with the aperture problem).
  // ~ the 1e-4 default of cv::calcOpticalFlowPyrLK in its fixed-point units.
  double min_eigenvalue = 0.1;
};

// Tracks `from` (level-0 px of `prev`) into `next`; `to` holds the initial guess and receives
// the result. Returns false when the point is untrackable or leaves the patch. `error` gets the
// mean absolute intensity difference of the window at the result.
bool TrackLk(const LkPyramid& prev, const LkPyramid& next, const cv::Point2f& from, cv::Point2f* to,
             float* error, const LkSettings& settings);

}  // namespace sphere::internal
