#include "sphere/frame_pool.hpp"

#include <cassert>
#include <stdexcept>
#include <string>

namespace sphere {

namespace {
constexpr std::size_t kMaxBuffers = 65536;
}  // namespace

void FramePool::Options::Validate() const {
  if (width_px <= 0) {
    throw std::invalid_argument("FramePool::Options::width_px is " + std::to_string(width_px) +
                                "; it must be > 0");
  }
  if (height_px <= 0) {
    throw std::invalid_argument("FramePool::Options::height_px is " + std::to_string(height_px) +
                                "; it must be > 0");
  }
  const int depth = CV_MAT_DEPTH(type);
  const int channels = CV_MAT_CN(type);
  if ((depth != CV_8U && depth != CV_16U) || (channels != 1 && channels != 3 && channels != 4)) {
    throw std::invalid_argument("FramePool::Options::type is " + std::to_string(type) + " (" +
                                cv::typeToString(type) +
                                "); it must be CV_8U or CV_16U with 1, 3 or 4 channels");
  }
  if (buffer_count < 1 || buffer_count > kMaxBuffers) {
    throw std::invalid_argument("FramePool::Options::buffer_count is " +
                                std::to_string(buffer_count) + "; it must be in 1.." +
                                std::to_string(kMaxBuffers));
  }
}

static const FramePool::Options& Validated(const FramePool::Options& options) {
  options.Validate();
  return options;
}

FramePool::FramePool(const Options& options)
    : options_(Validated(options)), buffers_(options.buffer_count), free_(options.buffer_count) {
  for (cv::Mat& buffer : buffers_) {
    buffer.create(options_.height_px, options_.width_px, options_.type);
    // Touches every page now, so the first frames copied in do not pay the page faults.
    buffer.setTo(cv::Scalar::all(0));
    // Construction happens before either thread starts, so this thread stands in for both.
    const bool pushed = free_.TryPush(&buffer);
    assert(pushed);
    (void)pushed;
  }
}

cv::Mat* FramePool::TryAcquire() {
  cv::Mat** front = free_.Front();
  if (front == nullptr) return nullptr;
  cv::Mat* buffer = *front;
  free_.Pop();
  return buffer;
}

void FramePool::Release(cv::Mat* buffer) {
  assert(buffer >= buffers_.data() && buffer < buffers_.data() + buffers_.size());
  // The free list holds every buffer at most once, so it always has room for a returned one.
  const bool pushed = free_.TryPush(buffer);
  assert(pushed);
  (void)pushed;
}

}  // namespace sphere
