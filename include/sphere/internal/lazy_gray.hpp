#pragma once
// The gray image of a frame, converted only where it is read.
//
// Why: a tracked frame reads its gray image only around the markers (six markers of r ~12 px
// on 848x480: about a fifth of the frame), yet converting all of it was ~14 % of the tracking
// thread's instructions on the athlete sample (callgrind: 1.17 M of 8.5 M per frame), ahead
// of everything but the circle refinement. cv::cvtColor's 8-bit BGR->gray is a per-pixel
// fixed-point formula (the same integer arithmetic in its SIMD and scalar paths), so a region
// converted on its own holds exactly the values of the whole-frame image: results do not
// depend on which regions were asked for, or in which order.

#include <cstdint>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc/hal/hal.hpp>

#include "sphere/frame_format.hpp"

namespace sphere::internal {

// Whatever hands out a whole-frame gray image whose pixels become valid region by region:
// Ensure(region) before reading region.
class GrayRegions {
 public:
  virtual void Ensure(const cv::Rect& region) = 0;

 protected:
  ~GrayRegions() = default;
};

// The gray image of one frame, converted tile by tile on demand (8-bit BGR frames; any other
// format is converted whole by Begin, as ToGray8 does). Single-threaded. No allocation after
// the first frame of a size.
class LazyGray final : public GrayRegions {
 public:
  static constexpr int kTilePx = 16;

  // A new frame: nothing of it is converted yet. `frame` must stay alive and unchanged until
  // End(); pixels asked for later are converted from it.
  void Begin(const cv::Mat& frame) {
    frame_ = &frame;
    if (frame.type() != CV_8UC3) {
      ToGray8(frame, &gray_);
      all_done_ = true;
      return;
    }
    gray_.create(frame.size(), CV_8UC1);
    tiles_x_ = (frame.cols + kTilePx - 1) / kTilePx;
    tiles_y_ = (frame.rows + kTilePx - 1) / kTilePx;
    done_.assign(static_cast<std::size_t>(tiles_x_) * tiles_y_, 0);
    all_done_ = false;
    untouched_ = true;
  }
  // The frame may go; what was converted stays readable, nothing more can be asked for.
  void End() { frame_ = nullptr; }
  void Release() {
    gray_.release();
    frame_ = nullptr;
    all_done_ = false;
  }

  void Ensure(const cv::Rect& region) override {
    if (all_done_ || frame_ == nullptr) return;
    const cv::Rect whole(0, 0, gray_.cols, gray_.rows);
    const cv::Rect r = region & whole;
    if (r.width <= 0 || r.height <= 0) return;
    if (untouched_ && r == whole) {
      Convert(whole);  // one call, as the whole-frame conversion always was
      all_done_ = true;
      return;
    }
    untouched_ = false;
    const int tx0 = r.x / kTilePx, tx1 = (r.x + r.width - 1) / kTilePx;
    const int ty0 = r.y / kTilePx, ty1 = (r.y + r.height - 1) / kTilePx;
    for (int ty = ty0; ty <= ty1; ++ty) {
      for (int tx = tx0; tx <= tx1;) {
        if (Done(tx, ty)) {
          ++tx;
          continue;
        }
        // A run of unconverted tiles on this tile row, then as many rows below as have the
        // whole run unconverted too: one conversion call per block, not per tile.
        int end = tx;
        while (end <= tx1 && !Done(end, ty)) ++end;
        int bottom = ty + 1;
        while (bottom <= ty1 && RunUnconverted(tx, end, bottom)) ++bottom;
        // An odd number of tiles is widened by an unconverted neighbour column when there is
        // one. Why: cvtColor's widest SIMD loop (AVX2) takes 32 pixels a step and converts the
        // rest of each row one pixel at a time, so a run of 16 px tiles of odd count paid its
        // last 16 pixels of every row at ~14 instructions a pixel against ~2.7 (callgrind,
        // athlete sample: 2.26 M of the tracking thread's 24 M converted pixels went that
        // way). The neighbour's pixels are converted by the same formula, so every value is
        // what it would have been; a column already converted is never converted again.
        int first = tx;
        if ((end - first) % 2 != 0) {
          if (end < tiles_x_ && BlockUnconverted(end, ty, bottom)) {
            ++end;
          } else if (first > 0 && BlockUnconverted(first - 1, ty, bottom)) {
            --first;
          }
        }
        for (int y = ty; y < bottom; ++y) {
          for (int x = first; x < end; ++x) done_[Index(x, y)] = 1;
        }
        Convert(cv::Rect(first * kTilePx, ty * kTilePx, (end - first) * kTilePx,
                         (bottom - ty) * kTilePx) &
                whole);
        tx = end;
      }
    }
  }
  void EnsureAll() { Ensure(cv::Rect(0, 0, gray_.cols, gray_.rows)); }

  // The whole-frame image; only the pixels of regions passed to Ensure are valid.
  const cv::Mat& image() const { return gray_; }

 private:
  std::size_t Index(int tx, int ty) const {
    return static_cast<std::size_t>(ty) * static_cast<std::size_t>(tiles_x_) +
           static_cast<std::size_t>(tx);
  }
  bool Done(int tx, int ty) const { return done_[Index(tx, ty)] != 0; }
  // Tile column tx unconverted on the tile rows [ty, ty_end).
  bool BlockUnconverted(int tx, int ty, int ty_end) const {
    for (int y = ty; y < ty_end; ++y) {
      if (Done(tx, y)) return false;
    }
    return true;
  }
  bool RunUnconverted(int tx0, int tx_end, int ty) const {
    for (int x = tx0; x < tx_end; ++x) {
      if (Done(x, ty)) return false;
    }
    return true;
  }
  void Convert(const cv::Rect& r) {
    // cv::hal's entry of cv::cvtColor(COLOR_BGR2GRAY): the same conversion, without the
    // InputArray/OutputArray round trip per block.
    cv::hal::cvtBGRtoGray(frame_->ptr<std::uint8_t>(r.y) + 3 * r.x, frame_->step[0],
                          gray_.ptr<std::uint8_t>(r.y) + r.x, gray_.step[0], r.width, r.height,
                          CV_8U, 3, false);
  }

  const cv::Mat* frame_ = nullptr;
  cv::Mat gray_;
  std::vector<std::uint8_t> done_;  // per tile, row-major: converted on this frame
  int tiles_x_ = 0, tiles_y_ = 0;
  bool all_done_ = false;
  bool untouched_ = true;  // no tile converted yet on this frame
};

}  // namespace sphere::internal
