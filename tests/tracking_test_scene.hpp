// Small self-drawn scenes for the tracker unit tests: a shaded ball with an anti-aliased rim
// over a fixed random texture. (The regression tests use the project's synthetic renderer.)
#pragma once

#include <algorithm>
#include <cmath>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "sphere/types.hpp"

namespace sphere::testing {

// Low-contrast blurred noise, so LK has texture to lock onto off the marker, as on real walls.
inline cv::Mat MakeBackground(cv::Size size, unsigned seed, double mean = 90.0,
                              double spread = 25.0) {
  cv::Mat noise(size, CV_32F);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, mean, spread * 3.0);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 3.0);
  cv::Mat out;
  noise.convertTo(out, CV_8U);
  return out;
}

// Draws a ball lit from the upper left onto a copy of `background` (gray): Lambertian shading
// on the visible hemisphere and area-coverage anti-aliasing of the rim.
inline cv::Mat DrawBall(const cv::Mat& background, const Circle& c, double albedo = 200.0) {
  cv::Mat frame = background.clone();
  const int x0 = std::max(0, static_cast<int>(std::floor(c.cx - c.r - 2)));
  const int x1 = std::min(frame.cols - 1, static_cast<int>(std::ceil(c.cx + c.r + 2)));
  const int y0 = std::max(0, static_cast<int>(std::floor(c.cy - c.r - 2)));
  const int y1 = std::min(frame.rows - 1, static_cast<int>(std::ceil(c.cy + c.r + 2)));
  const double lx = -0.4, ly = -0.5, lz = std::sqrt(1.0 - lx * lx - ly * ly);
  for (int y = y0; y <= y1; ++y) {
    auto* row = frame.ptr<unsigned char>(y);
    for (int x = x0; x <= x1; ++x) {
      const double dx = x - c.cx, dy = y - c.cy;
      const double d = std::sqrt(dx * dx + dy * dy);
      const double coverage = std::clamp(c.r - d + 0.5, 0.0, 1.0);
      if (coverage <= 0.0) continue;
      const double nx = dx / c.r, ny = dy / c.r;
      const double nz = std::sqrt(std::max(0.0, 1.0 - nx * nx - ny * ny));
      const double shade = 0.35 + 0.65 * std::max(0.0, nx * lx + ny * ly + nz * lz);
      const double ball = albedo * shade;
      row[x] = cv::saturate_cast<unsigned char>(coverage * ball + (1.0 - coverage) * row[x]);
    }
  }
  return frame;
}

}  // namespace sphere::testing
