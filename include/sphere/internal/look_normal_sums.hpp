#pragma once
// The normal equations of the first look's Gauss-Newton match (the engine's FirstLookMatch):
// per sample, the lower triangle of j j^T and j * residual added to running sums, for the
// five parameters (centre x, y, ln scale, gain, offset).
//
// Why a type of its own: with the 15 + 5 sums in two arrays the compiler kept them on the
// stack and loaded and stored each of them per sample (~100 instructions a sample, 78 M of the
// tracking thread's 1919 M on the athlete sample, callgrind). Two sums a register in SSE2
// (every x86-64 CPU has it) keeps them in registers. Each sum is still its own products added
// in sample order, so the sums are bit for bit those of the scalar loop (LookNormalSumsScalar,
// which other CPUs use and the test compares against).

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace sphere::internal {

constexpr int kLookParameters = 5;

// The reference: each sum one at a time.
class LookNormalSumsScalar {
 public:
  // lower(r, c) += j[r] j[c] for c <= r; rhs(r) -= j[r] residual.
  void Add(const double j[kLookParameters], double residual) {
    for (int r = 0; r < kLookParameters; ++r) {
      for (int c = 0; c <= r; ++c) lower_[r][c] += j[r] * j[c];
      rhs_[r] -= j[r] * residual;
    }
  }
  // The lower triangle (c <= r) of `lower` and all of `rhs`.
  void Get(double lower[kLookParameters][kLookParameters], double rhs[kLookParameters]) const {
    for (int r = 0; r < kLookParameters; ++r) {
      for (int c = 0; c <= r; ++c) lower[r][c] = lower_[r][c];
      rhs[r] = rhs_[r];
    }
  }

 private:
  double lower_[kLookParameters][kLookParameters] = {};
  double rhs_[kLookParameters] = {};
};

#if defined(__SSE2__)
// Two sums a register: row r's columns (0, 1) and (2, 3), column 4 alone; the rhs as (0, 1),
// (2, 3) and 4. Lanes past the triangle (lower(0, 1), lower(2, 3)) are summed, never read.
class LookNormalSumsSse2 {
 public:
  void Add(const double j[kLookParameters], double residual) {
    const __m128d j01 = _mm_loadu_pd(j), j23 = _mm_loadu_pd(j + 2);
    const __m128d j0 = _mm_set1_pd(j[0]), j1 = _mm_set1_pd(j[1]), j2 = _mm_set1_pd(j[2]);
    const __m128d j3 = _mm_set1_pd(j[3]), j4 = _mm_set1_pd(j[4]);
    const __m128d res = _mm_set1_pd(residual);
    row0_01_ = _mm_add_pd(row0_01_, _mm_mul_pd(j0, j01));
    row1_01_ = _mm_add_pd(row1_01_, _mm_mul_pd(j1, j01));
    row2_01_ = _mm_add_pd(row2_01_, _mm_mul_pd(j2, j01));
    row2_23_ = _mm_add_pd(row2_23_, _mm_mul_pd(j2, j23));
    row3_01_ = _mm_add_pd(row3_01_, _mm_mul_pd(j3, j01));
    row3_23_ = _mm_add_pd(row3_23_, _mm_mul_pd(j3, j23));
    row4_01_ = _mm_add_pd(row4_01_, _mm_mul_pd(j4, j01));
    row4_23_ = _mm_add_pd(row4_23_, _mm_mul_pd(j4, j23));
    row4_4_ += j[4] * j[4];
    rhs_01_ = _mm_sub_pd(rhs_01_, _mm_mul_pd(j01, res));
    rhs_23_ = _mm_sub_pd(rhs_23_, _mm_mul_pd(j23, res));
    rhs_4_ -= j[4] * residual;
  }
  void Get(double lower[kLookParameters][kLookParameters], double rhs[kLookParameters]) const {
    double pair[2];
    auto take = [&pair](__m128d sums, double* first, double* second) {
      _mm_storeu_pd(pair, sums);
      *first = pair[0];
      if (second != nullptr) *second = pair[1];
    };
    take(row0_01_, &lower[0][0], nullptr);
    take(row1_01_, &lower[1][0], &lower[1][1]);
    take(row2_01_, &lower[2][0], &lower[2][1]);
    take(row2_23_, &lower[2][2], nullptr);
    take(row3_01_, &lower[3][0], &lower[3][1]);
    take(row3_23_, &lower[3][2], &lower[3][3]);
    take(row4_01_, &lower[4][0], &lower[4][1]);
    take(row4_23_, &lower[4][2], &lower[4][3]);
    lower[4][4] = row4_4_;
    take(rhs_01_, &rhs[0], &rhs[1]);
    take(rhs_23_, &rhs[2], &rhs[3]);
    rhs[4] = rhs_4_;
  }

 private:
  __m128d row0_01_ = _mm_setzero_pd(), row1_01_ = _mm_setzero_pd(), row2_01_ = _mm_setzero_pd();
  __m128d row2_23_ = _mm_setzero_pd(), row3_01_ = _mm_setzero_pd(), row3_23_ = _mm_setzero_pd();
  __m128d row4_01_ = _mm_setzero_pd(), row4_23_ = _mm_setzero_pd();
  __m128d rhs_01_ = _mm_setzero_pd(), rhs_23_ = _mm_setzero_pd();
  double row4_4_ = 0.0, rhs_4_ = 0.0;
};
using LookNormalSums = LookNormalSumsSse2;
#else
using LookNormalSums = LookNormalSumsScalar;
#endif

}  // namespace sphere::internal
