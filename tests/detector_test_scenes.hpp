// Small hand-drawn scenes for the detector unit tests: a Lambert-shaded sphere with an
// anti-aliased rim and its cast shadow, over smooth clutter. The acceptance tests use
// the project's renderer (synthetic_scene.hpp); these keep the units independent of it.
#pragma once

#include <algorithm>
#include <cmath>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "sphere/types.hpp"

namespace sphere::test_scenes {

struct DrawnSphere {
  Circle circle{40, 40, 12};
  cv::Vec3d albedo_bgr{170, 170, 170};  // gray levels at full light
  cv::Vec3d light{-0.8, -0.2, 0.5};     // towards the light; x right, y down, z to the camera
  double ambient = 0.12;                // share of albedo in the unlit part
  double shadow_offset = 0.45;          // shadow centre offset away from the light, in r
  double shadow_strength = 0.55;        // 0..1, darkening at the shadow's core
};

// Smooth random clutter (blobs and bars) in `bgr`, mean gray ~ `level`.
inline void DrawClutter(cv::Mat* bgr, int width, int height, double level, bool coloured,
                        cv::RNG* rng) {
  bgr->create(height, width, CV_8UC3);
  bgr->setTo(cv::Scalar(level, level, level));
  for (int i = 0; i < (width * height) / 600; ++i) {
    const double g = level + rng->uniform(-45.0, 45.0);
    const cv::Scalar colour =
        coloured ? cv::Scalar(g + rng->uniform(-30.0, 30.0), g, g + rng->uniform(-30.0, 30.0))
                 : cv::Scalar(g, g, g);
    const cv::Point p(rng->uniform(0, width), rng->uniform(0, height));
    if (rng->uniform(0, 2) == 0) {
      cv::rectangle(*bgr, p, p + cv::Point(rng->uniform(3, 40), rng->uniform(2, 12)), colour,
                    cv::FILLED, cv::LINE_AA);
    } else {
      cv::ellipse(*bgr, p, cv::Size(rng->uniform(3, 25), rng->uniform(3, 25)),
                  rng->uniform(0.0, 180.0), 0, 360, colour, cv::FILLED, cv::LINE_AA);
    }
  }
  cv::GaussianBlur(*bgr, *bgr, cv::Size(), 1.2);
}

// Draws `s` into `bgr` (CV_8UC3) with 8x8 supersampling, shadow first.
inline void DrawShadedSphere(cv::Mat* bgr, const DrawnSphere& s) {
  constexpr int kSuper = 8;
  const Circle& c = s.circle;
  cv::Vec3d l = s.light / cv::norm(s.light);
  const double lxy = std::hypot(l[0], l[1]);
  const double sx = lxy > 0 ? -l[0] / lxy : 0.0, sy = lxy > 0 ? -l[1] / lxy : 0.0;
  const double shadow_cx = c.cx + s.shadow_offset * c.r * sx;
  const double shadow_cy = c.cy + s.shadow_offset * c.r * sy;
  const double shadow_r = 1.05 * c.r;
  const int pad = static_cast<int>(c.r * (1.2 + s.shadow_offset)) + 4;
  const int x0 = std::max(0, static_cast<int>(c.cx) - pad);
  const int x1 = std::min(bgr->cols - 1, static_cast<int>(c.cx) + pad);
  const int y0 = std::max(0, static_cast<int>(c.cy) - pad);
  const int y1 = std::min(bgr->rows - 1, static_cast<int>(c.cy) + pad);
  for (int y = y0; y <= y1; ++y) {
    for (int x = x0; x <= x1; ++x) {
      cv::Vec3b& px = bgr->at<cv::Vec3b>(y, x);
      cv::Vec3d acc(0, 0, 0);
      for (int j = 0; j < kSuper; ++j) {
        for (int i = 0; i < kSuper; ++i) {
          const double u = x - 0.5 + (i + 0.5) / kSuper;
          const double v = y - 0.5 + (j + 0.5) / kSuper;
          const double dx = (u - c.cx) / c.r, dy = (v - c.cy) / c.r;
          const double rho2 = dx * dx + dy * dy;
          if (rho2 <= 1.0) {
            const double nz = std::sqrt(1.0 - rho2);
            const double lambert = std::max(0.0, dx * l[0] + dy * l[1] + nz * l[2]);
            const double shade = s.ambient + (1 - s.ambient) * lambert;
            acc += s.albedo_bgr * shade;
          } else {
            const double d = std::hypot(u - shadow_cx, v - shadow_cy) / shadow_r;
            // Soft penumbra: full darkening inside 0.8, none beyond 1.2.
            const double t = std::clamp((1.2 - d) / 0.4, 0.0, 1.0);
            const double f = 1.0 - s.shadow_strength * t * t * (3 - 2 * t);
            acc += cv::Vec3d(px[0], px[1], px[2]) * f;
          }
        }
      }
      acc /= kSuper * kSuper;
      for (int k = 0; k < 3; ++k) px[k] = cv::saturate_cast<uchar>(acc[k]);
    }
  }
}

// Lens blur and sensor noise over the whole image.
inline void Degrade(cv::Mat* bgr, double blur_sigma_px, double noise_sigma, cv::RNG* rng) {
  if (blur_sigma_px > 0) cv::GaussianBlur(*bgr, *bgr, cv::Size(), blur_sigma_px);
  if (noise_sigma > 0) {
    cv::Mat noise(bgr->size(), CV_16SC3);
    rng->fill(noise, cv::RNG::NORMAL, 0, noise_sigma);
    cv::Mat tmp;
    bgr->convertTo(tmp, CV_16SC3);
    tmp += noise;
    tmp.convertTo(*bgr, CV_8UC3);
  }
}

}  // namespace sphere::test_scenes
