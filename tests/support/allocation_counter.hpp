// Test support: counts heap allocations (operator new, every thread) and cv::Mat pixel
// allocations (OpenCV allocates those through its MatAllocator, not operator new), so tests
// and benchmarks can prove that a steady state allocates nothing.
//
// Linking tests/support/allocation_counter.cpp replaces the global operator new/delete of the
// whole binary with counting versions (counting only inside an AllocationCountingScope).
#pragma once

#include <cstdint>
#include <memory>

namespace sphere::testing {

// Counts allocations on every thread for its lifetime (or until Finish()). One at a time.
class AllocationCountingScope {
 public:
  AllocationCountingScope();
  ~AllocationCountingScope();
  AllocationCountingScope(const AllocationCountingScope&) = delete;
  AllocationCountingScope& operator=(const AllocationCountingScope&) = delete;

  void Finish();
  std::int64_t HeapAllocations() const;
  std::int64_t MatAllocations() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sphere::testing
