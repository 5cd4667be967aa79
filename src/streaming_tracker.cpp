#include "sphere/streaming_tracker.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <exception>
#include <stdexcept>
#include <string>
#include <utility>

#include "sphere/frame_format.hpp"

namespace sphere {

namespace {

constexpr std::size_t kMaxQueueCapacity = 65536;

// A buffer for the frame being processed and one being filled by Push, beyond the queued ones,
// so that Push finds a free buffer whenever the queue has room.
constexpr std::size_t kBuffersBeyondQueue = 2;

const StreamingTracker::Options& Validated(const StreamingTracker::Options& options) {
  options.Validate();
  return options;
}

}  // namespace

void StreamingTracker::Options::Validate() const {
  if (queue_capacity < 1 || queue_capacity > kMaxQueueCapacity) {
    throw std::invalid_argument("StreamingTracker::Options::queue_capacity is " +
                                std::to_string(queue_capacity) + "; it must be in 1.." +
                                std::to_string(kMaxQueueCapacity));
  }
  if (overflow != OverflowPolicy::kBlock && overflow != OverflowPolicy::kDropAndCount) {
    throw std::invalid_argument("StreamingTracker::Options::overflow is " +
                                std::to_string(static_cast<int>(overflow)) +
                                "; it must be kBlock or kDropAndCount");
  }
  const cv::Size& size = expected_frame_size;
  if ((size.width != 0 || size.height != 0) && (size.width <= 0 || size.height <= 0)) {
    throw std::invalid_argument("StreamingTracker::Options::expected_frame_size is " +
                                std::to_string(size.width) + "x" + std::to_string(size.height) +
                                "; both sides must be > 0, or both 0 for 'from the first frame'");
  }
  const int depth = CV_MAT_DEPTH(expected_frame_type);
  const int channels = CV_MAT_CN(expected_frame_type);
  if ((depth != CV_8U && depth != CV_16U) || (channels != 1 && channels != 3 && channels != 4)) {
    throw std::invalid_argument("StreamingTracker::Options::expected_frame_type is " +
                                cv::typeToString(expected_frame_type) +
                                "; it must be CV_8U or CV_16U with 1, 3 or 4 channels");
  }
  if (result_queue_capacity < queue_capacity + kBuffersBeyondQueue ||
      result_queue_capacity > kMaxQueueCapacity) {
    throw std::invalid_argument("StreamingTracker::Options::result_queue_capacity is " +
                                std::to_string(result_queue_capacity) +
                                "; it must be in queue_capacity + 2 (" +
                                std::to_string(queue_capacity + kBuffersBeyondQueue) + ").." +
                                std::to_string(kMaxQueueCapacity));
  }
}

const char* ToString(StreamingTracker::PushStatus status) {
  switch (status) {
    case StreamingTracker::PushStatus::kQueued:
      return "queued";
    case StreamingTracker::PushStatus::kDropped:
      return "dropped";
    case StreamingTracker::PushStatus::kStopped:
      return "stopped";
    case StreamingTracker::PushStatus::kBadFrame:
      return "bad_frame";
  }
  return "bad_frame";
}

std::optional<StreamingTracker::PushStatus> PushStatusFromString(std::string_view text) {
  using PushStatus = StreamingTracker::PushStatus;
  for (PushStatus status :
       {PushStatus::kQueued, PushStatus::kDropped, PushStatus::kStopped, PushStatus::kBadFrame}) {
    if (text == ToString(status)) return status;
  }
  return std::nullopt;
}

StreamingTracker::StreamingTracker(const Options& options, Processor processor,
                                   ResultCallback on_result)
    : options_(Validated(options)),
      processor_(std::move(processor)),
      on_result_(std::move(on_result)),
      frames_(options.queue_capacity),
      ready_(options.result_queue_capacity),
      free_results_(options.result_queue_capacity) {
  if (!processor_) {
    throw std::invalid_argument("StreamingTracker processor is empty; pass a callable");
  }
  if (!on_result_) {
    result_slots_.resize(options_.result_queue_capacity);
    for (FrameResult& slot : result_slots_) {
      const bool pushed = free_results_.TryPush(&slot);
      assert(pushed);
      (void)pushed;
    }
  }
  if (!options_.expected_frame_size.empty()) {
    CreatePool(options_.expected_frame_size, options_.expected_frame_type);
  }
  thread_ = std::thread([this] { Run(); });
}

StreamingTracker::~StreamingTracker() { Stop(); }

void StreamingTracker::CreatePool(cv::Size size, int type) {
  FramePool::Options pool_options;
  pool_options.width_px = size.width;
  pool_options.height_px = size.height;
  pool_options.type = type;
  pool_options.buffer_count = options_.queue_capacity + kBuffersBeyondQueue;
  pool_ = std::make_unique<FramePool>(pool_options);
}

bool StreamingTracker::HasRoomForFrame() const {
  // Only this thread adds to the queue, so room seen here stays until this thread fills it.
  return frames_.SizeApprox() < frames_.Capacity() && pool_->FreeCountApprox() > 0;
}

StreamingTracker::PushStatus StreamingTracker::Push(const cv::Mat& frame, double timestamp_s) {
  return Push(frame, timestamp_s, next_frame_index_);
}

StreamingTracker::PushStatus StreamingTracker::Push(const cv::Mat& frame, double timestamp_s,
                                                    std::int64_t frame_index) {
  return PushImpl(frame, nullptr, timestamp_s, frame_index);
}

StreamingTracker::PushStatus StreamingTracker::PushBySwap(cv::Mat* frame, double timestamp_s,
                                                          std::int64_t frame_index) {
  return PushImpl(*frame, frame, timestamp_s, frame_index);
}

namespace {
// `frame` is the only header of a continuous allocation of its own: swapping it into the pool
// hands over pixels nobody else can still write (or read).
bool SoleOwner(const cv::Mat& frame) {
  return frame.u != nullptr && frame.u->refcount == 1 && frame.isContinuous() &&
         frame.data == frame.datastart;
}
}  // namespace

StreamingTracker::PushStatus StreamingTracker::PushImpl(const cv::Mat& frame, cv::Mat* swappable,
                                                        double timestamp_s,
                                                        std::int64_t frame_index) {
  ++next_frame_index_;
  // Announce the push before looking at stop_requested_; the tracking thread reads them in the
  // opposite order, so either this push sees the stop or the drain sees this push.
  push_in_progress_.store(true, std::memory_order_seq_cst);
  struct EndOfPush {
    StreamingTracker* self;
    ~EndOfPush() {
      self->push_in_progress_.store(false, std::memory_order_seq_cst);
      self->frames_available_.Notify();
    }
  } end_of_push{this};

  if (stop_requested_.load(std::memory_order_seq_cst)) return PushStatus::kStopped;
  if (!DescribeFrameProblem(frame).empty()) {
    bad_frames_.fetch_add(1, std::memory_order_relaxed);
    return PushStatus::kBadFrame;
  }
  if (pool_ == nullptr) CreatePool(frame.size(), frame.type());
  if (!HasRoomForFrame()) {
    if (options_.overflow == OverflowPolicy::kDropAndCount) {
      dropped_.fetch_add(1, std::memory_order_relaxed);
      return PushStatus::kDropped;
    }
    room_available_.Wait([this] { return HasRoomForFrame(); });
  }
  cv::Mat* buffer = pool_->TryAcquire();
  assert(buffer != nullptr);  // HasRoomForFrame() saw a free one and only this thread takes
  if (swappable != nullptr && SoleOwner(frame) && SoleOwner(*buffer) &&
      buffer->size() == frame.size() && buffer->type() == frame.type()) {
    cv::swap(*buffer, *swappable);
  } else {
    frame.copyTo(*buffer);
  }
  QueuedFrame item;
  item.buffer = buffer;
  item.frame_index = frame_index;
  item.time_s = timestamp_s;
  item.pushed_at = std::chrono::steady_clock::now();
  const bool queued = frames_.TryPush(item);
  assert(queued);  // HasRoomForFrame() saw room and only this thread pushes
  (void)queued;
  pushed_.fetch_add(1, std::memory_order_relaxed);
  return PushStatus::kQueued;
}

FrameResult* StreamingTracker::AcquireResultSlot() {
  if (on_result_) return &callback_result_;
  if (overflowing_) return nullptr;
  for (;;) {
    if (FrameResult** slot = free_results_.Front()) {
      FrameResult* result = *slot;
      free_results_.Pop();
      return result;
    }
    if (stop_requested_.load(std::memory_order_seq_cst)) return nullptr;
    result_slot_available_.Wait([this] {
      return free_results_.Front() != nullptr || stop_requested_.load(std::memory_order_seq_cst);
    });
  }
}

void StreamingTracker::Run() {
  for (;;) {
    QueuedFrame* item = frames_.Front();
    if (item == nullptr) {
      // Stop first, then no push in flight, then the queue once more: see Push().
      const bool stopping = stop_requested_.load(std::memory_order_seq_cst) &&
                            !push_in_progress_.load(std::memory_order_seq_cst);
      if (stopping && frames_.Front() == nullptr) return;
      frames_available_.Wait([this] {
        return frames_.Front() != nullptr || (stop_requested_.load(std::memory_order_seq_cst) &&
                                              !push_in_progress_.load(std::memory_order_seq_cst));
      });
      continue;
    }
    const QueuedFrame frame = *item;
    frames_.Pop();

    FrameResult* result = AcquireResultSlot();
    const bool in_slot = result != nullptr;
    if (!in_slot) result = &overflow_scratch_;
    result->frame_index = frame.frame_index;
    result->time_s = frame.time_s;
    result->markers.clear();
    result->error.clear();
    result->markers_requested = 0;
    result->markers_found = 0;
    try {
      processor_(*frame.buffer, frame.frame_index, frame.time_s, result);
    } catch (const std::exception& error) {
      result->error = std::string("processor failed: ") + error.what();
    } catch (...) {
      result->error = "processor failed with an exception that is not a std::exception";
    }
    // The queue slot was freed by Pop(); the buffer only now, so Push sees room for both.
    pool_->Release(frame.buffer);
    room_available_.Notify();

    const std::chrono::duration<double, std::milli> latency =
        std::chrono::steady_clock::now() - frame.pushed_at;
    latency_.Record(latency.count());
    processed_.fetch_add(1, std::memory_order_relaxed);

    if (on_result_) {
      try {
        on_result_(*result);
      } catch (...) {
        callback_errors_.fetch_add(1, std::memory_order_relaxed);
      }
    } else if (in_slot) {
      const bool published = ready_.TryPush(result);
      assert(published);  // as many ready slots as result slots
      (void)published;
    } else {
      overflowing_ = true;
      std::lock_guard<std::mutex> lock(overflow_mutex_);
      overflow_results_.push_back(std::move(*result));
      has_overflow_.store(true, std::memory_order_release);
    }
  }
}

bool StreamingTracker::Poll(FrameResult* out) {
  if (on_result_) return false;
  FrameResult** slot = ready_.Front();
  if (slot == nullptr) {
    // Overflow holds only results newer than every one in ready_, and appears only once the
    // tracking thread has stopped publishing to ready_; so read it only when ready_ is empty.
    if (!has_overflow_.load(std::memory_order_acquire)) return false;
    // The acquire above makes every result published to ready_ before the overflow visible.
    slot = ready_.Front();
  }
  if (slot == nullptr) {
    std::lock_guard<std::mutex> lock(overflow_mutex_);
    if (overflow_results_.empty()) return false;
    std::swap(*out, overflow_results_.front());
    overflow_results_.pop_front();
    return true;
  }
  FrameResult* result = *slot;
  ready_.Pop();
  std::swap(*out, *result);
  const bool returned = free_results_.TryPush(result);
  assert(returned);  // the free list holds every slot at most once
  (void)returned;
  result_slot_available_.Notify();
  return true;
}

void StreamingTracker::Stop() {
  // From a Processor or ResultCallback, the join below would wait for itself.
  assert(std::this_thread::get_id() != thread_.get_id() && "Stop() on the tracking thread");
  std::lock_guard<std::mutex> lock(stop_mutex_);
  stop_requested_.store(true, std::memory_order_seq_cst);
  frames_available_.Notify();
  result_slot_available_.Notify();
  if (thread_.joinable()) thread_.join();
}

StreamingTracker::Stats StreamingTracker::GetStats() const {
  Stats stats;
  stats.pushed = pushed_.load(std::memory_order_relaxed);
  stats.dropped = dropped_.load(std::memory_order_relaxed);
  stats.processed = processed_.load(std::memory_order_relaxed);
  stats.latency_p50_ms = latency_.Quantile(0.50);
  stats.latency_p99_ms = latency_.Quantile(0.99);
  stats.latency_max_ms = latency_.MaxMs();
  stats.bad_frames = bad_frames_.load(std::memory_order_relaxed);
  stats.callback_errors = callback_errors_.load(std::memory_order_relaxed);
  return stats;
}

}  // namespace sphere
