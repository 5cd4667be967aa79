// Frame pool tests, and the proof that the capture -> tracking pipeline allocates nothing in
// steady state (support/allocation_counter counts heap and cv::Mat allocations around a steady
// stream of Push/process/result cycles).
#include "sphere/frame_pool.hpp"

#include <atomic>
#include <cstdint>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "sphere/frame_queue.hpp"
#include "sphere/streaming_tracker.hpp"
#include "support/allocation_counter.hpp"

namespace sphere {
namespace {

using CountingScope = testing::AllocationCountingScope;

TEST(FramePoolOptionsTest, ValidateNamesTheField) {
  FramePool::Options options;
  options.width_px = 0;
  try {
    options.Validate();
    FAIL() << "width_px = 0 accepted";
  } catch (const std::invalid_argument& error) {
    EXPECT_NE(std::string(error.what()).find("width_px is 0"), std::string::npos) << error.what();
  }
  options = FramePool::Options();
  options.type = CV_32FC1;
  EXPECT_THROW(options.Validate(), std::invalid_argument);
  options = FramePool::Options();
  options.buffer_count = 0;
  EXPECT_THROW(FramePool{options}, std::invalid_argument);
  EXPECT_NO_THROW(FramePool::Options().Validate());
}

TEST(FramePoolTest, HandsOutEveryBufferOnceThenNothing) {
  FramePool::Options options;
  options.width_px = 64;
  options.height_px = 48;
  options.type = CV_16UC1;
  options.buffer_count = 4;
  FramePool pool(options);
  EXPECT_EQ(pool.BufferCount(), 4u);
  std::set<cv::Mat*> held;
  std::set<const uchar*> pixels;
  for (int i = 0; i < 4; ++i) {
    cv::Mat* buffer = pool.TryAcquire();
    ASSERT_NE(buffer, nullptr);
    EXPECT_EQ(buffer->size(), cv::Size(64, 48));
    EXPECT_EQ(buffer->type(), CV_16UC1);
    held.insert(buffer);
    pixels.insert(buffer->data);
  }
  EXPECT_EQ(held.size(), 4u);
  EXPECT_EQ(pixels.size(), 4u) << "buffers must not share pixels";
  EXPECT_EQ(pool.TryAcquire(), nullptr);
  cv::Mat* returned = *held.begin();
  pool.Release(returned);
  EXPECT_EQ(pool.TryAcquire(), returned);
  for (cv::Mat* buffer : held) pool.Release(buffer);
  EXPECT_EQ(pool.FreeCountApprox(), 4u);
}

TEST(FramePoolTest, AcquireOnOneThreadReleaseOnAnother) {
  // The streaming tracker's pattern: capture acquires, tracking releases. Each buffer carries
  // a "held" mark; finding it already set would mean the pool handed a buffer out twice.
  constexpr int kCycles = 100000;
  FramePool::Options options;
  options.width_px = 8;
  options.height_px = 8;
  options.type = CV_8UC1;
  options.buffer_count = 6;
  FramePool pool(options);
  std::vector<cv::Mat*> all;
  while (cv::Mat* buffer = pool.TryAcquire()) {
    buffer->at<uchar>(0, 0) = 0;
    all.push_back(buffer);
  }
  for (cv::Mat* buffer : all) pool.Release(buffer);
  SpscQueue<cv::Mat*> in_use(options.buffer_count);
  std::atomic<int> double_handouts{0};
  std::thread releaser([&] {
    for (int released = 0; released < kCycles;) {
      cv::Mat** front = in_use.Front();
      if (front == nullptr) {
        std::this_thread::yield();
        continue;
      }
      cv::Mat* buffer = *front;
      in_use.Pop();
      buffer->at<uchar>(0, 0) = 0;
      pool.Release(buffer);
      ++released;
    }
  });
  for (int acquired = 0; acquired < kCycles;) {
    cv::Mat* buffer = pool.TryAcquire();
    if (buffer == nullptr) {
      std::this_thread::yield();
      continue;
    }
    if (buffer->at<uchar>(0, 0) != 0) ++double_handouts;
    buffer->at<uchar>(0, 0) = 1;
    while (!in_use.TryPush(buffer)) std::this_thread::yield();
    ++acquired;
  }
  releaser.join();
  EXPECT_EQ(double_handouts.load(), 0);
  EXPECT_EQ(pool.FreeCountApprox(), options.buffer_count);
}

TEST(FramePoolTest, AcquireAndReleaseAllocateNothing) {
  FramePool::Options options;
  options.buffer_count = 3;
  FramePool pool(options);
  CountingScope counting;
  for (int i = 0; i < 1000; ++i) {
    cv::Mat* buffer = pool.TryAcquire();
    pool.Release(buffer);
  }
  counting.Finish();
  EXPECT_EQ(counting.HeapAllocations(), 0);
  EXPECT_EQ(counting.MatAllocations(), 0);
}

// A real processor that allocates nothing: the frame's mean intensity, by hand (cv::mean and
// friends may use scratch memory of their own, which is not what this test is about).
void MeanProcessor(const cv::Mat& frame, std::int64_t frame_index, double time_s,
                   FrameResult* result) {
  (void)frame_index;
  (void)time_s;
  std::uint64_t sum = 0;
  for (int row = 0; row < frame.rows; ++row) {
    const uchar* pixels = frame.ptr<uchar>(row);
    const int count = frame.cols * frame.channels();
    for (int i = 0; i < count; ++i) sum += pixels[i];
  }
  MarkerState marker;
  marker.id = 0;
  marker.circle.cx = static_cast<double>(sum) / static_cast<double>(frame.total() * 3);
  marker.status = MarkerStatus::kMeasured;
  result->markers.push_back(marker);
  result->markers_requested = 1;
  result->markers_found = 1;
}

void WaitForProcessed(const StreamingTracker& tracker, std::int64_t count) {
  while (tracker.GetStats().processed < count) std::this_thread::yield();
}

struct SteadyStateCounts {
  std::int64_t heap = 0;
  std::int64_t mat = 0;
  std::int64_t results = 0;
};

// Warm-up long enough for every pooled buffer and result slot to have been used once.
constexpr int kWarmupFrames = 300;
constexpr int kMeasuredFrames = 2000;
constexpr std::int64_t kMaxSteadyStateAllocations = 0;

SteadyStateCounts RunSteadyState(bool poll_mode) {
  std::vector<cv::Mat> frames;
  // Small frames keep the hand-written mean cheap under ThreadSanitizer; the buffers' size does
  // not change what allocates.
  for (int i = 0; i < 4; ++i) frames.emplace_back(120, 212, CV_8UC3, cv::Scalar::all(40 * i));
  std::atomic<std::int64_t> callback_results{0};
  StreamingTracker::Options options;
  options.overflow = OverflowPolicy::kBlock;
  StreamingTracker::ResultCallback callback;
  if (!poll_mode) {
    callback = [&](const FrameResult& result) {
      if (result.ok() && result.markers.size() == 1) ++callback_results;
    };
  }
  StreamingTracker tracker(options, MeanProcessor, callback);
  FrameResult out;
  std::int64_t polled = 0;
  auto cycle = [&](int i) {
    const auto status = tracker.Push(frames[i % frames.size()], i / 240.0);
    EXPECT_EQ(status, StreamingTracker::PushStatus::kQueued);
    while (poll_mode && tracker.Poll(&out)) {
      if (out.ok() && out.markers.size() == 1) ++polled;
    }
  };
  for (int i = 0; i < kWarmupFrames; ++i) cycle(i);
  WaitForProcessed(tracker, kWarmupFrames);
  while (poll_mode && tracker.Poll(&out)) ++polled;

  CountingScope counting;
  for (int i = kWarmupFrames; i < kWarmupFrames + kMeasuredFrames; ++i) cycle(i);
  WaitForProcessed(tracker, kWarmupFrames + kMeasuredFrames);
  while (poll_mode && tracker.Poll(&out)) {
    if (out.ok() && out.markers.size() == 1) ++polled;
  }
  counting.Finish();
  tracker.Stop();

  SteadyStateCounts counts;
  counts.heap = counting.HeapAllocations();
  counts.mat = counting.MatAllocations();
  counts.results = poll_mode ? polled : callback_results.load();
  return counts;
}

TEST(FramePoolSteadyStateTest, StreamingCallbackModeAllocatesNothing) {
  const SteadyStateCounts counts = RunSteadyState(/*poll_mode=*/false);
  EXPECT_EQ(counts.heap, kMaxSteadyStateAllocations) << "operator new calls";
  EXPECT_EQ(counts.mat, kMaxSteadyStateAllocations) << "cv::Mat buffer allocations";
  EXPECT_EQ(counts.results, kWarmupFrames + kMeasuredFrames);
}

TEST(FramePoolSteadyStateTest, StreamingPollModeAllocatesNothing) {
  const SteadyStateCounts counts = RunSteadyState(/*poll_mode=*/true);
  EXPECT_EQ(counts.heap, kMaxSteadyStateAllocations) << "operator new calls";
  EXPECT_EQ(counts.mat, kMaxSteadyStateAllocations) << "cv::Mat buffer allocations";
  EXPECT_EQ(counts.results, kWarmupFrames + kMeasuredFrames);
}

TEST(FramePoolSteadyStateTest, ExpectedFrameSizeAllocatesThePoolUpFront) {
  StreamingTracker::Options options;
  options.overflow = OverflowPolicy::kBlock;
  options.expected_frame_size = cv::Size(848, 480);
  options.expected_frame_type = CV_8UC3;
  StreamingTracker tracker(options, MeanProcessor, [](const FrameResult&) {});
  const cv::Mat frame(480, 848, CV_8UC3, cv::Scalar::all(7));
  CountingScope counting;
  EXPECT_EQ(tracker.Push(frame, 0.0), StreamingTracker::PushStatus::kQueued);
  WaitForProcessed(tracker, 1);
  counting.Finish();
  tracker.Stop();
  EXPECT_EQ(counting.MatAllocations(), 0) << "the first frame must find its buffer ready";
}

TEST(FramePoolSteadyStateTest, CountingAllocatorSeesAllocations) {
  // The zero above means something only if the counters do count.
  CountingScope counting;
  auto* heap = new std::vector<int>(100);
  cv::Mat mat(10, 10, CV_8UC1);
  counting.Finish();
  delete heap;
  EXPECT_GE(counting.HeapAllocations(), 2);
  EXPECT_EQ(counting.MatAllocations(), 1);
}

}  // namespace
}  // namespace sphere
