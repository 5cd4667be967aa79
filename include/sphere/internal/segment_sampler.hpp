// Bilinear samples of an 8-bit gray image along a straight segment (the refiner's rays).
#pragma once

#include <cstddef>
#include <cstdint>

namespace sphere::internal {

// How many samples SampleSegmentInside computes per step. Every choice gives the same bits
// (the same IEEE operations on the same operands); kOne and kTwo exist for the tests that
// check it.
enum class SegmentLanes {
  kOne,     // scalar
  kTwo,     // SSE2 (scalar without it)
  kWidest,  // four with AVX2 when this CPU runs it, else kTwo
};

// out[k] = the bilinear sample at (x0, y0) moved k times by (sx, sy), each move one addition as
// in a scalar loop, for k < count; every sample must lie inside [0, cols - 1) x [0, rows - 1)
// of the image at `base` (row stride `stride` bytes).
void SampleSegmentInside(const std::uint8_t* base, std::size_t stride, int cols, int rows,
                         double x0, double y0, double sx, double sy, int count, double* out,
                         SegmentLanes lanes = SegmentLanes::kWidest);

// Whether kWidest runs four lanes on this CPU.
bool SegmentSamplerHasFourLanes();

}  // namespace sphere::internal
