#include "sphere/gradient_circle_finder.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "sphere/internal/detector_checks.hpp"
#include "sphere/internal/scratch_mat.hpp"

namespace sphere {

using internal::AssignScratch;
using internal::ReserveScratch;
using internal::ResizeScratch;
using internal::ThrowOption;

void GradientCircleFinder::Options::Validate() const {
  const std::string p = "GradientCircleFinder::Options.";
  auto name = [&](const char* f) { return p + f; };
  if (!(dp >= 1 && dp <= 4)) ThrowOption(name("dp").c_str(), dp, "must be in 1..4");
  if (!(min_dist_px > 0)) ThrowOption(name("min_dist_px").c_str(), min_dist_px, "must be > 0");
  if (!(canny_threshold >= 1 && canny_threshold <= 1000)) {
    ThrowOption(name("canny_threshold").c_str(), canny_threshold, "must be in 1..1000");
  }
  if (!(accumulator_threshold >= 1 && accumulator_threshold <= 1000)) {
    ThrowOption(name("accumulator_threshold").c_str(), accumulator_threshold, "must be in 1..1000");
  }
  if (!(min_radius_px > 0))
    ThrowOption(name("min_radius_px").c_str(), min_radius_px, "must be > 0");
  if (!(max_radius_px >= min_radius_px && max_radius_px <= 1000)) {
    ThrowOption(name("max_radius_px").c_str(), max_radius_px,
                "must be >= min_radius_px and <= 1000");
  }
  if (!(blur_sigma_px >= 0 && blur_sigma_px <= 10)) {
    ThrowOption(name("blur_sigma_px").c_str(), blur_sigma_px, "must be in 0..10");
  }
  if (downscale < 1 || downscale > 8) {
    ThrowOption(name("downscale").c_str(), downscale, "must be in 1..8");
  }
  if (max_circles < 1 || max_circles > 10000) {
    ThrowOption(name("max_circles").c_str(), max_circles, "must be in 1..10000");
  }
}

namespace {

constexpr int kKernelFractionBits = 8;
// Radial histogram bins per accumulator cell: the radius is resolved finer than the centre.
constexpr int kBinsPerCell = 10;
// Vote rays step in fixed point with this many fraction bits.
constexpr int kRayFractionBits = 10;

const GradientCircleFinder::Options& Validated(const GradientCircleFinder::Options& o) {
  o.Validate();
  return o;
}

// Gaussian taps of the given sigma in fixed point summing to exactly 1 << kKernelFractionBits,
// so that the blur of a flat image is that image. Each tap is rounded with the rounding error
// of the outer taps carried inward (error diffusion) and the centre takes the remainder: plain
// rounding of every tap would leave the sum off by a few units.
std::vector<std::int32_t> FixedPointGaussian(double sigma_px) {
  // 3 sigma each side, as OpenCV sizes 8-bit Gaussian kernels.
  const int size = static_cast<int>(std::lround(sigma_px * 3 * 2 + 1)) | 1;
  const int half = size / 2;
  std::vector<double> taps(static_cast<std::size_t>(size));
  double sum = 0.0;
  for (int i = 0; i < size; ++i) {
    const double x = i - half;
    taps[i] = std::exp(-0.5 * x * x / (sigma_px * sigma_px));
    sum += taps[i];
  }
  const double one = 1 << kKernelFractionBits;
  std::vector<std::int32_t> kernel(static_cast<std::size_t>(size));
  double carried = 0.0;
  std::int32_t sides = 0;
  for (int i = 0; i < half; ++i) {
    const double wanted = taps[i] / sum * one + carried;
    const auto rounded = static_cast<std::int32_t>(std::lround(wanted));
    carried = wanted - rounded;
    kernel[i] = kernel[size - 1 - i] = rounded;
    sides += 2 * rounded;
  }
  kernel[half] = static_cast<std::int32_t>(one) - sides;
  return kernel;
}

}  // namespace

GradientCircleFinder::GradientCircleFinder(const Options& options) : options_(Validated(options)) {
  if (options_.blur_sigma_px > 0) {
    // The blur acts on the downscaled image, where the same physical blur is s times narrower.
    kernel_ = FixedPointGaussian(std::max(0.3, options_.blur_sigma_px / options_.downscale));
  }
}

void GradientCircleFinder::Downscale(const cv::Mat& gray) {
  // Box average over s x s blocks (what INTER_AREA does for an integer factor): each small
  // pixel integrates the light of the pixels it replaces, so thin rims are kept, not aliased.
  const int s = options_.downscale;
  width_ = std::max(1, gray.cols / s);
  height_ = std::max(1, gray.rows / s);
  ResizeScratch(&small_, static_cast<std::size_t>(width_) * height_);
  for (int y = 0; y < height_; ++y) {
    const int y_end = std::min(gray.rows, (y + 1) * s);
    for (int x = 0; x < width_; ++x) {
      const int x_end = std::min(gray.cols, (x + 1) * s);
      int sum = 0, count = 0;
      for (int yy = y * s; yy < y_end; ++yy) {
        const std::uint8_t* row = gray.ptr<std::uint8_t>(yy);
        for (int xx = x * s; xx < x_end; ++xx) sum += row[xx];
        count += x_end - x * s;
      }
      small_[static_cast<std::size_t>(y) * width_ + x] =
          static_cast<std::uint8_t>((sum + count / 2) / count);
    }
  }
  source_ = small_.data();
  source_step_ = static_cast<std::size_t>(width_);
}

void GradientCircleFinder::Blur() {
  // Separable, replicated border; exact integer arithmetic (8 fraction bits per pass), rounded
  // to the nearest gray level once at the end. Each pass adds one tap (or mirrored tap pair)
  // at a time over a whole row (independent sums, which the compiler vectorises), so a row is
  // padded with its replicated border first.
  const int size = static_cast<int>(kernel_.size());
  const int half = size / 2;
  const std::size_t w = static_cast<std::size_t>(width_);
  ResizeScratch(&row_blurred_, w * height_);
  ResizeScratch(&padded_row_, w + 2 * half);
  ResizeScratch(&row_sums_, w);
  std::int32_t* padded = padded_row_.data();
  std::int32_t* sums = row_sums_.data();
  for (int y = 0; y < height_; ++y) {
    const std::uint8_t* in = source_ + y * source_step_;
    for (int x = -half; x < width_ + half; ++x) padded[x + half] = in[std::clamp(x, 0, width_ - 1)];
    // The kernel is symmetric (FixedPointGaussian): the two samples of each mirrored tap pair
    // are added before the one multiplication they share. Integer arithmetic, so the sums are
    // exactly those of one multiplication per tap; why: baseline x86-64 (SSE2) has no 32-bit
    // lane multiply, and the multiplications were most of this loop's instructions.
    {
      const std::int32_t* centre = padded + half;
      const std::int32_t tap = kernel_[half];
      for (std::size_t x = 0; x < w; ++x) sums[x] = tap * centre[x];
    }
    for (int k = 0; k < half; ++k) {
      const std::int32_t tap = kernel_[k];
      const std::int32_t* left = padded + k;
      const std::int32_t* right = padded + (size - 1 - k);
      for (std::size_t x = 0; x < w; ++x) sums[x] += tap * (left[x] + right[x]);
    }
    std::uint16_t* out = row_blurred_.data() + y * w;
    for (std::size_t x = 0; x < w; ++x) out[x] = static_cast<std::uint16_t>(sums[x]);
  }
  ResizeScratch(&blurred_, w * height_);
  constexpr std::int32_t kHalfUnit = 1 << (2 * kKernelFractionBits - 1);
  for (int y = 0; y < height_; ++y) {
    auto row_at = [&](int k) {
      return row_blurred_.data() + std::clamp(y + k - half, 0, height_ - 1) * w;
    };
    {
      const std::uint16_t* centre = row_at(half);
      const std::int32_t tap = kernel_[half];
      for (std::size_t x = 0; x < w; ++x) sums[x] = tap * centre[x];
    }
    for (int k = 0; k < half; ++k) {  // mirrored pairs, as in the row pass
      const std::int32_t tap = kernel_[k];
      const std::uint16_t* above = row_at(k);
      const std::uint16_t* below = row_at(size - 1 - k);
      for (std::size_t x = 0; x < w; ++x) sums[x] += tap * (above[x] + below[x]);
    }
    std::uint8_t* out = blurred_.data() + y * w;
    for (std::size_t x = 0; x < w; ++x) {
      out[x] = static_cast<std::uint8_t>((sums[x] + kHalfUnit) >> (2 * kKernelFractionBits));
    }
  }
  source_ = blurred_.data();
  source_step_ = w;
}

void GradientCircleFinder::Gradient() {
  // 3x3 Sobel, replicated border.
  const std::size_t w = static_cast<std::size_t>(width_);
  ResizeScratch(&dx_, w * height_);
  ResizeScratch(&dy_, w * height_);
  for (int y = 0; y < height_; ++y) {
    const std::uint8_t* up = source_ + std::max(y - 1, 0) * source_step_;
    const std::uint8_t* mid = source_ + y * source_step_;
    const std::uint8_t* down = source_ + std::min(y + 1, height_ - 1) * source_step_;
    std::int16_t* row_dx = dx_.data() + y * w;
    std::int16_t* row_dy = dy_.data() + y * w;
    auto at = [&](int x, int l, int r) {
      row_dx[x] =
          static_cast<std::int16_t>((up[r] - up[l]) + 2 * (mid[r] - mid[l]) + (down[r] - down[l]));
      row_dy[x] =
          static_cast<std::int16_t>((down[l] - up[l]) + 2 * (down[x] - up[x]) + (down[r] - up[r]));
    };
    // The border columns with their replicated neighbours; the interior without the clamps,
    // the same expression on the same pixels, which the compiler vectorises (the clamped
    // loop was scalar: ~1 % of the tracking thread's instructions).
    at(0, 0, std::min(1, width_ - 1));
    for (int x = 1; x < width_ - 1; ++x) at(x, x - 1, x + 1);
    if (width_ > 1) at(width_ - 1, width_ - 2, width_ - 1);
  }
}

void GradientCircleFinder::Edges(int low, int high) {
  // Canny (1986) on the L1 magnitude: a pixel is a candidate where its magnitude exceeds `low`
  // and is a maximum across the edge (the gradient direction quantised to 0, 45, 90 or 135
  // degrees by comparing |dy| with tan 22.5 and tan 67.5 times |dx|, in fixed point); strong
  // candidates (above `high`) are edges, and weak ones become edges where 8-connected to one.
  // edge_state_: 1 no edge, 0 weak candidate, 2 edge; a 1-pixel border of 1s (and magnitude 0)
  // around the image keeps the neighbour reads inside.
  const int stride = width_ + 2;
  const std::size_t cells = static_cast<std::size_t>(stride) * (height_ + 2);
  AssignScratch(&magnitude_, cells, 0);
  AssignScratch(&edge_state_, cells, 1);
  const std::size_t w = static_cast<std::size_t>(width_);
  for (int y = 0; y < height_; ++y) {
    for (int x = 0; x < width_; ++x) {
      magnitude_[(y + 1) * stride + x + 1] = std::abs(dx_[y * w + x]) + std::abs(dy_[y * w + x]);
    }
  }
  constexpr int kShift = 15;
  const auto tan22 = static_cast<std::int32_t>(std::lround(0.41421356237309504 * (1 << kShift)));
  edge_stack_.clear();
  for (int y = 0; y < height_; ++y) {
    for (int x = 0; x < width_; ++x) {
      const int i = (y + 1) * stride + x + 1;
      const std::int32_t m = magnitude_[i];
      if (m <= low) continue;
      const int gx = dx_[y * w + x], gy = dy_[y * w + x];
      const std::int32_t ax = std::abs(gx);
      const std::int32_t ay = std::abs(gy) << kShift;
      const std::int32_t tan22_ax = ax * tan22;
      bool maximum;
      if (ay < tan22_ax) {  // gradient near horizontal: neighbours left and right
        maximum = m > magnitude_[i - 1] && m >= magnitude_[i + 1];
      } else if (ay > tan22_ax + (ax << (kShift + 1))) {  // near vertical (tan 67.5 = tan 22.5 + 2)
        maximum = m > magnitude_[i - stride] && m >= magnitude_[i + stride];
      } else {  // diagonal: along the gradient's own diagonal
        const int s = (gx ^ gy) < 0 ? -1 : 1;
        maximum = m > magnitude_[i - stride - s] && m > magnitude_[i + stride + s];
      }
      if (!maximum) continue;
      if (m > high) {
        edge_state_[i] = 2;
        edge_stack_.push_back(i);
      } else {
        edge_state_[i] = 0;
      }
    }
  }
  const int neighbours[8] = {-stride - 1, -stride,    -stride + 1, -1,
                             1,           stride - 1, stride,      stride + 1};
  while (!edge_stack_.empty()) {
    const int i = edge_stack_.back();
    edge_stack_.pop_back();
    for (int d : neighbours) {
      if (edge_state_[i + d] == 0) {
        edge_state_[i + d] = 2;
        edge_stack_.push_back(i + d);
      }
    }
  }
}

void GradientCircleFinder::Vote(int min_r, int max_r) {
  // Each edge point votes along its gradient line, both ways (a marker may be lighter or
  // darker than its background), one vote per radius step, in fixed point.
  const double inv_dp = 1.0 / options_.dp;
  acc_cols_ = static_cast<int>(std::ceil(width_ * inv_dp));
  acc_rows_ = static_cast<int>(std::ceil(height_ * inv_dp));
  const int acc_stride = acc_cols_ + 2;
  AssignScratch(&votes_, static_cast<std::size_t>(acc_stride) * (acc_rows_ + 2), 0);
  edge_points_.clear();
  const int edge_stride = width_ + 2;
  const std::size_t w = static_cast<std::size_t>(width_);
  const float scale = static_cast<float>(inv_dp * (1 << kRayFractionBits));
  for (int y = 0; y < height_; ++y) {
    for (int x = 0; x < width_; ++x) {
      if (edge_state_[(y + 1) * edge_stride + x + 1] != 2) continue;
      const float gx = dx_[y * w + x], gy = dy_[y * w + x];
      const float magnitude = std::sqrt(gx * gx + gy * gy);
      if (magnitude < 1.0f) continue;
      edge_points_.emplace_back(x, y);
      int step_x = static_cast<int>(std::lrint(gx * scale / magnitude));
      int step_y = static_cast<int>(std::lrint(gy * scale / magnitude));
      const int x0 = static_cast<int>(std::lrint(x * scale));
      const int y0 = static_cast<int>(std::lrint(y * scale));
      for (int direction = 0; direction < 2; ++direction) {
        int ray_x = x0 + min_r * step_x, ray_y = y0 + min_r * step_y;
        for (int r = min_r; r <= max_r; ++r, ray_x += step_x, ray_y += step_y) {
          // Arithmetic shift: floor, so a ray leaving through the top or left is caught too.
          const int cell_x = ray_x >> kRayFractionBits, cell_y = ray_y >> kRayFractionBits;
          if (static_cast<unsigned>(cell_x) >= static_cast<unsigned>(acc_cols_) ||
              static_cast<unsigned>(cell_y) >= static_cast<unsigned>(acc_rows_)) {
            break;
          }
          ++votes_[(cell_y + 1) * acc_stride + cell_x + 1];
        }
        step_x = -step_x;
        step_y = -step_y;
      }
    }
  }
}

void GradientCircleFinder::Centres(int threshold) {
  // Local maxima (ties resolved toward the lower-right neighbour, so a plateau gives one
  // centre), strongest first, ties by position for a deterministic order. The image's first
  // row and column of cells hold no centre: cv::HoughCircles' vote map is offset by a cell,
  // so OpenCV never reports one there, and the engine's results are kept identical to it
  // (such a centre lies on the search window's edge, with most of its rim outside anyway).
  const int acc_stride = acc_cols_ + 2;
  centres_.clear();
  for (int y = 2; y <= acc_rows_; ++y) {
    for (int x = 2; x <= acc_cols_; ++x) {
      const int i = y * acc_stride + x;
      const std::int32_t v = votes_[i];
      if (v > threshold && v > votes_[i - 1] && v >= votes_[i + 1] && v > votes_[i - acc_stride] &&
          v >= votes_[i + acc_stride]) {
        centres_.push_back(i);
      }
    }
  }
  std::sort(centres_.begin(), centres_.end(), [this](std::int32_t a, std::int32_t b) {
    return votes_[a] > votes_[b] || (votes_[a] == votes_[b] && a < b);
  });
}

void GradientCircleFinder::Radii(int min_r, int max_r, int threshold) {
  const float dp = static_cast<float>(options_.dp);
  const int bins =
      std::max(1, static_cast<int>(std::lround((max_r - min_r) / options_.dp * kBinsPerCell)));
  const float min_r2 = static_cast<float>(min_r) * min_r;
  const float max_r2 = static_cast<float>(max_r) * max_r;
  const int acc_stride = acc_cols_ + 2;
  estimated_.clear();
  for (std::int32_t index : centres_) {
    const float cx = (index % acc_stride - 1 + 0.5f) * dp;
    const float cy = (index / acc_stride - 1 + 0.5f) * dp;
    AssignScratch(&bin_counts_, static_cast<std::size_t>(bins), 0);
    for (const cv::Point& p : edge_points_) {
      const float ex = p.x - cx, ey = p.y - cy;
      const float d2 = ex * ex + ey * ey;
      if (d2 < min_r2 || d2 > max_r2) continue;
      const float d = std::sqrt(d2);
      const int bin =
          std::clamp(static_cast<int>(std::lrint((d - min_r) / dp * kBinsPerCell)), 0, bins - 1);
      ++bin_counts_[bin];
    }
    // From the largest radius down, windows one cell wide (kBinsPerCell bins), each opened at
    // the next occupied bin: the window with the most points per unit radius (the largest
    // covered share of its circumference) wins, ties going to the smaller radius. The walk is
    // cv::HoughCircles' own, down to its details (a window's radius is its middle, the bin
    // right below a window is passed over, and the lowest bin opens none), so that the
    // engine's detection parameters, tuned with OpenCV, keep their meaning.
    int best_count = 0;
    float best_r = 0.0f;
    for (int top = bins - 1; top > 0; --top) {
      if (bin_counts_[top] == 0) continue;
      const int bottom = std::max(0, top - kBinsPerCell + 1);
      int count = 0;
      for (int j = top; j >= bottom; --j) count += bin_counts_[j];
      const int below = std::max(top - kBinsPerCell, -1);
      const float r = (top + below) / 2.0f / kBinsPerCell * dp + min_r;
      if (static_cast<float>(count) * best_r >= best_count * r ||
          (best_r <= 0.0f && count >= best_count)) {
        best_count = count;
        best_r = r;
      }
      top = below;  // and one more by the loop
    }
    if (best_count > threshold) estimated_.push_back(Found{Circle{cx, cy, best_r}, best_count});
  }
  std::sort(estimated_.begin(), estimated_.end(), [](const Found& a, const Found& b) {
    if (a.support != b.support) return a.support > b.support;
    if (a.circle.r != b.circle.r) return a.circle.r > b.circle.r;
    if (a.circle.cx != b.circle.cx) return a.circle.cx < b.circle.cx;
    return a.circle.cy < b.circle.cy;
  });
}

void GradientCircleFinder::Reserve(const cv::Size& largest) {
  const int s = options_.downscale;
  const auto w = static_cast<std::size_t>(std::max(1, largest.width / s));
  const auto h = static_cast<std::size_t>(std::max(1, largest.height / s));
  for (std::vector<std::uint8_t>* v : {&small_, &blurred_}) ReserveScratch(v, w * h);
  ReserveScratch(&row_blurred_, w * h);
  ReserveScratch(&padded_row_, w + kernel_.size());
  ReserveScratch(&row_sums_, w);
  ReserveScratch(&dx_, w * h);
  ReserveScratch(&dy_, w * h);
  ReserveScratch(&magnitude_, (w + 2) * (h + 2));
  ReserveScratch(&edge_state_, (w + 2) * (h + 2));
  ReserveScratch(&edge_stack_, w * h);
  ReserveScratch(&edge_points_, w * h);
  ReserveScratch(&centres_, w * h);
  ReserveScratch(&estimated_, w * h);
  const auto cells = [&](std::size_t n) {
    return static_cast<std::size_t>(std::ceil(static_cast<double>(n) / options_.dp)) + 2;
  };
  ReserveScratch(&votes_, cells(w) * cells(h));
  const int min_r = std::max(1, static_cast<int>(std::floor(options_.min_radius_px / s)));
  const int max_r = std::max(min_r + 2, static_cast<int>(std::ceil(options_.max_radius_px / s)));
  ReserveScratch(
      &bin_counts_,
      static_cast<std::size_t>(std::lround((max_r - min_r) / options_.dp * kBinsPerCell)) + 1);
}

void GradientCircleFinder::Find(const cv::Mat& gray, std::vector<Found>* circles) {
  if (gray.empty() || gray.type() != CV_8UC1) {
    throw std::invalid_argument("GradientCircleFinder::Find: the image must be non-empty CV_8UC1.");
  }
  circles->clear();
  const int s = options_.downscale;
  if (s > 1) {
    Downscale(gray);
  } else {
    width_ = gray.cols;
    height_ = gray.rows;
    source_ = gray.data;
    source_step_ = gray.step[0];
  }
  // Point lists are bounded by the pixel count: reserving that keeps their growth (and so the
  // allocations) to calls on a larger image than before, whatever the image holds.
  const std::size_t pixels = static_cast<std::size_t>(width_) * height_;
  ReserveScratch(&edge_points_, pixels);
  ReserveScratch(&edge_stack_, pixels);
  ReserveScratch(&centres_, pixels);
  ReserveScratch(&estimated_, pixels);
  if (!kernel_.empty()) Blur();
  Gradient();
  const int canny_high = static_cast<int>(std::lrint(options_.canny_threshold));
  Edges(std::max(1, canny_high / 2), canny_high);
  const int min_r = std::max(1, static_cast<int>(std::floor(options_.min_radius_px / s)));
  int max_r = std::max(min_r, static_cast<int>(std::ceil(options_.max_radius_px / s)));
  // A one-value range would leave no room for the radial histogram's window.
  if (max_r <= min_r) max_r = min_r + 2;
  Vote(min_r, max_r);
  const int threshold = static_cast<int>(std::lrint(options_.accumulator_threshold));
  Centres(threshold);
  if (centres_.empty() || edge_points_.empty()) return;
  Radii(min_r, max_r, threshold);
  // Stronger circles first: a weaker one near a kept one is the same marker seen again.
  // Compared in the input image, where distances are s times those of the small image.
  const double min_dist = s * std::max(1.0, options_.min_dist_px / s);
  const double min_dist2 = min_dist * min_dist;
  for (const Found& f : estimated_) {
    // Back to the input image: small pixel (x, y) covers input pixels s x .. s x + s - 1.
    const Found mapped{
        Circle{s * f.circle.cx + 0.5 * (s - 1), s * f.circle.cy + 0.5 * (s - 1), s * f.circle.r},
        f.support};
    bool near_kept = false;
    for (const Found& kept : *circles) {
      const double ex = kept.circle.cx - mapped.circle.cx, ey = kept.circle.cy - mapped.circle.cy;
      if (ex * ex + ey * ey < min_dist2) {
        near_kept = true;
        break;
      }
    }
    if (near_kept) continue;
    circles->push_back(mapped);
    if (circles->size() >= static_cast<std::size_t>(options_.max_circles)) break;
  }
}

}  // namespace sphere
