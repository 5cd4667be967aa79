#include "sphere/internal/patch_sampling.hpp"

#include <algorithm>
#include <cmath>

namespace sphere::internal {
namespace {

// Gray value of pixel `p` of a C-channel row in BGR(A) order (ITU-R BT.601 weights, as
// cv::cvtColor), scaled to 8 bits by `to8`.
template <typename T, int C>
inline float Gray(const T* p, float to8) {
  if constexpr (C == 1) {
    return static_cast<float>(p[0]) * to8;
  } else {
    return (0.114f * p[0] + 0.587f * p[1] + 0.299f * p[2]) * to8;
  }
}

// Direct bilinear sampling with replicated borders. A hand loop instead of cv::warpAffine:
// for a patch of a few thousand pixels OpenCV's tiling and thread dispatch cost more than the
// interpolation itself, and the colour conversion happens on the fly.
template <typename T, int C>
void Sample(const cv::Mat& frame, const PatchFrame& where, cv::Mat* patch) {
  constexpr int kMaxSize = 512;  // patch sides are validated far below this
  const int size = std::min(where.size, kMaxSize);
  patch->create(size, size, CV_8UC1);
  const double px_per_cell = 1.0 / where.cells_per_px;
  const double half = 0.5 * (size - 1);
  const double x0 = where.centre.x - half * px_per_cell;
  const double y0 = where.centre.y - half * px_per_cell;
  const int max_x = frame.cols - 1, max_y = frame.rows - 1;
  const float to8 = sizeof(T) == 1 ? 1.0f : 1.0f / 256.0f;
  // Column taps are the same for every row: compute them once.
  int col0[kMaxSize], col1[kMaxSize];
  float wx[kMaxSize];
  for (int u = 0; u < size; ++u) {
    const double x = std::clamp(x0 + u * px_per_cell, 0.0, static_cast<double>(max_x));
    const int ix = std::min(static_cast<int>(x), std::max(max_x - 1, 0));
    col0[u] = ix * C;
    col1[u] = std::min(ix + 1, max_x) * C;
    wx[u] = static_cast<float>(x - ix);
  }
  for (int v = 0; v < size; ++v) {
    const double y = std::clamp(y0 + v * px_per_cell, 0.0, static_cast<double>(max_y));
    const int iy = std::min(static_cast<int>(y), std::max(max_y - 1, 0));
    const float fy = static_cast<float>(y - iy);
    const T* row0 = frame.ptr<T>(iy);
    const T* row1 = frame.ptr<T>(std::min(iy + 1, max_y));
    unsigned char* out = patch->ptr<unsigned char>(v);
    for (int u = 0; u < size; ++u) {
      const float fx = wx[u];
      const float top = Gray<T, C>(row0 + col0[u], to8) +
                        fx * (Gray<T, C>(row0 + col1[u], to8) - Gray<T, C>(row0 + col0[u], to8));
      const float bottom = Gray<T, C>(row1 + col0[u], to8) +
                           fx * (Gray<T, C>(row1 + col1[u], to8) - Gray<T, C>(row1 + col0[u], to8));
      out[u] = cv::saturate_cast<unsigned char>(top + fy * (bottom - top));
    }
  }
}

}  // namespace

void SamplePatch(const cv::Mat& frame, const PatchFrame& where, cv::Mat* patch) {
  switch (frame.type()) {
    case CV_8UC1:
      return Sample<unsigned char, 1>(frame, where, patch);
    case CV_8UC3:
      return Sample<unsigned char, 3>(frame, where, patch);
    case CV_8UC4:
      return Sample<unsigned char, 4>(frame, where, patch);
    case CV_16UC1:
      return Sample<unsigned short, 1>(frame, where, patch);
    case CV_16UC3:
      return Sample<unsigned short, 3>(frame, where, patch);
    case CV_16UC4:
      return Sample<unsigned short, 4>(frame, where, patch);
    default:
      // Callers validate frames with DescribeFrameProblem first.
      patch->create(where.size, where.size, CV_8UC1);
      patch->setTo(0);
  }
}

}  // namespace sphere::internal
