// Per-frame scratch images whose size changes from call to call (a tracking window follows the
// marker's radius and uncertainty) without a heap allocation once the largest size was seen.
#pragma once

#include <algorithm>
#include <cstddef>
#include <vector>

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

// The same policy for scratch vectors: `v` holds n elements (assigned `value` with
// AssignScratch) and reallocates only when n exceeds every earlier size, with the same
// headroom. std::vector::resize alone would grow to exactly n, and so reallocate again when a
// window grows by a pixel on the next frame.
template <typename T>
void ReserveScratch(std::vector<T>* v, std::size_t n) {
  if (v->capacity() < n) v->reserve(n + n / 2);
}
template <typename T>
void ResizeScratch(std::vector<T>* v, std::size_t n) {
  ReserveScratch(v, n);
  v->resize(n);
}
template <typename T, typename Value>
void AssignScratch(std::vector<T>* v, std::size_t n, const Value& value) {
  ReserveScratch(v, n);
  v->assign(n, static_cast<T>(value));
}

}  // namespace sphere::internal
