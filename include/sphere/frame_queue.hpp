// A bounded, lock-free single-producer/single-consumer queue, and the policy a producer follows
// when it is full. Header-only: the streaming tracker moves frames from the capture thread to
// the tracking thread through it, and the frame pool uses it as its free list.
#pragma once

#include <atomic>
#include <cassert>
#include <cstddef>
#include <memory>
#include <new>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>

namespace sphere {

// What a producer does when the queue is full.
enum class OverflowPolicy {
  kBlock,         // the producer waits for room: nothing is lost, runs are deterministic (files)
  kDropAndCount,  // the producer drops the item and counts it, never waits (live cameras)
};

// "block", "drop": the spelling of the config file and the CLI.
inline const char* ToString(OverflowPolicy policy) {
  switch (policy) {
    case OverflowPolicy::kBlock:
      return "block";
    case OverflowPolicy::kDropAndCount:
      return "drop";
  }
  return "drop";
}

// Inverse of ToString; std::nullopt for any other spelling.
inline std::optional<OverflowPolicy> OverflowPolicyFromString(std::string_view text) {
  if (text == "block") return OverflowPolicy::kBlock;
  if (text == "drop") return OverflowPolicy::kDropAndCount;
  return std::nullopt;
}

// The size of the cache line that the indices are kept apart by. Fixed rather than
// std::hardware_destructive_interference_size, which GCC warns is not ABI-stable.
inline constexpr std::size_t kCacheLineBytes = 64;

template <typename T>
class SpscQueue {
  // Design: a ring of capacity + 1 slots (one always empty, so full and empty differ without a
  // shared counter), after rigtorp/SPSCQueue and cameron314/readerwriterqueue. Only the
  // producer writes write_index_ and only the consumer writes read_index_; each sits on its own
  // cache line together with the owner's cached copy of the other side's index, so in steady
  // state each side touches the other's line only when its cached copy says the ring looks full
  // (producer) or empty (consumer). Release stores publish a slot's contents; acquire loads
  // observe them. Slots are raw storage: an element lives exactly from its push to its pop, so
  // T needs no default constructor and the queue never constructs more than it destroys. Padding
  // slots at both ends keep neighbouring heap objects off the ring's first and last lines.
  // Nothing allocates after construction.
 public:
  // Any thread, before the queue is shared. capacity >= 1 items.
  explicit SpscQueue(std::size_t capacity) : capacity_(capacity), slot_count_(capacity + 1) {
    if (capacity < 1) {
      throw std::invalid_argument("SpscQueue capacity is 0; it must be at least 1");
    }
    if (capacity > kMaxCapacity) {
      throw std::invalid_argument("SpscQueue capacity is " + std::to_string(capacity) +
                                  "; it must be at most " + std::to_string(kMaxCapacity));
    }
    slots_ = std::make_unique<Slot[]>(slot_count_ + 2 * kPaddingSlots);
  }

  // Any thread, once neither side uses the queue any more. Destroys the items still queued.
  ~SpscQueue() {
    while (Front() != nullptr) Pop();
  }

  SpscQueue(const SpscQueue&) = delete;
  SpscQueue& operator=(const SpscQueue&) = delete;
  SpscQueue(SpscQueue&&) = delete;
  SpscQueue& operator=(SpscQueue&&) = delete;

  // Producer thread only. Constructs an item in place; false (and nothing constructed) when full.
  template <typename... Args>
  [[nodiscard]] bool TryEmplace(Args&&... args) noexcept(
      std::is_nothrow_constructible_v<T, Args&&...>) {
    const std::size_t write = write_index_.load(std::memory_order_relaxed);
    const std::size_t next = Next(write);
    if (next == read_index_cache_) {
      read_index_cache_ = read_index_.load(std::memory_order_acquire);
      if (next == read_index_cache_) return false;
    }
    ::new (static_cast<void*>(SlotAddress(write))) T(std::forward<Args>(args)...);
    write_index_.store(next, std::memory_order_release);
    return true;
  }

  // Producer thread only. Copies `value` in; false when full.
  [[nodiscard]] bool TryPush(const T& value) noexcept(std::is_nothrow_copy_constructible_v<T>) {
    return TryEmplace(value);
  }

  // Producer thread only. Moves `value` in; false (and `value` untouched) when full.
  [[nodiscard]] bool TryPush(T&& value) noexcept(std::is_nothrow_move_constructible_v<T>) {
    return TryEmplace(std::move(value));
  }

  // Consumer thread only. The oldest item, or nullptr when the queue is empty. The item stays
  // valid, and owned by the queue, until Pop().
  T* Front() noexcept {
    const std::size_t read = read_index_.load(std::memory_order_relaxed);
    if (read == write_index_cache_) {
      write_index_cache_ = write_index_.load(std::memory_order_acquire);
      if (read == write_index_cache_) return nullptr;
    }
    return Item(read);
  }

  // Consumer thread only. Destroys the oldest item. Precondition: the queue is not empty
  // (Front() != nullptr).
  void Pop() noexcept {
    const std::size_t read = read_index_.load(std::memory_order_relaxed);
    // Keeps the cached write index at or ahead of the read index even when Pop() is called
    // without a Front() first; Front() relies on that to tell empty from non-empty.
    if (read == write_index_cache_) {
      write_index_cache_ = write_index_.load(std::memory_order_acquire);
      assert(read != write_index_cache_ && "Pop() on an empty SpscQueue");
    }
    Item(read)->~T();
    read_index_.store(Next(read), std::memory_order_release);
  }

  // Any thread. The number of items; exact when neither side is running, otherwise a value it
  // had at some moment during the call.
  std::size_t SizeApprox() const noexcept {
    const std::size_t read = read_index_.load(std::memory_order_acquire);
    const std::size_t write = write_index_.load(std::memory_order_acquire);
    return write >= read ? write - read : write + slot_count_ - read;
  }

  // Any thread.
  bool EmptyApprox() const noexcept { return SizeApprox() == 0; }

  // Any thread. The most items the queue holds at once.
  std::size_t Capacity() const noexcept { return capacity_; }

 private:
  // Enough that a slot index plus the padding never overflows, with room to spare.
  static constexpr std::size_t kMaxCapacity = (std::size_t{1} << (sizeof(std::size_t) * 4)) - 1;
  // sizeof(T) is meant even when T is a pointer (the frame pool queues cv::Mat*).
  static constexpr std::size_t kPaddingSlots =
      (kCacheLineBytes - 1) / sizeof(T) + 1;  // NOLINT(bugprone-sizeof-expression)

  struct Slot {
    alignas(T) unsigned char bytes[sizeof(T)];  // NOLINT(bugprone-sizeof-expression)
  };

  std::size_t Next(std::size_t index) const noexcept {
    const std::size_t next = index + 1;
    return next == slot_count_ ? 0 : next;
  }
  void* SlotAddress(std::size_t index) noexcept { return slots_[index + kPaddingSlots].bytes; }
  T* Item(std::size_t index) noexcept {
    return std::launder(reinterpret_cast<T*>(SlotAddress(index)));
  }

  const std::size_t capacity_;
  const std::size_t slot_count_;
  std::unique_ptr<Slot[]> slots_;

  // Producer's line: its index and its last view of the consumer's.
  alignas(kCacheLineBytes) std::atomic<std::size_t> write_index_{0};
  std::size_t read_index_cache_ = 0;

  // Consumer's line: its index and its last view of the producer's.
  alignas(kCacheLineBytes) std::atomic<std::size_t> read_index_{0};
  std::size_t write_index_cache_ = 0;
  // The class is aligned to a cache line, so its size rounds up to whole lines and whatever
  // follows it in memory cannot share the consumer's line.
};

}  // namespace sphere
