// The streaming acceptance run: a simulated 240 fps camera for 60 s of frames (LABELS
// long, outside the default ctest run). The 5 s version is in streaming_tracker_test.
#include <cstdint>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "sphere/streaming_tracker.hpp"
#include "streaming_test_util.hpp"

namespace sphere {
namespace {

constexpr double kMaxP99LatencyMs = 4.17;  // one frame period at 240 fps
constexpr std::int64_t kSixtySecondsOfFrames = 60 * 240;

TEST(StreamingTrackerRealtimeLongTest, Sustains240FpsFor60sWithoutDrops) {
  const testing::RealtimeRun run = testing::RunRealtimeScenario(kSixtySecondsOfFrames);
  ::testing::Test::RecordProperty("latency_p50_us",
                                  static_cast<int>(run.camera.stats.latency_p50_ms * 1000));
  ::testing::Test::RecordProperty("latency_p99_us",
                                  static_cast<int>(run.camera.stats.latency_p99_ms * 1000));
  EXPECT_EQ(run.camera.not_queued, 0);
  EXPECT_EQ(run.camera.stats.dropped, 0);
  EXPECT_EQ(run.camera.stats.processed, kSixtySecondsOfFrames);
  EXPECT_EQ(run.results, kSixtySecondsOfFrames);
  EXPECT_EQ(run.wrong_results, 0) << "the processor must really find the ball";
  EXPECT_LE(run.camera.stats.latency_p99_ms, kMaxP99LatencyMs);
}

}  // namespace
}  // namespace sphere
