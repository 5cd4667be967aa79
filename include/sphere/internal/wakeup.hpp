// How the streaming tracker's threads sleep and wake each other without the notifying side
// taking a lock when nobody sleeps.
#pragma once

#include <atomic>
#include <condition_variable>
#include <mutex>

namespace sphere::internal {

// Lets one thread sleep until a condition that another thread makes true, without the other
// thread taking a lock unless someone sleeps (an "eventcount"). The waiter announces itself,
// then re-checks the condition; the notifier makes the condition true, then looks for a waiter.
// Both look at waiting_ with read-modify-writes, which always read the latest value: if the
// notifier's sees no waiter, the waiter's later one synchronizes with it and so sees the
// condition. No wake-up is lost, and no fences are needed (ThreadSanitizer understands this).
class Wakeup {
 public:
  // The waiting thread (one at a time). Returns once ready() is true.
  template <typename Ready>
  void Wait(Ready ready) {
    if (ready()) return;
    std::unique_lock<std::mutex> lock(mutex_);
    waiting_.exchange(1, std::memory_order_acq_rel);
    while (!ready()) condition_.wait(lock);
    waiting_.store(0, std::memory_order_relaxed);
  }

  // Any thread, after making the condition true. An uncontended atomic when nobody waits.
  void Notify() {
    if (waiting_.fetch_or(0, std::memory_order_acq_rel) == 0) return;
    // The waiter holds the mutex from announcing itself until it sleeps, so taking it here
    // means the notification cannot fall between its last check and its sleep.
    std::lock_guard<std::mutex> lock(mutex_);
    condition_.notify_one();
  }

 private:
  std::mutex mutex_;
  std::condition_variable condition_;
  std::atomic<unsigned> waiting_{0};
};

}  // namespace sphere::internal
