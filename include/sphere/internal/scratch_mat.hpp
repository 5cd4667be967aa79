// Per-frame scratch images whose size changes from call to call (a tracking window follows the
// marker's radius and uncertainty) without a heap allocation once the largest size was seen.
#pragma once

#include <algorithm>
#include <cstddef>

#include <opencv2/core.hpp>

namespace sphere::internal {

// A `size` x `type` continuous image over the bytes of `storage`, which grows (and so
// allocates) only when a request is larger than every earlier one, with headroom so that a
// slowly growing window does not reallocate on each frame. cv::Mat::create would reallocate on
// every size change instead.
//
// The result is a standalone image, not a view into a larger one: OpenCV filters that read
// beyond a view's edges (Sobel, GaussianBlur, morphology without BORDER_ISOLATED) see exactly
// the border a freshly allocated image of that size has. It stays valid until the next call
// with the same storage.
inline cv::Mat ScratchMat(cv::Mat* storage, cv::Size size, int type) {
  const std::size_t bytes = static_cast<std::size_t>(std::max(0, size.width)) *
                            static_cast<std::size_t>(std::max(0, size.height)) * CV_ELEM_SIZE(type);
  if (bytes == 0) return cv::Mat(size, type);
  if (storage->empty() || storage->total() * storage->elemSize() < bytes) {
    const std::size_t grown = bytes + bytes / 2;
    storage->create(1, static_cast<int>(grown), CV_8U);
  }
  return cv::Mat(size, type, storage->data);
}

}  // namespace sphere::internal
