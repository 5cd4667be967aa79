// Proof that a steady-state tracking step allocates nothing: this binary replaces the global
// operator new/delete with counting versions and installs a counting cv::MatAllocator (OpenCV
// allocates pixel buffers through it, not through operator new), as frame_pool_test.cpp does,
// then counts both around the engine's per-marker pattern MarkerTracker::Update + Reseed.
#include "sphere/marker_tracker.hpp"

// GCC pairs the replaced operator new with std::free in the replaced operator delete and, where
// it inlines both, warns of a mismatch that is not one: this file's new and delete are the
// malloc/free pair.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif

#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <new>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "tracking_test_scene.hpp"

namespace {

std::atomic<bool> g_counting{false};
std::atomic<std::int64_t> g_heap_allocations{0};

void* CountedAlloc(std::size_t size) {
  if (g_counting.load(std::memory_order_relaxed)) {
    g_heap_allocations.fetch_add(1, std::memory_order_relaxed);
  }
  return std::malloc(size == 0 ? 1 : size);
}

void* CountedAlignedAlloc(std::size_t size, std::align_val_t alignment) {
  if (g_counting.load(std::memory_order_relaxed)) {
    g_heap_allocations.fetch_add(1, std::memory_order_relaxed);
  }
  const std::size_t a = static_cast<std::size_t>(alignment);
  return std::aligned_alloc(a, (size + a - 1) / a * a);
}

}  // namespace

void* operator new(std::size_t size) {
  void* p = CountedAlloc(size);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}
void* operator new[](std::size_t size) { return operator new(size); }
void* operator new(std::size_t size, const std::nothrow_t&) noexcept { return CountedAlloc(size); }
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept {
  return CountedAlloc(size);
}
void* operator new(std::size_t size, std::align_val_t alignment) {
  void* p = CountedAlignedAlloc(size, alignment);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}
void* operator new[](std::size_t size, std::align_val_t alignment) {
  return operator new(size, alignment);
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

namespace sphere {
namespace {

constexpr std::int64_t kMaxSteadyStateAllocations = 0;
constexpr int kWarmUpSteps = 8;
constexpr int kCountedSteps = 60;

class CountingMatAllocator : public cv::MatAllocator {
 public:
  cv::UMatData* allocate(int dims, const int* sizes, int type, void* data, size_t* step,
                         cv::AccessFlag flags, cv::UMatUsageFlags usage) const override {
    if (g_counting.load(std::memory_order_relaxed)) {
      count_.fetch_add(1, std::memory_order_relaxed);
    }
    return cv::Mat::getStdAllocator()->allocate(dims, sizes, type, data, step, flags, usage);
  }
  bool allocate(cv::UMatData* data, cv::AccessFlag flags, cv::UMatUsageFlags usage) const override {
    return cv::Mat::getStdAllocator()->allocate(data, flags, usage);
  }
  void deallocate(cv::UMatData* data) const override {
    cv::Mat::getStdAllocator()->deallocate(data);
  }
  std::int64_t Count() const { return count_.load(); }

 private:
  mutable std::atomic<std::int64_t> count_{0};
};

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

  CountingMatAllocator mat_allocator;
  cv::MatAllocator* previous = cv::Mat::getDefaultAllocator();
  cv::Mat::setDefaultAllocator(&mat_allocator);
  g_heap_allocations = 0;
  g_counting = true;
  int tracked = 0;
  for (int i = 0; i < kCountedSteps; ++i)
    tracked += step(kWarmUpSteps + 1 + i) == TrackStatus::kTracking;
  g_counting = false;
  cv::Mat::setDefaultAllocator(previous);
  EXPECT_EQ(tracked, kCountedSteps) << "the counted steps must be tracking steps";
  return {g_heap_allocations.load(), mat_allocator.Count()};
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
