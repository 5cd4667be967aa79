#include "sphere/streaming_tracker.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <pthread.h>
#include <sched.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "sphere/frame_format.hpp"

namespace sphere {
namespace {

using PushStatus = StreamingTracker::PushStatus;

// Writes the frame's top-left pixel into cx: frames are filled with their index mod 256, so the
// result tells which frame the processor saw.
void FirstPixelProcessor(const cv::Mat& frame, std::int64_t, double, FrameResult* result) {
  MarkerState marker;
  marker.id = 0;
  marker.circle.cx = frame.at<cv::Vec3b>(0, 0)[0];
  marker.status = MarkerStatus::kMeasured;
  result->markers.push_back(marker);
  result->markers_requested = 1;
  result->markers_found = 1;
}

cv::Mat FrameWithValue(int value, cv::Size size = cv::Size(64, 48)) {
  return cv::Mat(size, CV_8UC3, cv::Scalar::all(value % 256));
}

StreamingTracker::Options BlockingOptions(std::size_t capacity = 8) {
  StreamingTracker::Options options;
  options.queue_capacity = capacity;
  options.result_queue_capacity = capacity + 2;
  options.overflow = OverflowPolicy::kBlock;
  return options;
}

template <typename Exception>
std::string MessageOf(const std::function<void()>& action) {
  try {
    action();
  } catch (const Exception& error) {
    return error.what();
  }
  return "";
}

TEST(StreamingTrackerOptionsTest, ValidateNamesFieldValueAndRule) {
  StreamingTracker::Options options;
  options.queue_capacity = 0;
  EXPECT_EQ(MessageOf<std::invalid_argument>([&] { options.Validate(); }),
            "StreamingTracker::Options::queue_capacity is 0; it must be in 1..65536");
  options = StreamingTracker::Options();
  options.result_queue_capacity = 10;
  EXPECT_NE(MessageOf<std::invalid_argument>([&] {
              options.Validate();
            }).find("result_queue_capacity is 10"),
            std::string::npos);
  options = StreamingTracker::Options();
  options.expected_frame_size = cv::Size(848, 0);
  EXPECT_NE(MessageOf<std::invalid_argument>([&] {
              options.Validate();
            }).find("expected_frame_size is 848x0"),
            std::string::npos);
  options = StreamingTracker::Options();
  options.expected_frame_type = CV_32FC1;
  EXPECT_NE(MessageOf<std::invalid_argument>([&] {
              options.Validate();
            }).find("expected_frame_type is CV_32FC1"),
            std::string::npos);
  EXPECT_NO_THROW(StreamingTracker::Options().Validate());
  EXPECT_THROW(StreamingTracker(options, FirstPixelProcessor), std::invalid_argument);
  EXPECT_THROW(StreamingTracker(StreamingTracker::Options(), nullptr), std::invalid_argument);
}

TEST(LatencyHistogramTest, QuantilesOfKnownSamples) {
  internal::LatencyHistogram histogram;
  EXPECT_EQ(histogram.Quantile(0.5), 0.0);
  // 1000 samples spread evenly over 0..10 ms, one per 10 us bin.
  for (int i = 0; i < 1000; ++i) histogram.Record(0.005 + 0.01 * i);
  constexpr double kBinToleranceMs = 0.01;
  EXPECT_NEAR(histogram.Quantile(0.50), 4.995, kBinToleranceMs);
  EXPECT_NEAR(histogram.Quantile(0.99), 9.895, kBinToleranceMs);
  EXPECT_NEAR(histogram.MaxMs(), 9.995, 1e-12);
  // Samples past the 100 ms range: their quantiles are the maximum, not the range's end.
  for (int i = 0; i < 2000; ++i) histogram.Record(250.0);
  EXPECT_EQ(histogram.Quantile(0.99), 250.0);
}

TEST(StreamingTrackerTest, PushStatusSpellings) {
  EXPECT_STREQ(ToString(PushStatus::kQueued), "queued");
  EXPECT_STREQ(ToString(PushStatus::kDropped), "dropped");
  EXPECT_STREQ(ToString(PushStatus::kStopped), "stopped");
  EXPECT_STREQ(ToString(PushStatus::kBadFrame), "bad_frame");
  for (PushStatus status :
       {PushStatus::kQueued, PushStatus::kDropped, PushStatus::kStopped, PushStatus::kBadFrame}) {
    EXPECT_EQ(PushStatusFromString(ToString(status)), status);
  }
  EXPECT_EQ(PushStatusFromString("Queued"), std::nullopt);
}

TEST(StreamingTrackerTest, CallbackGetsEveryFrameInOrderOnTheTrackingThread) {
  constexpr int kFrames = 300;
  std::vector<FrameResult> results;
  std::thread::id callback_thread;
  StreamingTracker tracker(BlockingOptions(), FirstPixelProcessor, [&](const FrameResult& result) {
    callback_thread = std::this_thread::get_id();
    results.push_back(result);
  });
  for (int i = 0; i < kFrames; ++i) {
    ASSERT_EQ(tracker.Push(FrameWithValue(i), i / 240.0), PushStatus::kQueued);
  }
  tracker.Stop();
  EXPECT_NE(callback_thread, std::this_thread::get_id());
  ASSERT_EQ(results.size(), static_cast<std::size_t>(kFrames));
  for (int i = 0; i < kFrames; ++i) {
    const FrameResult& result = results[static_cast<std::size_t>(i)];
    ASSERT_TRUE(result.ok()) << result.error;
    EXPECT_EQ(result.frame_index, i);
    EXPECT_DOUBLE_EQ(result.time_s, i / 240.0);
    ASSERT_EQ(result.markers.size(), 1u) << "markers must be cleared between frames";
    EXPECT_EQ(result.markers[0].circle.cx, i % 256);
  }
  const StreamingTracker::Stats stats = tracker.GetStats();
  EXPECT_EQ(stats.pushed, kFrames);
  EXPECT_EQ(stats.processed, kFrames);
  EXPECT_EQ(stats.dropped, 0);
  EXPECT_GT(stats.latency_p99_ms, 0.0);
  EXPECT_LE(stats.latency_p50_ms, stats.latency_p99_ms);
}

// PushBySwap hands the caller's pixels to the tracking thread without a copy: the caller gets
// a pooled buffer of the same size back (a different allocation), the processor sees every
// frame's own pixels in order, and a view or a shared frame is copied, never taken.
TEST(StreamingTrackerTest, PushBySwapTakesPixelsWithoutCopyAndCopiesViewsAndSharedFrames) {
  constexpr int kFrames = 200;
  std::vector<FrameResult> results;
  StreamingTracker tracker(BlockingOptions(), FirstPixelProcessor,
                           [&](const FrameResult& result) { results.push_back(result); });
  int swapped = 0;
  for (int i = 0; i < kFrames; ++i) {
    cv::Mat frame = FrameWithValue(i);
    const uchar* before = frame.data;
    ASSERT_EQ(tracker.PushBySwap(&frame, i / 240.0, i), PushStatus::kQueued);
    ASSERT_EQ(frame.size(), cv::Size(64, 48));
    ASSERT_EQ(frame.type(), CV_8UC3);
    swapped += frame.data != before;
  }
  // The first frame sizes the pool from itself; every frame then finds a free buffer of its
  // size, so all of them are taken.
  EXPECT_EQ(swapped, kFrames);

  cv::Mat big = FrameWithValue(7, cv::Size(128, 48));
  cv::Mat view = big(cv::Rect(0, 0, 64, 48));
  ASSERT_EQ(tracker.PushBySwap(&view, 0.0, kFrames), PushStatus::kQueued);
  EXPECT_EQ(view.data, big.data) << "a view must be copied, not taken";
  cv::Mat shared = FrameWithValue(9);
  const cv::Mat other_header = shared;
  ASSERT_EQ(tracker.PushBySwap(&shared, 0.0, kFrames + 1), PushStatus::kQueued);
  EXPECT_EQ(shared.data, other_header.data) << "pixels someone else holds must be copied";
  tracker.Stop();

  ASSERT_EQ(results.size(), static_cast<std::size_t>(kFrames + 2));
  for (int i = 0; i < kFrames; ++i) {
    const FrameResult& result = results[static_cast<std::size_t>(i)];
    ASSERT_EQ(result.markers.size(), 1u);
    EXPECT_EQ(result.frame_index, i);
    EXPECT_EQ(result.markers[0].circle.cx, i % 256);
  }
  EXPECT_EQ(results[kFrames].markers[0].circle.cx, 7);
  EXPECT_EQ(results[kFrames + 1].markers[0].circle.cx, 9);
}

TEST(StreamingTrackerTest, PollGetsEveryFrameInOrder) {
  constexpr int kFrames = 300;
  StreamingTracker tracker(BlockingOptions(), FirstPixelProcessor);
  std::vector<std::int64_t> indices;
  FrameResult out;
  for (int i = 0; i < kFrames; ++i) {
    ASSERT_EQ(tracker.Push(FrameWithValue(i), i / 240.0), PushStatus::kQueued);
    while (tracker.Poll(&out)) {
      ASSERT_EQ(out.markers.size(), 1u);
      EXPECT_EQ(out.markers[0].circle.cx, out.frame_index % 256);
      indices.push_back(out.frame_index);
    }
  }
  tracker.Stop();
  while (tracker.Poll(&out)) indices.push_back(out.frame_index);
  ASSERT_EQ(indices.size(), static_cast<std::size_t>(kFrames));
  for (int i = 0; i < kFrames; ++i) EXPECT_EQ(indices[static_cast<std::size_t>(i)], i);
}

TEST(StreamingTrackerTest, PollFromAnotherThread) {
  constexpr int kFrames = 2000;
  StreamingTracker tracker(BlockingOptions(4), FirstPixelProcessor);
  std::atomic<bool> done{false};
  std::int64_t polled = 0;
  std::int64_t out_of_order = 0;
  std::thread consumer([&] {
    FrameResult out;
    for (;;) {
      const bool finished = done.load();
      while (tracker.Poll(&out)) {
        if (out.frame_index != polled) ++out_of_order;
        ++polled;
      }
      if (finished) break;
      std::this_thread::yield();
    }
  });
  for (int i = 0; i < kFrames; ++i) {
    ASSERT_EQ(tracker.Push(FrameWithValue(i), 0.0), PushStatus::kQueued);
  }
  tracker.Stop();
  done = true;
  consumer.join();
  EXPECT_EQ(polled, kFrames);
  EXPECT_EQ(out_of_order, 0);
}

TEST(StreamingTrackerTest, StopDrainsQueuedFramesAndJoins) {
  constexpr int kFrames = 20;
  std::atomic<int> results{0};
  StreamingTracker tracker(
      BlockingOptions(32),
      [](const cv::Mat& frame, std::int64_t index, double t, FrameResult* r) {
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
        FirstPixelProcessor(frame, index, t, r);
      },
      [&](const FrameResult&) { ++results; });
  for (int i = 0; i < kFrames; ++i)
    ASSERT_EQ(tracker.Push(FrameWithValue(i), 0.0), PushStatus::kQueued);
  tracker.Stop();  // most frames are still queued here
  EXPECT_EQ(results.load(), kFrames);
  EXPECT_EQ(tracker.GetStats().processed, kFrames);
  tracker.Stop();  // idempotent
  EXPECT_EQ(tracker.Push(FrameWithValue(0), 0.0), PushStatus::kStopped);
  EXPECT_EQ(tracker.GetStats().pushed, kFrames);
}

TEST(StreamingTrackerTest, DestructionWithoutStopDeliversEverything) {
  constexpr int kFrames = 15;
  std::atomic<int> results{0};
  {
    StreamingTracker tracker(
        BlockingOptions(32),
        [](const cv::Mat& f, std::int64_t i, double t, FrameResult* r) {
          std::this_thread::sleep_for(std::chrono::milliseconds(1));
          FirstPixelProcessor(f, i, t, r);
        },
        [&](const FrameResult&) { ++results; });
    for (int i = 0; i < kFrames; ++i)
      ASSERT_EQ(tracker.Push(FrameWithValue(i), 0.0), PushStatus::kQueued);
  }
  EXPECT_EQ(results.load(), kFrames);
}

TEST(StreamingTrackerTest, DestructionOfAnIdleTrackerIsSafe) {
  for (int i = 0; i < 50; ++i) {
    StreamingTracker tracker(StreamingTracker::Options(), FirstPixelProcessor);
  }
}

TEST(StreamingTrackerTest, DropAndCountWithASlowProcessor) {
  constexpr int kFrames = 100;
  constexpr std::size_t kCapacity = 4;
  StreamingTracker::Options options;
  options.queue_capacity = kCapacity;
  options.overflow = OverflowPolicy::kDropAndCount;
  std::atomic<int> results{0};
  StreamingTracker tracker(
      options,
      [](const cv::Mat& f, std::int64_t i, double t, FrameResult* r) {
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
        FirstPixelProcessor(f, i, t, r);
      },
      [&](const FrameResult&) { ++results; });
  int queued = 0;
  int dropped = 0;
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < kFrames; ++i) {
    const PushStatus status = tracker.Push(FrameWithValue(i), 0.0);
    if (status == PushStatus::kQueued) ++queued;
    if (status == PushStatus::kDropped) ++dropped;
  }
  const double push_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  tracker.Stop();
  const StreamingTracker::Stats stats = tracker.GetStats();
  EXPECT_EQ(queued + dropped, kFrames);
  EXPECT_GT(dropped, 0);
  EXPECT_EQ(stats.dropped, dropped);
  EXPECT_EQ(stats.pushed, queued);
  EXPECT_EQ(stats.processed, queued);
  EXPECT_EQ(results.load(), queued);
  // The processor needs >= 2 ms a frame; pushes that waited for it would take >= 200 ms.
  constexpr double kMaxNonBlockingPushMs = 100.0;
  EXPECT_LT(push_ms, kMaxNonBlockingPushMs);
}

TEST(StreamingTrackerTest, DroppedFramesShowAsIndexGaps) {
  StreamingTracker::Options options;
  options.queue_capacity = 1;
  options.result_queue_capacity = 3;
  std::vector<std::int64_t> indices;
  std::mutex gate;
  std::atomic<bool> holding_first{false};
  gate.lock();  // holds the processor on the first frame
  StreamingTracker tracker(
      options,
      [&](const cv::Mat& f, std::int64_t i, double t, FrameResult* r) {
        if (i == 0) {
          holding_first = true;
          std::lock_guard<std::mutex> wait(gate);
        }
        FirstPixelProcessor(f, i, t, r);
      },
      [&](const FrameResult& r) { indices.push_back(r.frame_index); });
  EXPECT_EQ(tracker.Push(FrameWithValue(0), 0.0), PushStatus::kQueued);
  // Frame 0 is off the queue once the processor runs on it; it then waits on the gate.
  while (!holding_first) std::this_thread::yield();
  EXPECT_EQ(tracker.Push(FrameWithValue(1), 0.0), PushStatus::kQueued);
  EXPECT_EQ(tracker.Push(FrameWithValue(2), 0.0), PushStatus::kDropped);
  EXPECT_EQ(tracker.Push(FrameWithValue(3), 0.0), PushStatus::kDropped);
  gate.unlock();
  while (tracker.GetStats().processed < 2) std::this_thread::yield();
  EXPECT_EQ(tracker.Push(FrameWithValue(4), 0.0), PushStatus::kQueued);
  tracker.Stop();
  EXPECT_EQ(indices, (std::vector<std::int64_t>{0, 1, 4}));
}

TEST(StreamingTrackerTest, BlockNeverDrops) {
  constexpr int kFrames = 100;
  std::atomic<int> results{0};
  StreamingTracker tracker(
      BlockingOptions(2),
      [](const cv::Mat& f, std::int64_t i, double t, FrameResult* r) {
        std::this_thread::sleep_for(std::chrono::microseconds(500));
        FirstPixelProcessor(f, i, t, r);
      },
      [&](const FrameResult&) { ++results; });
  for (int i = 0; i < kFrames; ++i) {
    ASSERT_EQ(tracker.Push(FrameWithValue(i), 0.0), PushStatus::kQueued);
  }
  tracker.Stop();
  EXPECT_EQ(results.load(), kFrames);
  EXPECT_EQ(tracker.GetStats().dropped, 0);
}

TEST(StreamingTrackerTest, RejectsUnusableFrames) {
  StreamingTracker tracker(BlockingOptions(), FirstPixelProcessor);
  EXPECT_EQ(tracker.Push(cv::Mat(), 0.0), PushStatus::kBadFrame);
  EXPECT_EQ(tracker.Push(cv::Mat(4, 4, CV_32FC1), 0.0), PushStatus::kBadFrame);
  EXPECT_EQ(tracker.Push(cv::Mat(4, 4, CV_8UC2), 0.0), PushStatus::kBadFrame);
  tracker.Stop();
  EXPECT_EQ(tracker.GetStats().bad_frames, 3);
  EXPECT_EQ(tracker.GetStats().processed, 0);
}

TEST(StreamingTrackerTest, AcceptsGray16BitAndBgraFramesAsTheyAre) {
  std::vector<int> types;
  StreamingTracker tracker(
      BlockingOptions(),
      [&](const cv::Mat& f, std::int64_t, double, FrameResult*) { types.push_back(f.type()); },
      [](const FrameResult&) {});
  for (int type : {CV_8UC1, CV_16UC1, CV_8UC4, CV_16UC3, CV_8UC3}) {
    ASSERT_EQ(tracker.Push(cv::Mat(48, 64, type, cv::Scalar::all(1)), 0.0), PushStatus::kQueued);
  }
  tracker.Stop();
  EXPECT_EQ(types, (std::vector<int>{CV_8UC1, CV_16UC1, CV_8UC4, CV_16UC3, CV_8UC3}));
}

TEST(StreamingTrackerTest, FollowsASizeChange) {
  std::vector<cv::Size> sizes;
  std::vector<double> values;
  StreamingTracker tracker(
      BlockingOptions(2),
      [&](const cv::Mat& f, std::int64_t, double, FrameResult*) {
        sizes.push_back(f.size());
        values.push_back(f.at<cv::Vec3b>(f.rows - 1, f.cols - 1)[0]);
      },
      [](const FrameResult&) {});
  for (int i = 0; i < 6; ++i) {
    const cv::Size size = i < 3 ? cv::Size(64, 48) : cv::Size(128, 96);
    ASSERT_EQ(tracker.Push(FrameWithValue(i, size), 0.0), PushStatus::kQueued);
  }
  tracker.Stop();
  ASSERT_EQ(sizes.size(), 6u);
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(sizes[static_cast<std::size_t>(i)], i < 3 ? cv::Size(64, 48) : cv::Size(128, 96));
    EXPECT_EQ(values[static_cast<std::size_t>(i)], i);
  }
}

TEST(StreamingTrackerTest, ProcessorExceptionBecomesTheResultsError) {
  std::vector<std::string> errors;
  StreamingTracker tracker(
      BlockingOptions(),
      [](const cv::Mat& f, std::int64_t i, double t, FrameResult* r) {
        if (i == 1) throw std::runtime_error("engine failed");
        FirstPixelProcessor(f, i, t, r);
      },
      [&](const FrameResult& r) { errors.push_back(r.error); });
  for (int i = 0; i < 3; ++i) ASSERT_EQ(tracker.Push(FrameWithValue(i), 0.0), PushStatus::kQueued);
  tracker.Stop();
  EXPECT_EQ(errors, (std::vector<std::string>{"", "processor failed: engine failed", ""}));
}

TEST(StreamingTrackerTest, CallbackExceptionIsCountedAndTheStreamGoesOn) {
  std::atomic<int> results{0};
  StreamingTracker tracker(BlockingOptions(), FirstPixelProcessor, [&](const FrameResult& r) {
    ++results;
    if (r.frame_index == 0) throw std::runtime_error("caller's bug");
  });
  for (int i = 0; i < 3; ++i) ASSERT_EQ(tracker.Push(FrameWithValue(i), 0.0), PushStatus::kQueued);
  tracker.Stop();
  EXPECT_EQ(results.load(), 3);
  EXPECT_EQ(tracker.GetStats().callback_errors, 1);
}

TEST(StreamingTrackerTest, CallerFrameIndexIsKept) {
  std::vector<std::int64_t> indices;
  StreamingTracker tracker(BlockingOptions(), FirstPixelProcessor,
                           [&](const FrameResult& r) { indices.push_back(r.frame_index); });
  for (std::int64_t index : {10, 11, 15}) {
    ASSERT_EQ(tracker.Push(FrameWithValue(0), 0.0, index), PushStatus::kQueued);
  }
  tracker.Stop();
  EXPECT_EQ(indices, (std::vector<std::int64_t>{10, 11, 15}));
}

TEST(StreamingTrackerTest, StopFromAnotherThreadWhilePushingLosesNothing) {
  // Every push that returned kQueued has a result, however Stop() interleaves with it.
  for (int round = 0; round < 20; ++round) {
    std::atomic<std::int64_t> results{0};
    StreamingTracker::Options options = BlockingOptions(4);
    options.overflow = round % 2 == 0 ? OverflowPolicy::kBlock : OverflowPolicy::kDropAndCount;
    StreamingTracker tracker(options, FirstPixelProcessor, [&](const FrameResult&) { ++results; });
    std::int64_t queued = 0;
    std::thread capture([&] {
      const cv::Mat frame = FrameWithValue(1);
      for (int i = 0; i < 100000; ++i) {
        const PushStatus status = tracker.Push(frame, 0.0);
        if (status == PushStatus::kStopped) break;
        if (status == PushStatus::kQueued) ++queued;
      }
    });
    std::this_thread::sleep_for(std::chrono::microseconds(200 * (round % 5)));
    tracker.Stop();
    capture.join();
    EXPECT_EQ(results.load(), queued) << "round " << round;
    EXPECT_EQ(tracker.GetStats().processed, queued);
  }
}

TEST(StreamingTrackerTest, PollModeStopWithoutPollingKeepsEveryResult) {
  StreamingTracker::Options options = BlockingOptions(4);  // 6 result slots
  StreamingTracker tracker(options, FirstPixelProcessor);
  for (int i = 0; i < 6; ++i) ASSERT_EQ(tracker.Push(FrameWithValue(i), 0.0), PushStatus::kQueued);
  while (tracker.GetStats().processed < 6) std::this_thread::yield();
  // All result slots are full now; these frames can only be processed once Stop() is called.
  for (int i = 6; i < 9; ++i) ASSERT_EQ(tracker.Push(FrameWithValue(i), 0.0), PushStatus::kQueued);
  tracker.Stop();  // must not wait for a Poll that this thread would only make afterwards
  EXPECT_EQ(tracker.GetStats().processed, 9);
  FrameResult out;
  int polled = 0;
  while (tracker.Poll(&out)) {
    EXPECT_EQ(out.frame_index, polled);
    EXPECT_EQ(out.markers.size(), 1u);
    ++polled;
  }
  EXPECT_EQ(polled, 9);
}

// ---- the live scenario -----------------------------------------------------------

// 848x480 BGR frames with one bright ball on a textured background, the ball moving on a
// circle, so that the processor has real pixels to work on and its answer can be checked.
struct SyntheticClip {
  std::vector<cv::Mat> frames;
  std::vector<cv::Point2d> centres;
  double radius_px = 12.0;
};

SyntheticClip MakeClip(int frame_count, cv::Size size = cv::Size(848, 480),
                       double radius_px = 12.0) {
  SyntheticClip clip;
  clip.radius_px = radius_px;
  cv::RNG rng(20261212);  // fixed seed
  cv::Mat background(size, CV_8UC3);
  rng.fill(background, cv::RNG::UNIFORM, cv::Scalar::all(20), cv::Scalar::all(90));
  for (int i = 0; i < frame_count; ++i) {
    const double angle = 2.0 * CV_PI * i / frame_count;
    const cv::Point2d centre(size.width * (0.5 + 0.25 * std::cos(angle)),
                             size.height * (0.5 + 0.3 * std::sin(angle)));
    cv::Mat frame = background.clone();
    constexpr int kShift = 4;  // sub-pixel drawing: 1/16 px
    cv::circle(frame, cv::Point(cvRound(centre.x * 16), cvRound(centre.y * 16)),
               cvRound(clip.radius_px * 16), cv::Scalar(230, 230, 230), cv::FILLED, cv::LINE_AA,
               kShift);
    clip.frames.push_back(frame);
    clip.centres.push_back(centre);
  }
  return clip;
}

// Finds the ball the way a simple detector would: gray, blur, threshold, moments. Its buffers
// are members so that it does what an engine does per frame, about 1 ms at 848x480.
class BrightBallProcessor {
 public:
  void operator()(const cv::Mat& frame, std::int64_t frame_index, double time_s,
                  FrameResult* result) {
    (void)frame_index;
    (void)time_s;
    ToGray8(frame, &gray_);
    cv::GaussianBlur(gray_, blurred_, cv::Size(9, 9), 2.0);
    cv::threshold(blurred_, mask_, 160, 255, cv::THRESH_BINARY);
    const cv::Moments moments = cv::moments(mask_, /*binaryImage=*/true);
    result->markers_requested = 1;
    MarkerState marker;
    marker.id = 0;
    if (moments.m00 > 0) {
      marker.circle.cx = moments.m10 / moments.m00;
      marker.circle.cy = moments.m01 / moments.m00;
      marker.circle.r = std::sqrt(moments.m00 / CV_PI);
      marker.status = MarkerStatus::kMeasured;
      marker.quality = 1.0;
      result->markers_found = 1;
    }
    result->markers.push_back(marker);
  }

 private:
  cv::Mat gray_, blurred_, mask_;
};

struct CameraRun {
  std::int64_t frames = 0;
  std::int64_t not_queued = 0;   // Push returned anything but kQueued
  std::int64_t late_pushes = 0;  // the camera thread itself missed its slot by a whole period
  StreamingTracker::Stats stats;
};

// Pushes `frame_count` frames at `fps` from this thread, as a camera driver would, then
// Stop()s and returns the statistics.
CameraRun RunCamera(StreamingTracker* tracker, const SyntheticClip& clip, double fps,
                    std::int64_t frame_count) {
  using Clock = std::chrono::steady_clock;
  const auto period =
      std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / fps));
  CameraRun run;
  run.frames = frame_count;
  const Clock::time_point start = Clock::now() + std::chrono::milliseconds(20);
  for (std::int64_t i = 0; i < frame_count; ++i) {
    const Clock::time_point due = start + period * i;
    std::this_thread::sleep_until(due);
    if (Clock::now() - due > period) ++run.late_pushes;
    const cv::Mat& frame = clip.frames[static_cast<std::size_t>(i) % clip.frames.size()];
    if (tracker->Push(frame, static_cast<double>(i) / fps) !=
        StreamingTracker::PushStatus::kQueued) {
      ++run.not_queued;
    }
  }
  tracker->Stop();
  run.stats = tracker->GetStats();
  return run;
}

// While alive, the calling thread runs under SCHED_FIFO when the process may ask for it (root or
// CAP_SYS_NICE), so that on a loaded machine the camera and tracking threads wake on time, as
// a capture program's threads would; otherwise nothing changes and the run says so. A modest
// priority, and both threads block between frames, so nothing else is starved. The 4.17 ms p99
// budget is not touched: only the scheduling of the measuring threads.
class RealtimePriority {
 public:
  RealtimePriority() {
    if (pthread_getschedparam(pthread_self(), &old_policy_, &old_param_) != 0) return;
    sched_param param{};
    param.sched_priority = sched_get_priority_min(SCHED_FIFO) + 10;
    raised_ = pthread_setschedparam(pthread_self(), SCHED_FIFO, &param) == 0;
  }
  ~RealtimePriority() {
    if (raised_) pthread_setschedparam(pthread_self(), old_policy_, &old_param_);
  }
  RealtimePriority(const RealtimePriority&) = delete;
  RealtimePriority& operator=(const RealtimePriority&) = delete;
  bool raised() const { return raised_; }

 private:
  int old_policy_ = SCHED_OTHER;
  sched_param old_param_{};
  bool raised_ = false;
};

struct RealtimeRun {
  CameraRun camera;
  std::int64_t results = 0;
  std::int64_t wrong_results = 0;  // ball not found within 1 px of its true centre
};

// The live scenario: a camera pushing every 1/240 s under kDropAndCount, a processor
// doing ~1 ms of real image work, results by callback. Prints the latencies.
RealtimeRun RunRealtimeScenario(std::int64_t frame_count) {
  constexpr double kCameraFps = 240.0;
  constexpr double kMaxCentreErrorPx = 1.0;
  cv::setNumThreads(0);  // the engine works single-threaded on the tracking thread
  const SyntheticClip clip = MakeClip(48);
  StreamingTracker::Options options;
  options.overflow = OverflowPolicy::kDropAndCount;
  options.expected_frame_size = clip.frames[0].size();  // a camera knows its mode
  options.expected_frame_type = clip.frames[0].type();
  std::atomic<std::int64_t> results{0};
  std::atomic<std::int64_t> wrong{0};
  auto processor = std::make_shared<BrightBallProcessor>();
  const RealtimePriority camera_priority;  // this thread is the camera
  // The tracking thread raises itself on its first frame, for good: it ends with the tracker.
  auto tracking_raised = std::make_shared<std::atomic<int>>(-1);  // -1 not tried, 0 no, 1 yes
  StreamingTracker tracker(
      options,
      [processor, tracking_raised](const cv::Mat& f, std::int64_t i, double t, FrameResult* r) {
        if (tracking_raised->load(std::memory_order_relaxed) < 0) {
          sched_param param{};
          param.sched_priority = sched_get_priority_min(SCHED_FIFO) + 10;
          tracking_raised->store(pthread_setschedparam(pthread_self(), SCHED_FIFO, &param) == 0);
        }
        (*processor)(f, i, t, r);
      },
      [&](const FrameResult& r) {
        ++results;
        const cv::Point2d truth =
            clip.centres[static_cast<std::size_t>(r.frame_index) % clip.centres.size()];
        if (r.markers.empty() || r.markers[0].status != MarkerStatus::kMeasured ||
            std::hypot(r.markers[0].circle.cx - truth.x, r.markers[0].circle.cy - truth.y) >
                kMaxCentreErrorPx) {
          ++wrong;
        }
      });
  RealtimeRun run;
  run.camera = RunCamera(&tracker, clip, kCameraFps, frame_count);
  run.results = results.load();
  run.wrong_results = wrong.load();
  const StreamingTracker::Stats& stats = run.camera.stats;
  std::cout << "240 fps camera, " << frame_count << " frames: push->result p50 "
            << stats.latency_p50_ms << " ms, p99 " << stats.latency_p99_ms << " ms, max "
            << stats.latency_max_ms << " ms (budget p99 <= 4.17 ms); dropped " << stats.dropped
            << ", camera pushes late by > 1 period " << run.camera.late_pushes
            << "; SCHED_FIFO camera " << (camera_priority.raised() ? "yes" : "no (not permitted)")
            << ", tracking " << (tracking_raised->load() > 0 ? "yes" : "no (not permitted)")
            << "\n";
  return run;
}

// Sanitizers slow our own code several-fold, so there the realtime runs check that no queued
// frame is lost and every result is right, but not how fast: timing is the release build's.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
constexpr bool kTimingIsMeaningful = false;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
constexpr bool kTimingIsMeaningful = false;
#else
constexpr bool kTimingIsMeaningful = true;
#endif
#else
constexpr bool kTimingIsMeaningful = true;
#endif

constexpr double kMaxP99LatencyMs = 4.17;  // one frame period at 240 fps
constexpr std::int64_t kFiveSecondsOfFrames = 5 * 240;
constexpr std::int64_t kSixtySecondsOfFrames = 60 * 240;

void ExpectRealtime(const RealtimeRun& run, std::int64_t frame_count) {
  const StreamingTracker::Stats& stats = run.camera.stats;
  ::testing::Test::RecordProperty("latency_p50_us", static_cast<int>(stats.latency_p50_ms * 1000));
  ::testing::Test::RecordProperty("latency_p99_us", static_cast<int>(stats.latency_p99_ms * 1000));
  EXPECT_EQ(stats.pushed + stats.dropped, frame_count);
  EXPECT_EQ(stats.processed, stats.pushed) << "every queued frame must be processed";
  EXPECT_EQ(run.results, stats.pushed);
  EXPECT_EQ(run.wrong_results, 0) << "the processor must really find the ball";
  if (!kTimingIsMeaningful) {
    std::cout << "sanitizer build: latency and drops reported, not asserted\n";
    return;
  }
  EXPECT_EQ(run.camera.not_queued, 0);
  EXPECT_EQ(stats.dropped, 0);
  EXPECT_LE(stats.latency_p99_ms, kMaxP99LatencyMs)
      << run.camera.late_pushes << " camera pushes were themselves late by over a frame period "
      << "(machine overloaded?)";
}

// Registered with RUN_SERIAL (tests/CMakeLists.txt) so that no other test shares the cores.
TEST(StreamingTrackerRealtimeTest, Sustains240FpsFor5sWithoutDrops) {
  ExpectRealtime(RunRealtimeScenario(kFiveSecondsOfFrames), kFiveSecondsOfFrames);
}

// The acceptance run, LABELS long: outside the default ctest run.
TEST(StreamingTrackerRealtimeLongTest, Sustains240FpsFor60sWithoutDrops) {
  ExpectRealtime(RunRealtimeScenario(kSixtySecondsOfFrames), kSixtySecondsOfFrames);
}

// ---- soak (issue 10): a million frames, flat memory ---------------------------------------

// kB, resident set size of this process (Linux; -1 elsewhere).
long ResidentKb() {
  std::ifstream statm("/proc/self/statm");
  long total_pages = 0;
  long resident_pages = 0;
  if (!(statm >> total_pages >> resident_pages)) return -1;
  return resident_pages * (sysconf(_SC_PAGESIZE) / 1024);
}

constexpr std::int64_t kSoakFrames = 1000000;
constexpr std::int64_t kSoakWarmupFrames = 10000;
constexpr long kMaxSoakRssGrowthKb = 1024;  // issue 10: RSS grows <= 1 MiB after warm-up

// LABELS long. Synthetic 212x120 frames in memory (small, so a million take about a minute),
// pushed as fast as kBlock allows, with the bright-ball processor, results polled on the
// capture thread.
TEST(StreamingTrackerSoakLongTest, MillionFramesWithFlatMemory) {
  if (ResidentKb() < 0) GTEST_SKIP() << "no /proc/self/statm";
  cv::setNumThreads(0);
  const std::vector<cv::Mat> frames = MakeClip(16, cv::Size(212, 120), 8.0).frames;
  StreamingTracker::Options options;
  options.overflow = OverflowPolicy::kBlock;
  auto processor = std::make_shared<BrightBallProcessor>();
  StreamingTracker tracker(options, [processor](const cv::Mat& f, std::int64_t i, double t,
                                                FrameResult* r) { (*processor)(f, i, t, r); });
  FrameResult out;
  std::int64_t results = 0;
  std::int64_t not_found = 0;
  long warm_rss_kb = 0;
  long peak_rss_kb = 0;
  const auto start = std::chrono::steady_clock::now();
  for (std::int64_t i = 0; i < kSoakFrames; ++i) {
    ASSERT_EQ(tracker.Push(frames[static_cast<std::size_t>(i) % frames.size()], i / 240.0),
              PushStatus::kQueued);
    while (tracker.Poll(&out)) {
      ++results;
      if (out.markers_found != 1) ++not_found;
    }
    if (i == kSoakWarmupFrames) warm_rss_kb = ResidentKb();
    if (i > kSoakWarmupFrames && i % 10000 == 0) peak_rss_kb = std::max(peak_rss_kb, ResidentKb());
  }
  tracker.Stop();
  while (tracker.Poll(&out)) ++results;
  peak_rss_kb = std::max(peak_rss_kb, ResidentKb());
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << "soak: " << kSoakFrames << " frames in " << seconds << " s ("
            << kSoakFrames / seconds << " fps); RSS after warm-up " << warm_rss_kb
            << " kB, peak after " << peak_rss_kb << " kB, growth " << peak_rss_kb - warm_rss_kb
            << " kB (budget <= " << kMaxSoakRssGrowthKb << " kB)\n";
  ::testing::Test::RecordProperty("rss_growth_kb", static_cast<int>(peak_rss_kb - warm_rss_kb));
  EXPECT_EQ(results, kSoakFrames);
  EXPECT_EQ(not_found, 0);
  EXPECT_LE(peak_rss_kb - warm_rss_kb, kMaxSoakRssGrowthKb);
}

}  // namespace
}  // namespace sphere
