// The streaming API for capture software: frames pushed from the capture thread are copied into
// pooled buffers, queued lock-free, and processed in push order on a tracking thread owned by
// this object; results come back by callback or by poll.
//
// Thread rules:
//   Push            the capture thread only (one thread; the single producer of the queue)
//   Poll            one consumer thread (it may be the capture thread, see result_queue_capacity)
//   Stop, ~         any thread except the tracking thread (not from a Processor or callback)
//   GetStats        any thread
//   Processor and ResultCallback run on the tracking thread.
#pragma once

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string_view>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/frame_pool.hpp"
#include "sphere/frame_queue.hpp"
#include "sphere/frame_result.hpp"
#include "sphere/internal/latency_histogram.hpp"
#include "sphere/internal/wakeup.hpp"

namespace sphere {

class StreamingTracker {
 public:
  struct Options {
    // frames, how many pushed frames may wait for the tracking thread, 1..65536. At 240 fps,
    // 32 frames absorb a 133 ms stall of the tracking thread before anything is dropped.
    std::size_t queue_capacity = 32;
    // What Push does when the queue is full: kBlock waits (files), kDropAndCount drops (live).
    OverflowPolicy overflow = OverflowPolicy::kDropAndCount;
    // results, how many finished results may wait for Poll (poll mode only),
    // queue_capacity + 2 .. 65536. At least queue_capacity + 2 so that a capture thread that
    // polls until empty after each Push can never block itself under kBlock.
    std::size_t result_queue_capacity = 64;
    // px, size of the frames to come, when known: the frame pool is then allocated (and its
    // pages touched) at construction rather than by the first Push, which would otherwise take
    // tens of ms at 848x480. Empty (0x0): from the first frame. Both > 0 or both 0.
    cv::Size expected_frame_size;
    // OpenCV type of the frames to come (with expected_frame_size): CV_8U or CV_16U, 1, 3 or 4
    // channels.
    int expected_frame_type = CV_8UC3;

    // Throws std::invalid_argument naming the field, its value and the rule.
    void Validate() const;
  };

  // Runs on the tracking thread, once per frame, in push order. Fills *result, reusing its
  // storage (frame_index and time_s are set and error and markers cleared before the call).
  // `frame` is valid only during the call: keep no reference to it. An exception thrown here
  // becomes result->error; the stream goes on.
  using Processor = std::function<void(const cv::Mat& frame, std::int64_t frame_index,
                                       double time_s, FrameResult* result)>;
  // Runs on the tracking thread with each result, in push order. The reference is valid only
  // during the call. When given, Poll() returns nothing.
  using ResultCallback = std::function<void(const FrameResult& result)>;

  // Starts the tracking thread. Throws std::invalid_argument on bad options or no processor.
  StreamingTracker(const Options& options, Processor processor, ResultCallback on_result = nullptr);
  // Stop()s.
  ~StreamingTracker();

  StreamingTracker(const StreamingTracker&) = delete;
  StreamingTracker& operator=(const StreamingTracker&) = delete;

  enum class PushStatus {
    kQueued,    // copied and queued; a result will follow
    kDropped,   // queue full under kDropAndCount; counted in Stats::dropped
    kStopped,   // Stop() was called; nothing queued
    kBadFrame,  // frame unusable (see DescribeFrameProblem); counted in Stats::bad_frames
  };

  // Capture thread only. Copies the frame (gray/BGR/BGRA, 8 or 16 bit) into a pooled buffer and
  // queues it with its timestamp (s). Never blocks under kDropAndCount: it never waits for the
  // tracking thread's work (to wake an idle tracking thread it takes, for a few instructions,
  // the lock that thread sleeps on). Under kBlock it waits for room. The frame index is the number
  // of earlier Push calls, whatever they returned, so dropped frames show as gaps. The pool is
  // sized from the first frame; a later size change reallocates each buffer once as it comes round.
  PushStatus Push(const cv::Mat& frame, double timestamp_s);
  // As above with the caller's frame index (e.g. VideoSource's, which has gaps of its own).
  PushStatus Push(const cv::Mat& frame, double timestamp_s, std::int64_t frame_index);
  // As above, but takes the pixels instead of copying them when it can: *frame is swapped with
  // the pooled buffer, so *frame comes back holding that buffer's old pixels (same size and
  // type, contents unspecified), ready to be decoded into. Why: a copy of each 848x480 BGR frame
  // is ~1.2 MB of memory traffic on the capture thread, which shares 2 cores with the decoder.
  // It copies as Push does when *frame is not the only header of its own continuous allocation
  // (a view, or pixels someone else also holds) or differs from the pool's size or type.
  PushStatus PushBySwap(cv::Mat* frame, double timestamp_s, std::int64_t frame_index);

  // The one consumer thread, poll mode only. Swaps the oldest finished result into *out and
  // returns true; false when none is waiting (or in callback mode). Reuse the same *out: its
  // old storage goes back to the tracker, so steady state allocates nothing. Works after Stop()
  // too, to collect what the drain produced.
  bool Poll(FrameResult* out);

  // Processes every frame already queued, then joins the tracking thread. Idempotent. Never
  // waits for Poll: in poll mode, results of the drain that find the result queue full are kept
  // aside (the only allocation, at most queue_capacity + 2 results) and Poll returns them after
  // the queued ones, in order.
  void Stop();

  struct Stats {
    std::int64_t pushed = 0;           // frames queued (Push returned kQueued)
    std::int64_t dropped = 0;          // frames dropped because the queue was full
    std::int64_t processed = 0;        // frames the processor ran on
    double latency_p50_ms = 0;         // ms, median time from Push to the result being delivered
    double latency_p99_ms = 0;         // ms, 99th percentile of the same (10 us resolution)
    double latency_max_ms = 0;         // ms, largest of the same
    std::int64_t bad_frames = 0;       // Push calls with an unusable frame
    std::int64_t callback_errors = 0;  // exceptions thrown by the ResultCallback (swallowed)
  };
  // Any thread. Exact after Stop(); while running, each counter is a value it had recently.
  Stats GetStats() const;

 private:
  struct QueuedFrame {
    cv::Mat* buffer = nullptr;
    std::int64_t frame_index = 0;
    double time_s = 0;
    std::chrono::steady_clock::time_point pushed_at;
  };

  void Run();                                // the tracking thread's body
  FrameResult* AcquireResultSlot();          // tracking thread
  bool HasRoomForFrame() const;              // capture thread
  void CreatePool(cv::Size size, int type);  // construction or the first Push
  // Push and PushBySwap: `swappable` (may be null) is `frame` when its pixels may be taken.
  PushStatus PushImpl(const cv::Mat& frame, cv::Mat* swappable, double timestamp_s,
                      std::int64_t frame_index);

  const Options options_;
  const Processor processor_;
  const ResultCallback on_result_;

  SpscQueue<QueuedFrame> frames_;      // capture -> tracking
  std::unique_ptr<FramePool> pool_;    // created by the first Push, before any frame is queued
  std::int64_t next_frame_index_ = 0;  // capture thread

  // Poll mode: result slots circulate tracking -> ready_ -> Poll -> free_results_ -> tracking.
  std::vector<FrameResult> result_slots_;
  SpscQueue<FrameResult*> ready_;
  SpscQueue<FrameResult*> free_results_;
  FrameResult callback_result_;  // callback mode: the one result, reused
  // Poll mode, stopping, result queue full: results wait here. Once the tracking thread has put
  // one here it puts all later ones here too, so Poll keeps the order by reading ready_ first.
  FrameResult overflow_scratch_;  // tracking thread
  bool overflowing_ = false;      // tracking thread
  std::atomic<bool> has_overflow_{false};
  std::mutex overflow_mutex_;
  std::deque<FrameResult> overflow_results_;  // guarded by overflow_mutex_

  internal::Wakeup frames_available_;       // tracking thread waits for frames or stop
  internal::Wakeup room_available_;         // capture thread waits under kBlock
  internal::Wakeup result_slot_available_;  // tracking thread waits for Poll (poll mode)

  std::atomic<bool> stop_requested_{false};
  std::atomic<bool> push_in_progress_{false};
  std::mutex stop_mutex_;  // makes Stop() idempotent from several threads

  std::atomic<std::int64_t> pushed_{0};
  std::atomic<std::int64_t> dropped_{0};
  std::atomic<std::int64_t> processed_{0};
  std::atomic<std::int64_t> bad_frames_{0};
  std::atomic<std::int64_t> callback_errors_{0};
  internal::LatencyHistogram latency_;

  std::thread thread_;  // last: starts once everything above is constructed
};

// "queued", "dropped", "stopped", "bad_frame".
const char* ToString(StreamingTracker::PushStatus status);
// Inverse of ToString; std::nullopt for any other spelling.
std::optional<StreamingTracker::PushStatus> PushStatusFromString(std::string_view text);

}  // namespace sphere
