// Proof that a steady-state tracking step allocates nothing: this binary replaces the global
// operator new/delete with counting versions and installs a counting cv::MatAllocator (OpenCV
// allocates pixel buffers through it, not through operator new) -- support/allocation_counter --
// and counts both around the engine's per-marker pattern MarkerTracker::Update + Reseed.
#include "sphere/marker_tracker.hpp"

#include <cstdint>
#include <cstdio>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "support/allocation_counter.hpp"
#include "tracking_test_scene.hpp"

namespace sphere {
namespace {

constexpr std::int64_t kMaxSteadyStateAllocations = 0;
constexpr int kWarmUpSteps = 8;
constexpr int kCountedSteps = 60;

struct Counts {
  std::int64_t heap = 0, mat = 0;
};

// Frames of a ball that moves and grows from frame to frame (so KCF's refinement pass and the
// points' rescaling both run), tracked with a prediction and re-seeded on the true circle.
Counts CountStepAllocations(bool colour, bool reseed) {
  const cv::Mat background = testing::MakeBackground({320, 240}, 17);
  std::vector<cv::Mat> frames;
  std::vector<Circle> circles;
  for (int i = 0; i < 6; ++i) {
    const Circle c{120.0 + 4.5 * i, 110.0 - 1.5 * i, 12.0 * (1.0 + 0.02 * i)};
    cv::Mat f = testing::DrawBall(background, c);
    if (colour) cv::cvtColor(f, f, cv::COLOR_GRAY2BGR);
    frames.push_back(f);
    circles.push_back(c);
  }
  MarkerTracker tracker;
  tracker.Init(frames[0], circles[0]);
  auto step = [&](int i) {
    const std::size_t k = static_cast<std::size_t>(i % 6);
    const TrackResult r =
        tracker.Update(frames[k], cv::Point2d(circles[k].cx - 0.7, circles[k].cy + 0.4));
    if (reseed) tracker.Reseed(frames[k], circles[k]);
    return r.status;
  };
  for (int i = 1; i <= kWarmUpSteps; ++i) step(i);

  testing::AllocationCountingScope counting;
  int tracked = 0;
  for (int i = 0; i < kCountedSteps; ++i)
    tracked += step(kWarmUpSteps + 1 + i) == TrackStatus::kTracking;
  counting.Finish();
  EXPECT_EQ(tracked, kCountedSteps) << "the counted steps must be tracking steps";
  return {counting.HeapAllocations(), counting.MatAllocations()};
}

TEST(TrackerAllocations, UpdateAndReseedAllocateNothingInSteadyState) {
  for (const bool colour : {false, true}) {
    const Counts c = CountStepAllocations(colour, /*reseed=*/true);
    std::printf("Update+Reseed x %d (%s): %lld heap, %lld cv::Mat allocations\n", kCountedSteps,
                colour ? "BGR" : "gray", static_cast<long long>(c.heap),
                static_cast<long long>(c.mat));
    EXPECT_LE(c.heap, kMaxSteadyStateAllocations) << (colour ? "BGR" : "gray");
    EXPECT_LE(c.mat, kMaxSteadyStateAllocations) << (colour ? "BGR" : "gray");
  }
}

TEST(TrackerAllocations, TrackingAloneAllocatesNothingInSteadyState) {
  const Counts c = CountStepAllocations(/*colour=*/false, /*reseed=*/false);
  std::printf("Update x %d: %lld heap, %lld cv::Mat allocations\n", kCountedSteps,
              static_cast<long long>(c.heap), static_cast<long long>(c.mat));
  EXPECT_LE(c.heap, kMaxSteadyStateAllocations);
  EXPECT_LE(c.mat, kMaxSteadyStateAllocations);
}

}  // namespace
}  // namespace sphere
