// Scale-normalised patch sampling shared by the KCF and point trackers: both work on a small
// fixed-size patch in which the marker always has about the same size, so their cost does not
// depend on the marker's radius and a 7 px marker is upsampled as much as a 42 px one is shrunk.
#pragma once

#include <opencv2/core.hpp>

namespace sphere::internal {

// Maps between image px and patch px: u = (x - centre.x) * cells_per_px + (size - 1) / 2.
struct PatchFrame {
  cv::Point2d centre;         // image px, at the patch's middle
  double cells_per_px = 1.0;  // patch px per image px, > 0
  int size = 0;               // patch side, px

  cv::Point2f ToPatch(const cv::Point2d& image) const {
    const double half = 0.5 * (size - 1);
    return {static_cast<float>((image.x - centre.x) * cells_per_px + half),
            static_cast<float>((image.y - centre.y) * cells_per_px + half)};
  }
  cv::Point2d ToImage(const cv::Point2f& patch) const {
    const double half = 0.5 * (size - 1);
    return {centre.x + (patch.x - half) / cells_per_px, centre.y + (patch.y - half) / cells_per_px};
  }
};

// Samples `frame` (8/16-bit gray, BGR or BGRA) bilinearly into the size x size 8-bit gray
// `patch` described by `where`, replicating the border outside the frame. Only the patch is
// colour-converted, so a BGR frame costs no full-frame conversion; `patch` keeps its buffer
// between calls.
void SamplePatch(const cv::Mat& frame, const PatchFrame& where, cv::Mat* patch);

}  // namespace sphere::internal
