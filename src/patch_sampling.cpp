#include "sphere/internal/patch_sampling.hpp"

#include <opencv2/imgproc.hpp>

#include "sphere/frame_format.hpp"

namespace sphere::internal {

void SamplePatch(const cv::Mat& frame, const PatchFrame& where, cv::Mat* patch, cv::Mat* scratch) {
  // Inverse map: patch (u, v) -> image (x, y) = centre + ((u, v) - half) / cells_per_px.
  const double px_per_cell = 1.0 / where.cells_per_px;
  const double half = 0.5 * (where.size - 1);
  const double m[6] = {px_per_cell, 0.0,         where.centre.x - half * px_per_cell,
                       0.0,         px_per_cell, where.centre.y - half * px_per_cell};
  const cv::Mat affine(2, 3, CV_64F, const_cast<double*>(m));
  const cv::Size size(where.size, where.size);
  const int flags = cv::INTER_LINEAR | cv::WARP_INVERSE_MAP;
  if (frame.type() == CV_8UC1) {
    cv::warpAffine(frame, *patch, affine, size, flags, cv::BORDER_REPLICATE);
    return;
  }
  cv::warpAffine(frame, *scratch, affine, size, flags, cv::BORDER_REPLICATE);
  ToGray8(*scratch, patch);
}

}  // namespace sphere::internal
