#include "allocation_counter.hpp"

// GCC pairs the replaced operator new with std::free in the replaced operator delete and, where
// it inlines both (gtest's `new TestClass`), warns of a mismatch that is not one: this file's
// new and delete are the malloc/free pair.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif

#include <atomic>
#include <cstdlib>
#include <new>

#include <opencv2/core.hpp>

#include <cstdint>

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
  const auto align = static_cast<std::size_t>(alignment);
  // aligned_alloc wants a size that is a multiple of the alignment.
  const std::size_t rounded = ((size == 0 ? 1 : size) + align - 1) / align * align;
  return std::aligned_alloc(align, rounded);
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

namespace sphere::testing {
namespace {

// Counts pixel-buffer allocations made through cv::Mat's default allocator and forwards them to
// OpenCV's standard allocator (which then also frees them).
class CountingMatAllocator : public cv::MatAllocator {
 public:
  cv::UMatData* allocate(int dims, const int* sizes, int type, void* data, size_t* step,
                         cv::AccessFlag flags, cv::UMatUsageFlags usage) const override {
    if (g_counting.load(std::memory_order_relaxed)) {
      mat_allocations_.fetch_add(1, std::memory_order_relaxed);
    }
    return cv::Mat::getStdAllocator()->allocate(dims, sizes, type, data, step, flags, usage);
  }
  bool allocate(cv::UMatData* data, cv::AccessFlag flags, cv::UMatUsageFlags usage) const override {
    return cv::Mat::getStdAllocator()->allocate(data, flags, usage);
  }
  void deallocate(cv::UMatData* data) const override {
    cv::Mat::getStdAllocator()->deallocate(data);
  }
  std::int64_t Count() const { return mat_allocations_.load(); }

 private:
  mutable std::atomic<std::int64_t> mat_allocations_{0};
};

}  // namespace

struct AllocationCountingScope::Impl {
  cv::MatAllocator* previous = nullptr;
  CountingMatAllocator mat_allocator;
  bool finished = false;
};

AllocationCountingScope::AllocationCountingScope() : impl_(std::make_unique<Impl>()) {
  impl_->previous = cv::Mat::getDefaultAllocator();
  cv::Mat::setDefaultAllocator(&impl_->mat_allocator);
  g_heap_allocations = 0;
  g_counting = true;
}

AllocationCountingScope::~AllocationCountingScope() { Finish(); }

void AllocationCountingScope::Finish() {
  if (impl_->finished) return;
  g_counting = false;
  // OpenCV takes nullptr literally, so the previous allocator is put back explicitly.
  cv::Mat::setDefaultAllocator(impl_->previous);
  impl_->finished = true;
}

std::int64_t AllocationCountingScope::HeapAllocations() const { return g_heap_allocations.load(); }
std::int64_t AllocationCountingScope::MatAllocations() const {
  return impl_->mat_allocator.Count();
}

}  // namespace sphere::testing
