// Fixed-memory latency quantiles for the streaming tracker's statistics.
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>

namespace sphere::internal {

// Push-to-result latencies in fixed 10 us bins up to 100 ms (the last bin takes the rest), so
// recording never allocates. One writer (the tracking thread), readers anywhere.
class LatencyHistogram {
 public:
  static constexpr double kBinMs = 0.01;
  static constexpr std::size_t kBinCount = 10000;

  // Tracking thread only.
  void Record(double latency_ms) {
    const double bin = std::max(0.0, latency_ms) / kBinMs;
    const std::size_t index =
        bin >= static_cast<double>(kBinCount - 1) ? kBinCount - 1 : static_cast<std::size_t>(bin);
    bins_[index].fetch_add(1, std::memory_order_relaxed);
    count_.fetch_add(1, std::memory_order_relaxed);
    // One writer, so a load and a store make a correct running maximum.
    if (latency_ms > max_ms_.load(std::memory_order_relaxed)) {
      max_ms_.store(latency_ms, std::memory_order_relaxed);
    }
  }

  // Any thread. ms, the centre of the bin in which the `fraction` (0..1) quantile lies; the
  // largest sample when that is past 100 ms; 0 with no samples.
  double Quantile(double fraction) const {
    const std::uint64_t count = count_.load(std::memory_order_relaxed);
    if (count == 0) return 0.0;
    // The smallest bin whose cumulative count reaches ceil(fraction * count) samples.
    const auto needed = static_cast<std::uint64_t>(
        std::max(1.0, std::ceil(std::clamp(fraction, 0.0, 1.0) * static_cast<double>(count))));
    std::uint64_t cumulative = 0;
    for (std::size_t i = 0; i + 1 < kBinCount; ++i) {
      cumulative += bins_[i].load(std::memory_order_relaxed);
      if (cumulative >= needed) return (static_cast<double>(i) + 0.5) * kBinMs;
    }
    // Past the last bounded bin: the largest sample is the honest (upper) answer.
    return MaxMs();
  }

  // Any thread. ms, the largest sample.
  double MaxMs() const { return max_ms_.load(std::memory_order_relaxed); }

 private:
  std::array<std::atomic<std::uint32_t>, kBinCount> bins_{};
  std::atomic<std::uint64_t> count_{0};
  std::atomic<double> max_ms_{0.0};
};

}  // namespace sphere::internal
