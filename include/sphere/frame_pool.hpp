// A fixed set of preallocated frame buffers of one size and type, handed out and returned
// without allocating, so that a capture -> tracking pipeline allocates nothing in steady state.
#pragma once

#include <cstddef>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/frame_queue.hpp"

namespace sphere {

class FramePool {
  // Design: the free list is an SpscQueue of buffer pointers. Its producer is the releasing
  // thread and its consumer the acquiring thread, so one thread may Acquire() and one (possibly
  // other) thread may Release(): in the streaming tracker the capture thread acquires and the
  // tracking thread releases. Buffers are allocated once, at construction. A holder may
  // cv::Mat::create() its buffer to another size (copyTo does so when the input size changes);
  // that costs one allocation then, and the buffer keeps its new size for later holders.
 public:
  struct Options {
    int width_px = 848;             // px, width of each buffer, > 0
    int height_px = 480;            // px, height of each buffer, > 0
    int type = CV_8UC3;             // OpenCV type: CV_8U or CV_16U with 1, 3 or 4 channels
    std::size_t buffer_count = 34;  // buffers in the pool, 1..65536

    // Throws std::invalid_argument naming the field, its value and the rule.
    void Validate() const;
  };

  // Allocates every buffer. Throws std::invalid_argument on bad options.
  explicit FramePool(const Options& options);

  FramePool(const FramePool&) = delete;
  FramePool& operator=(const FramePool&) = delete;

  // Acquiring thread only. A free buffer, or nullptr when all are held. The caller holds it
  // until it passes it to Release(); the pool keeps ownership of the memory.
  cv::Mat* TryAcquire();

  // Releasing thread only. Returns a buffer obtained from TryAcquire() of this pool.
  void Release(cv::Mat* buffer);

  // Any thread. Free buffers, exact only when neither thread is acquiring or releasing.
  std::size_t FreeCountApprox() const { return free_.SizeApprox(); }

  // Any thread.
  std::size_t BufferCount() const { return buffers_.size(); }
  const Options& options() const { return options_; }

 private:
  Options options_;
  std::vector<cv::Mat> buffers_;  // never resized after construction: pointers stay valid
  SpscQueue<cv::Mat*> free_;
};

}  // namespace sphere
