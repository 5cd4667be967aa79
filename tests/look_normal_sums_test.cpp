// The first look's normal-equation sums: the SSE2 pairs give the scalar loop's bits.
#include "sphere/internal/look_normal_sums.hpp"

#include <cstring>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

namespace sphere {
namespace {

using internal::kLookParameters;

#if defined(__SSE2__)
// Random Jacobian rows and residuals of the magnitudes FirstLookMatch sees (gains ~1, gradients
// up to ~100 gray levels a px, the last entry -1 as there), plus a few of very different
// magnitude (where a reordered or fused sum would round differently). Bit-for-bit equality,
// not a tolerance: the engine's output must not depend on the CPU.
TEST(LookNormalSumsTest, Sse2SumsEqualTheScalarLoopsBitForBit) {
  constexpr int kSamples = 2000;  // more than any look has samples
  cv::RNG rng(20261214);
  internal::LookNormalSumsScalar scalar;
  internal::LookNormalSumsSse2 pairs;
  for (int i = 0; i < kSamples; ++i) {
    const double magnitude = i % 97 == 0 ? 1e6 : (i % 89 == 0 ? 1e-6 : 100.0);
    double j[kLookParameters];
    for (int k = 0; k < kLookParameters - 1; ++k) j[k] = rng.uniform(-magnitude, magnitude);
    j[kLookParameters - 1] = -1.0;
    const double residual = rng.uniform(-50.0, 50.0);
    scalar.Add(j, residual);
    pairs.Add(j, residual);
  }
  double lower_a[kLookParameters][kLookParameters] = {}, rhs_a[kLookParameters] = {};
  double lower_b[kLookParameters][kLookParameters] = {}, rhs_b[kLookParameters] = {};
  scalar.Get(lower_a, rhs_a);
  pairs.Get(lower_b, rhs_b);
  for (int r = 0; r < kLookParameters; ++r) {
    for (int c = 0; c <= r; ++c) {
      EXPECT_EQ(std::memcmp(&lower_a[r][c], &lower_b[r][c], sizeof(double)), 0)
          << "lower(" << r << ", " << c << "): " << lower_a[r][c] << " vs " << lower_b[r][c];
    }
    EXPECT_EQ(std::memcmp(&rhs_a[r], &rhs_b[r], sizeof(double)), 0)
        << "rhs(" << r << "): " << rhs_a[r] << " vs " << rhs_b[r];
  }
}
#endif

}  // namespace
}  // namespace sphere
