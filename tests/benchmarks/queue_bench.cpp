// SpscQueue against the obvious alternative, a std::mutex around a std::deque, in the same
// binary: two-thread throughput and one-way hand-off latency (half a ping-pong round trip).
// Then what the streaming tracker adds on top of the queue for a 848x480 frame.
//
// Budget (design.md, issue 7): a frame must go from Push to result within one frame period at
// 240 fps, 4.17 ms, including ~1 ms of engine work; the queue's share should be negligible
// (microseconds). Each benchmark prints the budget as a counter beside its measurement.
//
// Run: queue_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <atomic>
#include <cstdint>
#include <deque>
#include <mutex>
#include <thread>

#include <opencv2/core.hpp>

#include "sphere/frame_queue.hpp"
#include "sphere/streaming_tracker.hpp"

namespace sphere {
namespace {

constexpr double kFramePeriodBudgetNs = 1e9 / 240.0;  // 4.17 ms
constexpr std::size_t kCapacity = 1024;

// The baseline: the same bounded, non-blocking interface, made safe by one lock.
template <typename T>
class MutexDequeQueue {
 public:
  explicit MutexDequeQueue(std::size_t capacity) : capacity_(capacity) {}
  bool TryPush(const T& value) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (items_.size() >= capacity_) return false;
    items_.push_back(value);
    return true;
  }
  bool TryPop(T* out) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (items_.empty()) return false;
    *out = items_.front();
    items_.pop_front();
    return true;
  }

 private:
  std::mutex mutex_;
  std::deque<T> items_;
  std::size_t capacity_;
};

// SpscQueue behind the same two calls, so both run the very same benchmark code.
template <typename T>
class SpscAdapter {
 public:
  explicit SpscAdapter(std::size_t capacity) : queue_(capacity) {}
  bool TryPush(const T& value) { return queue_.TryPush(value); }
  bool TryPop(T* out) {
    T* front = queue_.Front();
    if (front == nullptr) return false;
    *out = *front;
    queue_.Pop();
    return true;
  }

 private:
  SpscQueue<T> queue_;
};

// A waiting side spins briefly (a hand-off takes well under a microsecond when both threads
// run), then yields the core: the machine has 2 cores, often shared. Both queues wait alike.
class Backoff {
 public:
  void operator()() {
    if (++spins_ < kSpinsBeforeYield) {
#if defined(__x86_64__) || defined(__i386__)
      __builtin_ia32_pause();
#endif
      return;
    }
    spins_ = 0;
    std::this_thread::yield();
  }

 private:
  static constexpr int kSpinsBeforeYield = 256;
  int spins_ = 0;
};

template <typename Queue>
void BM_Throughput(benchmark::State& state) {
  constexpr std::int64_t kItems = 1 << 20;
  std::int64_t checksum = 0;
  for (auto _ : state) {
    Queue queue(kCapacity);
    std::thread producer([&queue] {
      Backoff backoff;
      for (std::int64_t i = 0; i < kItems;) {
        if (queue.TryPush(i)) {
          ++i;
        } else {
          backoff();
        }
      }
    });
    std::int64_t value = 0;
    Backoff backoff;
    for (std::int64_t received = 0; received < kItems;) {
      if (queue.TryPop(&value)) {
        checksum += value;
        ++received;
      } else {
        backoff();
      }
    }
    producer.join();
  }
  benchmark::DoNotOptimize(checksum);
  state.SetItemsProcessed(state.iterations() * kItems);
}

template <typename Queue>
void BM_HandoffLatency(benchmark::State& state) {
  Queue ping(kCapacity);
  Queue pong(kCapacity);
  std::atomic<bool> done{false};
  std::thread echo([&] {
    Backoff backoff;
    std::int64_t value = 0;
    while (!done.load(std::memory_order_relaxed)) {
      if (ping.TryPop(&value)) {
        while (!pong.TryPush(value)) backoff();
      } else {
        backoff();
      }
    }
  });
  std::int64_t sent = 0;
  std::int64_t value = 0;
  Backoff backoff;
  for (auto _ : state) {
    while (!ping.TryPush(sent)) backoff();
    while (!pong.TryPop(&value)) backoff();
    ++sent;
  }
  done = true;
  echo.join();
  // One iteration is a round trip through two queues: two hand-offs.
  state.counters["handoff_ns"] =
      benchmark::Counter(static_cast<double>(state.iterations()) * 2.0,
                         benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  state.counters["budget_frame_ns"] = kFramePeriodBudgetNs;
}

// Push of a 848x480 BGR frame into the streaming tracker (copy into a pooled buffer and
// enqueue) and its return through the callback, with a processor that does nothing: the cost
// the API adds to each frame, measured from push to result.
void BM_StreamingPushToResult848x480(benchmark::State& state) {
  const cv::Mat frame(480, 848, CV_8UC3, cv::Scalar(10, 20, 30));
  std::atomic<std::int64_t> results{0};
  StreamingTracker::Options options;
  options.overflow = OverflowPolicy::kBlock;
  StreamingTracker tracker(
      options, [](const cv::Mat&, std::int64_t, double, FrameResult*) {},
      [&results](const FrameResult&) { results.fetch_add(1, std::memory_order_release); });
  std::int64_t pushed = 0;
  Backoff backoff;
  for (auto _ : state) {
    if (tracker.Push(frame, 0.0) != StreamingTracker::PushStatus::kQueued) {
      state.SkipWithError("push failed");
      break;
    }
    ++pushed;
    while (results.load(std::memory_order_acquire) < pushed) backoff();
  }
  tracker.Stop();
  state.counters["budget_frame_ns"] = kFramePeriodBudgetNs;
  state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(frame.total() * 3));
}

BENCHMARK_TEMPLATE(BM_Throughput, SpscAdapter<std::int64_t>)
    ->Name("Throughput/SpscQueue")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_TEMPLATE(BM_Throughput, MutexDequeQueue<std::int64_t>)
    ->Name("Throughput/MutexDeque")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_TEMPLATE(BM_HandoffLatency, SpscAdapter<std::int64_t>)
    ->Name("HandoffLatency/SpscQueue")
    ->UseRealTime();
BENCHMARK_TEMPLATE(BM_HandoffLatency, MutexDequeQueue<std::int64_t>)
    ->Name("HandoffLatency/MutexDeque")
    ->UseRealTime();
BENCHMARK(BM_StreamingPushToResult848x480)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace
}  // namespace sphere
