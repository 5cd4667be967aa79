#include "sphere/internal/segment_sampler.hpp"

#include <cstring>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
#include <immintrin.h>
#define SPHERE_HAVE_AVX2_PATH 1
#endif

namespace sphere::internal {

namespace {
// One bilinear sample at (x, y), inside [0, cols - 1) x [0, rows - 1) of the image at `base`.
inline double BilinearInside(const std::uint8_t* base, std::size_t stride, double x, double y) {
  const int xi = static_cast<int>(x), yi = static_cast<int>(y);
  const double fx = x - xi, fy = y - yi;
  const std::uint8_t* p = base + static_cast<std::size_t>(yi) * stride + xi;
  const double top = p[0] + fx * (p[1] - p[0]);
  const double bottom = p[stride] + fx * (p[stride + 1] - p[stride]);
  return top + fy * (bottom - top);
}

#if defined(SPHERE_HAVE_AVX2_PATH)
// Whether this CPU runs AVX2, asked once (SampleSegmentInside picks its four-lane loop by it).
const bool kCpuHasAvx2 = [] {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") != 0;
}();

// SampleSegmentInside's samples four at a time, while at least four remain: the same IEEE
// operations on the same operands as BilinearInside (AVX2 without FMA, so nothing is fused),
// the position moved by one addition per sample in order. Returns how many samples it wrote
// and leaves the position of the next one in *x, *y. Why: the two-lane loop spent ~40
// instructions a pair (20 % of the tracking thread's), half of them converting positions and
// pixels, which four lanes share, most of the rest loading pixels one by one. Offsets are
// 32-bit products: the caller checks the image fits (stride and rows below 32768).
__attribute__((target("avx2"))) int SampleSegmentInsideAvx2(const std::uint8_t* base,
                                                            std::size_t stride, double* x,
                                                            double* y, double sx, double sy,
                                                            int count, double* out) {
  __m128d position = _mm_set_pd(*y, *x);
  const __m128d move = _mm_set_pd(sy, sx);
  const __m128i row_stride = _mm_set1_epi32(static_cast<int>(stride));
  // Bytes p00 p01 p10 p11 of samples 0..3 regrouped into p00 of 0..3, p01 of 0..3, ...
  const __m128i by_corner = _mm_setr_epi8(0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15);
  // Each sample's four pixels in two 4-byte reads: its top pair and the two bytes after it,
  // and its bottom pair and the two bytes before it. Both stay inside the image's bytes: a
  // sample lies in [0, cols - 1) x [0, rows - 1), so the bytes after a top pair are at worst
  // the next row's first two, and those before a bottom pair the row above's last two.
  const auto* top_base = reinterpret_cast<const int*>(base);
  const auto* bottom_base = reinterpret_cast<const int*>(base + stride - 2);
  int k = 0;
  for (; k + 3 < count; k += 4) {
    const __m128d at0 = position;
    const __m128d at1 = _mm_add_pd(at0, move);
    const __m128d at2 = _mm_add_pd(at1, move);
    const __m128d at3 = _mm_add_pd(at2, move);
    position = _mm_add_pd(at3, move);
    const __m256d px = _mm256_set_m128d(_mm_unpacklo_pd(at2, at3), _mm_unpacklo_pd(at0, at1));
    const __m256d py = _mm256_set_m128d(_mm_unpackhi_pd(at2, at3), _mm_unpackhi_pd(at0, at1));
    const __m128i ix = _mm256_cvttpd_epi32(px), iy = _mm256_cvttpd_epi32(py);
    const __m256d fx = _mm256_sub_pd(px, _mm256_cvtepi32_pd(ix));
    const __m256d fy = _mm256_sub_pd(py, _mm256_cvtepi32_pd(iy));
    const __m128i offsets = _mm_add_epi32(ix, _mm_mullo_epi32(iy, row_stride));
    // Per sample: p00 p01 from the top read, p10 p11 from the bottom one.
    const __m128i bytes = _mm_blend_epi16(_mm_i32gather_epi32(top_base, offsets, 1),
                                          _mm_i32gather_epi32(bottom_base, offsets, 1), 0xAA);
    const __m128i grouped = _mm_shuffle_epi8(bytes, by_corner);
    const __m256d p00 = _mm256_cvtepi32_pd(_mm_cvtepu8_epi32(grouped));
    const __m256d p01 = _mm256_cvtepi32_pd(_mm_cvtepu8_epi32(_mm_srli_si128(grouped, 4)));
    const __m256d p10 = _mm256_cvtepi32_pd(_mm_cvtepu8_epi32(_mm_srli_si128(grouped, 8)));
    const __m256d p11 = _mm256_cvtepi32_pd(_mm_cvtepu8_epi32(_mm_srli_si128(grouped, 12)));
    const __m256d top = _mm256_add_pd(p00, _mm256_mul_pd(fx, _mm256_sub_pd(p01, p00)));
    const __m256d bottom = _mm256_add_pd(p10, _mm256_mul_pd(fx, _mm256_sub_pd(p11, p10)));
    _mm256_storeu_pd(out + k, _mm256_add_pd(top, _mm256_mul_pd(fy, _mm256_sub_pd(bottom, top))));
  }
  *x = _mm_cvtsd_f64(position);
  *y = _mm_cvtsd_f64(_mm_unpackhi_pd(position, position));
  return k;
}
#endif
}  // namespace

// With SSE2, two samples per step in the same IEEE operations on the same operands as
// BilinearInside (the pixel differences, integers, are exact as doubles; baseline x86-64 has no
// FMA to fuse them), so the profile is bit-identical. Why: the scalar loop was 42 instructions a
// sample, a quarter of the tracking thread's, most of them conversions of each pixel and
// coordinate between int and double, which two lanes share. Offsets are computed with 16-bit
// multiplies: only for images and strides below 32768 (else the scalar loop).

void SampleSegmentInside(const std::uint8_t* base, std::size_t stride, int cols, int rows,
                         double x0, double y0, double sx, double sy, int count, double* out,
                         SegmentLanes lanes) {
  double x = x0, y = y0;
  int k = 0;
#if defined(__SSE2__)
  constexpr int kMaxPacked = 32767;
  if (lanes != SegmentLanes::kOne && stride <= kMaxPacked && cols <= kMaxPacked &&
      rows <= kMaxPacked) {
#if defined(SPHERE_HAVE_AVX2_PATH)
    if (lanes == SegmentLanes::kWidest && kCpuHasAvx2)
      k = SampleSegmentInsideAvx2(base, stride, &x, &y, sx, sy, count, out);
#endif
    const __m128i zero = _mm_setzero_si128();
    const __m128i row_weights =
        _mm_set_epi16(static_cast<short>(stride), 1, static_cast<short>(stride), 1,
                      static_cast<short>(stride), 1, static_cast<short>(stride), 1);
    auto load16 = [](const std::uint8_t* p) {
      std::uint16_t v;
      std::memcpy(&v, p, sizeof(v));
      return static_cast<int>(v);
    };
    // The position (x, y) in one register: each lane moves by one addition, as x and y do.
    __m128d position = _mm_set_pd(y, x);
    const __m128d move = _mm_set_pd(sy, sx);
    for (; k + 1 < count; k += 2) {
      const __m128d at_a = position;
      const __m128d at_b = _mm_add_pd(at_a, move);
      position = _mm_add_pd(at_b, move);
      const __m128d px = _mm_unpacklo_pd(at_a, at_b), py = _mm_unpackhi_pd(at_a, at_b);
      const __m128i ix = _mm_cvttpd_epi32(px), iy = _mm_cvttpd_epi32(py);
      const __m128d fx = _mm_sub_pd(px, _mm_cvtepi32_pd(ix));
      const __m128d fy = _mm_sub_pd(py, _mm_cvtepi32_pd(iy));
      // xi + yi * stride of both samples.
      const __m128i xy16 = _mm_packs_epi32(_mm_unpacklo_epi32(ix, iy), zero);
      const __m128i offsets = _mm_madd_epi16(xy16, row_weights);
      const std::uint8_t* pa = base + _mm_cvtsi128_si32(offsets);
      const std::uint8_t* pb = base + _mm_cvtsi128_si32(_mm_shuffle_epi32(offsets, 1));
      // Bytes p00 p01 p10 p11 of a, then of b; interleaved into p00 a b, p01 a b, p10 .., p11 ..
      __m128i bytes = _mm_cvtsi32_si128(load16(pa) | (load16(pa + stride) << 16));
      bytes = _mm_insert_epi16(bytes, load16(pb), 2);
      bytes = _mm_insert_epi16(bytes, load16(pb + stride), 3);
      const __m128i pairs =
          _mm_unpacklo_epi8(_mm_unpacklo_epi8(bytes, _mm_srli_si128(bytes, 4)), zero);
      const __m128i top32 = _mm_unpacklo_epi16(pairs, zero);     // p00 a, b; p01 a, b
      const __m128i bottom32 = _mm_unpackhi_epi16(pairs, zero);  // p10 a, b; p11 a, b
      const __m128d p00 = _mm_cvtepi32_pd(top32);
      const __m128d p01 = _mm_cvtepi32_pd(_mm_shuffle_epi32(top32, _MM_SHUFFLE(3, 2, 3, 2)));
      const __m128d p10 = _mm_cvtepi32_pd(bottom32);
      const __m128d p11 = _mm_cvtepi32_pd(_mm_shuffle_epi32(bottom32, _MM_SHUFFLE(3, 2, 3, 2)));
      const __m128d top = _mm_add_pd(p00, _mm_mul_pd(fx, _mm_sub_pd(p01, p00)));
      const __m128d bottom = _mm_add_pd(p10, _mm_mul_pd(fx, _mm_sub_pd(p11, p10)));
      _mm_storeu_pd(out + k, _mm_add_pd(top, _mm_mul_pd(fy, _mm_sub_pd(bottom, top))));
    }
    x = _mm_cvtsd_f64(position);
    y = _mm_cvtsd_f64(_mm_unpackhi_pd(position, position));
  }
#endif
  (void)cols;
  (void)rows;
  (void)lanes;
  for (; k < count; ++k, x += sx, y += sy) out[k] = BilinearInside(base, stride, x, y);
}

bool SegmentSamplerHasFourLanes() {
#if defined(SPHERE_HAVE_AVX2_PATH)
  return kCpuHasAvx2;
#else
  return false;
#endif
}

}  // namespace sphere::internal
