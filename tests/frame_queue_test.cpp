#include "sphere/frame_queue.hpp"

#include <atomic>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <type_traits>
#include <vector>

#include <gtest/gtest.h>

namespace sphere {
namespace {

// Counts every construction and destruction, so the queue can be shown to destroy exactly what
// it constructs: no leak, no double destruction.
struct Counted {
  static std::atomic<int> constructed;
  static std::atomic<int> destroyed;
  static int Live() { return constructed.load() - destroyed.load(); }
  static void Reset() {
    constructed = 0;
    destroyed = 0;
  }

  explicit Counted(std::int64_t v = 0) : value(v) { ++constructed; }
  Counted(const Counted& other) : value(other.value) { ++constructed; }
  Counted(Counted&& other) noexcept : value(other.value) { ++constructed; }
  Counted& operator=(const Counted&) = default;
  Counted& operator=(Counted&&) = default;
  ~Counted() {
    // A second destruction of the same object would find the poison written by the first.
    EXPECT_NE(value, kDestroyedValue) << "destroyed twice";
    value = kDestroyedValue;
    ++destroyed;
  }

  static constexpr std::int64_t kDestroyedValue = -0x5eadbeef;
  std::int64_t value;
};
std::atomic<int> Counted::constructed{0};
std::atomic<int> Counted::destroyed{0};

class SpscQueueTest : public ::testing::Test {
 protected:
  void SetUp() override { Counted::Reset(); }
  void TearDown() override { EXPECT_EQ(Counted::Live(), 0) << "objects leaked or over-destroyed"; }
};

static_assert(!std::is_copy_constructible_v<SpscQueue<int>>, "the queue must not be copyable");
static_assert(!std::is_copy_assignable_v<SpscQueue<int>>, "the queue must not be copyable");
static_assert(alignof(SpscQueue<int>) >= kCacheLineBytes,
              "indices are kept on separate cache lines");

TEST_F(SpscQueueTest, RejectsZeroCapacity) {
  EXPECT_THROW(SpscQueue<int>(0), std::invalid_argument);
}

TEST_F(SpscQueueTest, ReportsEmptyAndFull) {
  constexpr std::size_t kCapacity = 3;
  SpscQueue<Counted> queue(kCapacity);
  EXPECT_EQ(queue.Capacity(), kCapacity);
  EXPECT_TRUE(queue.EmptyApprox());
  EXPECT_EQ(queue.Front(), nullptr);
  for (std::size_t i = 0; i < kCapacity; ++i) {
    ASSERT_TRUE(queue.TryEmplace(static_cast<std::int64_t>(i)));
  }
  EXPECT_EQ(queue.SizeApprox(), kCapacity);
  const int constructed_before = Counted::constructed.load();
  EXPECT_FALSE(queue.TryEmplace(99));
  EXPECT_FALSE(queue.TryPush(Counted(98)));
  // The rejected emplace constructed nothing; the rejected push only its own temporary.
  EXPECT_EQ(Counted::constructed.load(), constructed_before + 1);
  for (std::size_t i = 0; i < kCapacity; ++i) {
    ASSERT_NE(queue.Front(), nullptr);
    EXPECT_EQ(queue.Front()->value, static_cast<std::int64_t>(i));
    queue.Pop();
  }
  EXPECT_EQ(queue.Front(), nullptr);
  EXPECT_TRUE(queue.EmptyApprox());
}

TEST_F(SpscQueueTest, CapacityOneAlternates) {
  SpscQueue<Counted> queue(1);
  for (int i = 0; i < 10; ++i) {
    ASSERT_TRUE(queue.TryEmplace(i));
    ASSERT_FALSE(queue.TryEmplace(i));
    ASSERT_EQ(queue.Front()->value, i);
    queue.Pop();
    ASSERT_EQ(queue.Front(), nullptr);
  }
}

TEST_F(SpscQueueTest, WrapsAroundInOrder) {
  constexpr std::size_t kCapacity = 5;
  constexpr int kRounds = 1000;
  SpscQueue<Counted> queue(kCapacity);
  std::int64_t next_in = 0;
  std::int64_t next_out = 0;
  for (int round = 0; round < kRounds; ++round) {
    // Fill levels that vary from round to round walk the indices across the ring's end.
    const int pushes = 1 + round % static_cast<int>(kCapacity);
    for (int i = 0; i < pushes; ++i) {
      if (queue.TryEmplace(next_in)) ++next_in;
    }
    const int pops = 1 + (round * 7) % static_cast<int>(kCapacity);
    for (int i = 0; i < pops && queue.Front() != nullptr; ++i) {
      ASSERT_EQ(queue.Front()->value, next_out);
      queue.Pop();
      ++next_out;
    }
    ASSERT_LE(queue.SizeApprox(), kCapacity);
    ASSERT_EQ(static_cast<std::int64_t>(queue.SizeApprox()), next_in - next_out);
  }
  EXPECT_GT(next_in, static_cast<std::int64_t>(10 * kCapacity)) << "the ring did wrap";
}

TEST_F(SpscQueueTest, DestructorDestroysWhatIsLeft) {
  {
    SpscQueue<Counted> queue(8);
    for (int i = 0; i < 5; ++i) ASSERT_TRUE(queue.TryEmplace(i));
    queue.Pop();
    EXPECT_EQ(Counted::Live(), 4);
  }
  EXPECT_EQ(Counted::Live(), 0);
}

TEST_F(SpscQueueTest, CopiesAndMovesAreEachOneConstruction) {
  SpscQueue<Counted> queue(4);
  Counted item(7);
  const int before = Counted::constructed.load();
  ASSERT_TRUE(queue.TryPush(item));
  ASSERT_TRUE(queue.TryPush(std::move(item)));
  ASSERT_TRUE(queue.TryEmplace(8));
  EXPECT_EQ(Counted::constructed.load(), before + 3);
}

TEST_F(SpscQueueTest, FailedMovePushLeavesTheValue) {
  SpscQueue<std::unique_ptr<int>> queue(1);
  ASSERT_TRUE(queue.TryPush(std::make_unique<int>(1)));
  auto second = std::make_unique<int>(2);
  EXPECT_FALSE(queue.TryPush(std::move(second)));
  ASSERT_NE(second, nullptr);  // NOLINT(bugprone-use-after-move): the failed push must not move
  EXPECT_EQ(*second, 2);
}

TEST_F(SpscQueueTest, OverflowPolicySpellingRoundTrips) {
  for (OverflowPolicy policy : {OverflowPolicy::kBlock, OverflowPolicy::kDropAndCount}) {
    EXPECT_EQ(OverflowPolicyFromString(ToString(policy)), policy);
  }
  EXPECT_EQ(OverflowPolicyFromString("Block"), std::nullopt);
  EXPECT_EQ(OverflowPolicyFromString(""), std::nullopt);
}

// Two threads, a million items, every one seen once and in order. Under ThreadSanitizer this is
// the test that shows the acquire/release pairs are sufficient.
void RunStress(std::size_t capacity, std::int64_t item_count) {
  SpscQueue<Counted> queue(capacity);
  std::thread producer([&] {
    for (std::int64_t i = 0; i < item_count;) {
      if (queue.TryEmplace(i)) {
        ++i;
      } else {
        std::this_thread::yield();
      }
    }
  });
  std::int64_t expected = 0;
  std::int64_t out_of_order = 0;
  while (expected < item_count) {
    Counted* front = queue.Front();
    if (front == nullptr) {
      std::this_thread::yield();
      continue;
    }
    if (front->value != expected) ++out_of_order;
    queue.Pop();
    ++expected;
  }
  producer.join();
  EXPECT_EQ(out_of_order, 0);
  EXPECT_EQ(queue.Front(), nullptr);
}

TEST_F(SpscQueueTest, TwoThreadStressMillionItemsInOrder) {
  constexpr std::int64_t kItems = 1000000;
  RunStress(1024, kItems);
}

TEST_F(SpscQueueTest, TwoThreadStressTinyQueue) {
  // Capacity 1 makes every item hit the full and the empty paths on both sides.
  constexpr std::int64_t kItems = 100000;
  RunStress(1, kItems);
}

TEST_F(SpscQueueTest, TwoThreadStressWithHeapOwningItems) {
  constexpr std::int64_t kItems = 200000;
  SpscQueue<std::string> queue(64);
  std::thread producer([&] {
    for (std::int64_t i = 0; i < kItems;) {
      // Long enough to live on the heap, so a race on the slot would show under the sanitizers.
      if (queue.TryPush("item number " + std::to_string(i) + " with a tail past SSO")) {
        ++i;
      } else {
        std::this_thread::yield();
      }
    }
  });
  std::int64_t mismatches = 0;
  for (std::int64_t expected = 0; expected < kItems;) {
    std::string* front = queue.Front();
    if (front == nullptr) {
      std::this_thread::yield();
      continue;
    }
    if (*front != "item number " + std::to_string(expected) + " with a tail past SSO") {
      ++mismatches;
    }
    queue.Pop();
    ++expected;
  }
  producer.join();
  EXPECT_EQ(mismatches, 0);
}

}  // namespace
}  // namespace sphere
