// Background and per-frame rendering for sphere_synthetic.
//
// Only the neighbourhood of moving objects is rendered per frame (at high cost: analytic edge
// coverage, Phong shading, many time samples over the exposure); the static scene is rendered
// once and copied.
#include "synthetic_render.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

namespace sphere::synth::internal {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Time samples are added until consecutive sub-exposure positions are this close, so the blur
// streak is smooth (no visible discrete copies) without wasting work on slow markers.
constexpr double kMaxBlurStepPx = 0.35;
// Noise is drawn in this many horizontal stripes, each with its own seeded generator, so the
// result does not depend on how many threads run them.
constexpr int kNoiseStripes = 16;

std::uint64_t SplitMix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

std::uint64_t Hash(std::uint64_t a, std::uint64_t b, std::uint64_t c = 0) {
  return SplitMix64(SplitMix64(SplitMix64(a) ^ b) ^ c);
}

// Approximately standard normal numbers for a whole row at a time: each is the sum of the four
// bytes of one xorshift32 draw (Irwin-Hall), from kLanes independent generators side by side so
// the compiler vectorises the loop. The tails stop at +-3.46 sigma, which an 8-bit camera's
// noise histogram does not show; cv::RNG::gaussian per pixel was most of the frame time.
// (xorshift: Marsaglia 2003.)
class FastNormalRow {
 public:
  static constexpr int kLanes = 8;
  explicit FastNormalRow(std::uint64_t seed) {
    for (int l = 0; l < kLanes; ++l) {
      const std::uint64_t h = SplitMix64(seed + static_cast<std::uint64_t>(l));
      state_[l] = static_cast<std::uint32_t>(h ^ (h >> 32)) | 1u;
    }
  }
  // Fills out[0..count) with samples; count is a multiple of kLanes.
  void Fill(float* out, int count) {
    for (int i = 0; i < count; i += kLanes) {
      for (int l = 0; l < kLanes; ++l) {
        std::uint32_t x = state_[l];
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        state_[l] = x;
        const std::uint32_t pairs = (x & 0x00FF00FFu) + ((x >> 8) & 0x00FF00FFu);
        const std::uint32_t sum = (pairs & 0xFFFFu) + (pairs >> 16);
        out[i + l] = (static_cast<float>(static_cast<std::int32_t>(sum)) - kMean) * kInvSigma;
      }
    }
  }

 private:
  // Four uniforms on 0..255: mean 4 * 127.5, variance 4 * (256^2 - 1) / 12.
  static constexpr float kMean = 510.0f;
  static constexpr float kInvSigma = 1.0f / 147.80054f;
  std::uint32_t state_[kLanes];
};

struct Light {
  cv::Vec3d to_light;  // unit
  cv::Vec3d half;      // unit, Blinn half vector for a viewer along +z
  double ambient = 0.3;
  double diffuse = 0.7;
  double brightness = 1.0;
  bool shading = true;
  bool specular = true;
  // Radiance factor of a flat surface facing the camera.
  double FlatFactor() const { return ambient + diffuse * std::max(0.0, to_light[2]); }
};

Light MakeLight(const LightingOptions& options) {
  Light light;
  light.to_light = cv::normalize(options.direction);
  light.half = cv::normalize(light.to_light + cv::Vec3d(0.0, 0.0, 1.0));
  light.ambient = options.ambient;
  light.diffuse = options.diffuse;
  light.brightness = options.scene_brightness;
  light.shading = options.shading;
  light.specular = options.specular;
  return light;
}

struct Material {
  cv::Vec3d albedo{0.6, 0.6, 0.6};
  double specular = 0.35;
  double shininess = 25.0;
  double surface_texture = 0.0;  // relative albedo variation
  std::uint64_t texture_seed = 0;
};

Material MaterialOf(const MarkerSpec& marker) {
  return Material{marker.albedo_bgr, marker.specular, marker.shininess, marker.surface_texture,
                  Hash(static_cast<std::uint64_t>(marker.id), 0x5EEDull)};
}

double LatticeValue(std::int64_t ix, std::int64_t iy, std::uint64_t seed) {
  // One mixing round is plenty for texture (Hash's three were a quarter of the frame time).
  const std::uint64_t h = SplitMix64(static_cast<std::uint64_t>(ix) * 0x9E3779B97F4A7C15ull ^
                                     static_cast<std::uint64_t>(iy) * 0xC2B2AE3D27D4EB4Full ^ seed);
  return static_cast<double>(h >> 11) * (2.0 / 9007199254740992.0) - 1.0;
}

// Smooth value noise in [-1, 1] with unit feature size: blotches of paint, dirt, fabric.
double ValueNoise(double x, double y, std::uint64_t seed) {
  const double fx = std::floor(x);
  const double fy = std::floor(y);
  const auto ix = static_cast<std::int64_t>(fx);
  const auto iy = static_cast<std::int64_t>(fy);
  double u = x - fx;
  double v = y - fy;
  u = u * u * (3.0 - 2.0 * u);
  v = v * v * (3.0 - 2.0 * v);
  const double a = LatticeValue(ix, iy, seed);
  const double b = LatticeValue(ix + 1, iy, seed);
  const double c = LatticeValue(ix, iy + 1, seed);
  const double d = LatticeValue(ix + 1, iy + 1, seed);
  return (a + (b - a) * u) + ((c + (d - c) * u) - (a + (b - a) * u)) * v;
}

cv::Rect CircleBox(const Circle& c, double margin) {
  const int x0 = static_cast<int>(std::floor(c.cx - c.r - margin));
  const int y0 = static_cast<int>(std::floor(c.cy - c.r - margin));
  const int x1 = static_cast<int>(std::ceil(c.cx + c.r + margin));
  const int y1 = static_cast<int>(std::ceil(c.cy + c.r + margin));
  return cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1);
}

// Radiance of the sphere surface seen at offset (dx, dy) from its centre.
cv::Vec3f SphereColor(double dx, double dy, double r, const Material& m, const Light& light) {
  // Surface markings (scuffs, seams, print) in the sphere's own frame, so they move with it.
  double texture = 1.0;
  if (m.surface_texture > 0.0) {
    const double cell = std::max(1.5, 0.3 * r);
    texture = 1.0 + m.surface_texture * (0.7 * ValueNoise(dx / cell, dy / cell, m.texture_seed) +
                                         0.3 * ValueNoise(dx / (0.3 * cell), dy / (0.3 * cell),
                                                          m.texture_seed + 1));
  }
  if (!light.shading) {
    return cv::Vec3f(m.albedo * (texture * (light.ambient + light.diffuse) * light.brightness));
  }
  double nx = dx / r;
  double ny = dy / r;
  double rho2 = nx * nx + ny * ny;
  if (rho2 > 1.0) {
    const double s = 1.0 / std::sqrt(rho2);
    nx *= s;
    ny *= s;
    rho2 = 1.0;
  }
  const double nz = std::sqrt(1.0 - rho2);
  const double n_dot_l = nx * light.to_light[0] + ny * light.to_light[1] + nz * light.to_light[2];
  const double lambert = light.ambient + light.diffuse * std::max(0.0, n_dot_l);
  double highlight = 0.0;
  if (light.specular && m.specular > 0.0 && n_dot_l > 0.0) {
    const double n_dot_h = nx * light.half[0] + ny * light.half[1] + nz * light.half[2];
    if (n_dot_h > 0.0) highlight = m.specular * std::pow(n_dot_h, m.shininess);
  }
  return cv::Vec3f((m.albedo * (lambert * texture) + cv::Vec3d::all(highlight)) * light.brightness);
}

// Share of pixel (x, y) covered by the disc. Pixels farther than half a diagonal from the edge
// are 0 or 1; in the edge band the pixel is split into 4 x 4 sub-pixels, each covered by a ramp
// across its footprint projected on the edge normal (width (|nx| + |ny|) / 4). One ramp per
// pixel biased the centroid of a 5 px disc by 0.014 px; sub-pixels bring it under 0.002 px.
inline double DiscCoverage(double dx, double dy, double r) {
  constexpr double kHalfDiagonal = 0.70710678118654752;
  const double d2 = dx * dx + dy * dy;
  const double outer = r + kHalfDiagonal;
  if (d2 >= outer * outer) return 0.0;
  const double inner = r - kHalfDiagonal;
  if (inner > 0.0 && d2 <= inner * inner) return 1.0;
  double sum = 0.0;
  for (int j = 0; j < 4; ++j) {
    const double sy = dy + (j - 1.5) * 0.25;
    for (int i = 0; i < 4; ++i) {
      const double sx = dx + (i - 1.5) * 0.25;
      const double d = std::sqrt(sx * sx + sy * sy);
      if (d < 1e-9) {
        sum += std::clamp(4.0 * r + 0.5, 0.0, 1.0);
        continue;
      }
      const double width = 0.25 * (std::abs(sx) + std::abs(sy)) / d;
      sum += std::clamp((r - d) / width + 0.5, 0.0, 1.0);
    }
  }
  return sum * (1.0 / 16.0);
}

// Per-ROI accumulators for compositing time samples: sum of coverage and of coverage * colour.
struct Accumulator {
  cv::Rect roi;
  cv::Mat coverage;  // CV_32F
  cv::Mat color;     // CV_32FC3
  void Reset(const cv::Rect& r) {
    roi = r;
    coverage.create(r.size(), CV_32F);
    color.create(r.size(), CV_32FC3);
    coverage.setTo(0.0f);
    color.setTo(cv::Scalar::all(0.0));
  }
  // frame(roi) = frame(roi) * (1 - mean coverage) + mean colour.
  void CompositeOnto(cv::Mat* frame, int samples) const {
    const float inv = 1.0f / static_cast<float>(samples);
    for (int y = 0; y < roi.height; ++y) {
      const float* cov = coverage.ptr<float>(y);
      const cv::Vec3f* col = color.ptr<cv::Vec3f>(y);
      cv::Vec3f* dst = frame->ptr<cv::Vec3f>(roi.y + y) + roi.x;
      for (int x = 0; x < roi.width; ++x) {
        if (cov[x] <= 0.0f) continue;
        dst[x] = dst[x] * (1.0f - cov[x] * inv) + col[x] * inv;
      }
    }
  }
};

void AccumulateSphere(const Circle& c, const Material& m, const Light& light, Accumulator* acc) {
  const cv::Rect box = CircleBox(c, 1.0) & acc->roi;
  for (int y = box.y; y < box.y + box.height; ++y) {
    float* cov = acc->coverage.ptr<float>(y - acc->roi.y);
    cv::Vec3f* col = acc->color.ptr<cv::Vec3f>(y - acc->roi.y);
    const double dy = y - c.cy;
    for (int x = box.x; x < box.x + box.width; ++x) {
      const double dx = x - c.cx;
      const double a = DiscCoverage(dx, dy, c.r);
      if (a <= 0.0) continue;
      const int i = x - acc->roi.x;
      cov[i] += static_cast<float>(a);
      col[i] += SphereColor(dx, dy, c.r, m, light) * static_cast<float>(a);
    }
  }
}

// Darkens the floor/wall under a sphere: a soft disc offset away from the light.
void ApplyContactShadow(const Circle& c, const LightingOptions& options, const Light& light,
                        cv::Mat* frame) {
  const double lx = light.to_light[0];
  const double ly = light.to_light[1];
  const double lxy = std::hypot(lx, ly);
  const double ox = lxy > 1e-6 ? -lx / lxy : 0.0;
  const double oy = lxy > 1e-6 ? -ly / lxy : 0.0;
  const Circle shadow{c.cx + ox * options.shadow_offset * c.r,
                      c.cy + oy * options.shadow_offset * c.r, 1.05 * c.r};
  const double inner = 0.55 * shadow.r;
  const double outer = 1.6 * shadow.r;
  const cv::Rect box = CircleBox(Circle{shadow.cx, shadow.cy, outer}, 1.0) &
                       cv::Rect(0, 0, frame->cols, frame->rows);
  for (int y = box.y; y < box.y + box.height; ++y) {
    cv::Vec3f* row = frame->ptr<cv::Vec3f>(y);
    for (int x = box.x; x < box.x + box.width; ++x) {
      const double d =
          std::sqrt((x - shadow.cx) * (x - shadow.cx) + (y - shadow.cy) * (y - shadow.cy));
      if (d >= outer) continue;
      const double u = std::clamp((d - inner) / (outer - inner), 0.0, 1.0);
      const double falloff = 1.0 - u * u * (3.0 - 2.0 * u);  // smoothstep
      row[x] *= static_cast<float>(1.0 - options.shadow_strength * falloff);
    }
  }
}

int BlurSamples(double travel_px, const CameraOptions& camera) {
  if (!camera.motion_blur || camera.exposure_s <= 0.0) return 1;
  const int wanted = 1 + static_cast<int>(std::ceil(travel_px / kMaxBlurStepPx));
  return std::clamp(wanted, 1, camera.blur_subsamples);
}

// Mid-times of `samples` equal slices of the exposure centred on mid_s.
double SampleTime(double mid_s, double exposure_s, int i, int samples) {
  if (samples <= 1) return mid_s;
  return mid_s + exposure_s * ((i + 0.5) / samples - 0.5);
}

double Travel(const MarkerSpec& marker, double mid_s, double exposure_s) {
  const Circle a = marker.At(mid_s - 0.5 * exposure_s);
  const Circle b = marker.At(mid_s);
  const Circle e = marker.At(mid_s + 0.5 * exposure_s);
  return std::hypot(b.cx - a.cx, b.cy - a.cy) + std::hypot(e.cx - b.cx, e.cy - b.cy) +
         std::abs(e.r - a.r);
}

// Renders one sphere blurred over the exposure onto frame; returns the touched region.
cv::Rect DrawMovingSphere(const MarkerSpec& marker, double mid_s, const SceneOptions& options,
                          const Light& light, Accumulator* acc, cv::Mat* frame) {
  const double exposure_s = options.camera.exposure_s;
  const int samples = BlurSamples(Travel(marker, mid_s, exposure_s), options.camera);
  const cv::Rect image(0, 0, frame->cols, frame->rows);
  cv::Rect box;
  for (int i = 0; i < samples; ++i) {
    box |= CircleBox(marker.At(SampleTime(mid_s, exposure_s, i, samples)), 1.0);
  }
  const Circle mid = marker.At(mid_s);
  cv::Rect touched;
  if (options.lighting.contact_shadow) {
    ApplyContactShadow(mid, options.lighting, light, frame);
    touched |=
        CircleBox(Circle{mid.cx, mid.cy, mid.r * (1.7 + options.lighting.shadow_offset)}, 1.0) &
        image;
  }
  box &= image;
  if (box.empty()) return touched;
  acc->Reset(box);
  const Material material = MaterialOf(marker);
  for (int i = 0; i < samples; ++i) {
    AccumulateSphere(marker.At(SampleTime(mid_s, exposure_s, i, samples)), material, light, acc);
  }
  acc->CompositeOnto(frame, samples);
  return touched | box;
}

struct Capsule {
  cv::Point2d a;
  cv::Point2d b;
  double half_width = 15.0;
};

cv::Rect CapsuleBox(const Capsule& capsule) {
  const double margin = capsule.half_width + 1.0;
  const int x0 = static_cast<int>(std::floor(std::min(capsule.a.x, capsule.b.x) - margin));
  const int y0 = static_cast<int>(std::floor(std::min(capsule.a.y, capsule.b.y) - margin));
  const int x1 = static_cast<int>(std::ceil(std::max(capsule.a.x, capsule.b.x) + margin));
  const int y1 = static_cast<int>(std::ceil(std::max(capsule.a.y, capsule.b.y) + margin));
  return cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1);
}

// A shaded cylinder seen from the side between two points, with round ends, accumulated as
// one time sample.
void AccumulateLimb(const Capsule& capsule, const cv::Vec3d& reflectance, std::uint64_t seed,
                    const Light& light, Accumulator* acc) {
  const cv::Rect box = CapsuleBox(capsule) & acc->roi;
  const cv::Point2d ab = capsule.b - capsule.a;
  const double len2 = std::max(ab.dot(ab), 1e-9);
  const double length = std::sqrt(len2);
  for (int y = box.y; y < box.y + box.height; ++y) {
    float* cov = acc->coverage.ptr<float>(y - acc->roi.y);
    cv::Vec3f* col = acc->color.ptr<cv::Vec3f>(y - acc->roi.y);
    for (int x = box.x; x < box.x + box.width; ++x) {
      const cv::Point2d p(x - capsule.a.x, y - capsule.a.y);
      const double t = std::clamp(p.dot(ab) / len2, 0.0, 1.0);
      const cv::Point2d off = p - ab * t;
      const double d = std::sqrt(off.x * off.x + off.y * off.y);
      const double coverage = std::clamp(capsule.half_width - d + 0.5, 0.0, 1.0);
      if (coverage <= 0.0) continue;
      // Cylinder normal: across the limb in the image plane, bulging towards the camera.
      // Capped short of the silhouette: cloth is not a perfect cylinder, and a grazing normal
      // on the 1 px edge band would draw a bright aliased rim.
      const double s = std::min(d / capsule.half_width, 0.9);
      const double inv_d = d > 1e-9 ? 1.0 / d : 0.0;
      const cv::Vec3d normal(off.x * inv_d * s, off.y * inv_d * s, std::sqrt(1.0 - s * s));
      const double lambert =
          light.shading ? light.ambient + light.diffuse * std::max(0.0, normal.dot(light.to_light))
                        : light.ambient + light.diffuse;
      // Fabric folds and seams, fixed to the limb: along (t * length) and across (signed).
      const double across = (off.x * -ab.y + off.y * ab.x) / length;
      const double fabric = 1.0 + 0.14 * ValueNoise(t * length / 7.0, across / 4.0, seed);
      const cv::Vec3f color(reflectance * (lambert * fabric * light.brightness));
      const int i = x - acc->roi.x;
      cov[i] += static_cast<float>(coverage);
      col[i] += color * static_cast<float>(coverage);
    }
  }
}

// Coverage of a pixel by a rotated rectangle, separable approximation of the box filter.
inline double BarCoverage(double dx, double dy, double cos_a, double sin_a, double half_w,
                          double half_h) {
  const double u = dx * cos_a + dy * sin_a;
  const double v = -dx * sin_a + dy * cos_a;
  return std::clamp(half_w - std::abs(u) + 0.5, 0.0, 1.0) *
         std::clamp(half_h - std::abs(v) + 0.5, 0.0, 1.0);
}

cv::Point2d OccluderCentre(const OccluderSpec& o, double t_s) {
  return o.start_px + o.velocity_px_per_s * t_s;
}

cv::Rect DrawOccluder(const OccluderSpec& o, double mid_s, const SceneOptions& options,
                      const Light& light, Accumulator* acc, cv::Mat* frame) {
  const double exposure_s = options.camera.exposure_s;
  const double speed = std::hypot(o.velocity_px_per_s.x, o.velocity_px_per_s.y);
  const double travel_px = options.camera.motion_blur ? speed * exposure_s : 0.0;
  const int samples = BlurSamples(travel_px, options.camera);
  const double half_w = 0.5 * o.size_px.width;
  const double half_h = 0.5 * o.size_px.height;
  const cv::Rect image(0, 0, frame->cols, frame->rows);
  const cv::Point2d mid = OccluderCentre(o, mid_s);
  const cv::Rect2d extent =
      cv::RotatedRect(cv::Point2f(static_cast<float>(mid.x), static_cast<float>(mid.y)),
                      cv::Size2f(static_cast<float>(o.size_px.width + travel_px + 2.0),
                                 static_cast<float>(o.size_px.height + travel_px + 2.0)),
                      static_cast<float>(o.angle_deg))
          .boundingRect2f();
  const cv::Rect box =
      cv::Rect(static_cast<int>(std::floor(extent.x)), static_cast<int>(std::floor(extent.y)),
               static_cast<int>(std::ceil(extent.width)) + 2,
               static_cast<int>(std::ceil(extent.height)) + 2) &
      image;
  if (box.empty()) return box;
  acc->Reset(box);
  const double angle = o.angle_deg * kPi / 180.0;
  const double cos_a = std::cos(angle);
  const double sin_a = std::sin(angle);
  const cv::Vec3f color(o.color_bgr * (light.FlatFactor() * light.brightness));
  thread_local std::vector<cv::Point2d> centres;
  centres.clear();
  for (int i = 0; i < samples; ++i) {
    centres.push_back(OccluderCentre(o, SampleTime(mid_s, exposure_s, i, samples)));
  }
  // Pixels farther than this from the bar's edge (at mid-exposure) have the same coverage
  // (0 or 1) in every time sample, so only the band along the edges is integrated.
  const double band = 0.5 * travel_px + 1.5;
  const float all = static_cast<float>(samples);
  for (int y = box.y; y < box.y + box.height; ++y) {
    float* cov = acc->coverage.ptr<float>(y - box.y);
    cv::Vec3f* col = acc->color.ptr<cv::Vec3f>(y - box.y);
    for (int x = box.x; x < box.x + box.width; ++x) {
      const double dx = x - mid.x;
      const double dy = y - mid.y;
      const double u = std::abs(dx * cos_a + dy * sin_a);
      const double v = std::abs(-dx * sin_a + dy * cos_a);
      if (u > half_w + band || v > half_h + band) continue;
      if (u < half_w - band && v < half_h - band) {
        cov[x - box.x] = all;
        col[x - box.x] = color * all;
        continue;
      }
      for (const cv::Point2d& c : centres) {
        const double a = BarCoverage(x - c.x, y - c.y, cos_a, sin_a, half_w, half_h);
        cov[x - box.x] += static_cast<float>(a);
        col[x - box.x] += color * static_cast<float>(a);
      }
    }
  }
  acc->CompositeOnto(frame, samples);
  return box;
}

// An occluder at one instant, ready for point-in-bar tests.
struct PlacedBar {
  cv::Point2d centre;
  double cos_a = 1.0;
  double sin_a = 0.0;
  double half_w = 0.0;
  double half_h = 0.0;
  bool Contains(double x, double y) const {
    const double dx = x - centre.x;
    const double dy = y - centre.y;
    return std::abs(dx * cos_a + dy * sin_a) <= half_w &&
           std::abs(-dx * sin_a + dy * cos_a) <= half_h;
  }
};

// Share of marker `index`'s disc inside the image and not hidden by an occluder or a marker
// drawn after it, by counting a fine grid of points over the disc (error < 1e-3 for a straight
// cut through the disc).
double VisibleShare(const SceneOptions& options, const std::vector<Circle>& circles,
                    std::size_t index, double mid_s) {
  constexpr int kGrid = 64;
  const Circle& c = circles[index];
  thread_local std::vector<PlacedBar> bars;
  thread_local std::vector<Circle> covering;
  bars.clear();
  covering.clear();
  for (const OccluderSpec& o : options.occluders) {
    PlacedBar bar;
    bar.centre = OccluderCentre(o, mid_s);
    bar.half_w = 0.5 * o.size_px.width;
    bar.half_h = 0.5 * o.size_px.height;
    if (std::hypot(bar.centre.x - c.cx, bar.centre.y - c.cy) >
        std::hypot(bar.half_w, bar.half_h) + c.r) {
      continue;
    }
    const double angle = o.angle_deg * kPi / 180.0;
    bar.cos_a = std::cos(angle);
    bar.sin_a = std::sin(angle);
    bars.push_back(bar);
  }
  for (std::size_t k = index + 1; k < circles.size(); ++k) {
    if (std::hypot(circles[k].cx - c.cx, circles[k].cy - c.cy) < circles[k].r + c.r) {
      covering.push_back(circles[k]);
    }
  }
  const double x_max = options.frame_size.width - 0.5;
  const double y_max = options.frame_size.height - 0.5;
  int inside = 0;
  int seen = 0;
  for (int j = 0; j < kGrid; ++j) {
    const double v = ((j + 0.5) / kGrid) * 2.0 - 1.0;
    for (int i = 0; i < kGrid; ++i) {
      const double u = ((i + 0.5) / kGrid) * 2.0 - 1.0;
      if (u * u + v * v > 1.0) continue;
      ++inside;
      const double x = c.cx + u * c.r;
      const double y = c.cy + v * c.r;
      if (x < -0.5 || x > x_max || y < -0.5 || y > y_max) continue;
      bool hidden = false;
      for (const PlacedBar& bar : bars) {
        if (bar.Contains(x, y)) {
          hidden = true;
          break;
        }
      }
      for (const Circle& other : covering) {
        if (hidden) break;
        hidden =
            (x - other.cx) * (x - other.cx) + (y - other.cy) * (y - other.cy) < other.r * other.r;
      }
      if (!hidden) ++seen;
    }
  }
  return inside > 0 ? static_cast<double>(seen) / inside : 0.0;
}

// Blurs each touched region by the lens PSF and appends the regions it wrote to `written`
// (`touched` is used as scratch).
// Overlapping regions are merged first so no pixel is blurred twice in one frame. (Background
// pixels inside a region are blurred a second time: sigma 0.6 becomes 0.85 there, which is
// below what the 8-bit output shows.)
void ApplyOpticalBlur(double sigma_px, std::vector<cv::Rect>* touched, cv::Mat* frame,
                      std::vector<cv::Rect>* written) {
  std::vector<cv::Rect>& regions = *touched;
  if (sigma_px <= 0.0) {
    written->insert(written->end(), regions.begin(), regions.end());
    return;
  }
  const int margin = static_cast<int>(std::ceil(3.0 * sigma_px)) + 1;
  const cv::Rect image(0, 0, frame->cols, frame->rows);
  for (cv::Rect& r : regions) {
    r = cv::Rect(r.x - margin, r.y - margin, r.width + 2 * margin, r.height + 2 * margin) & image;
  }
  bool merged = true;
  while (merged) {
    merged = false;
    for (std::size_t i = 0; i < regions.size() && !merged; ++i) {
      for (std::size_t j = i + 1; j < regions.size(); ++j) {
        if ((regions[i] & regions[j]).area() > 0) {
          regions[i] |= regions[j];
          regions.erase(regions.begin() + static_cast<std::ptrdiff_t>(j));
          merged = true;
          break;
        }
      }
    }
  }
  written->insert(written->end(), regions.begin(), regions.end());
  thread_local cv::Mat blurred;
  for (const cv::Rect& r : regions) {
    if (r.empty()) continue;
    const cv::Rect outer =
        cv::Rect(r.x - margin, r.y - margin, r.width + 2 * margin, r.height + 2 * margin) & image;
    cv::GaussianBlur((*frame)(outer), blurred, cv::Size(), sigma_px, sigma_px,
                     cv::BORDER_REPLICATE);
    blurred(cv::Rect(r.x - outer.x, r.y - outer.y, r.width, r.height)).copyTo((*frame)(r));
  }
}

double GainAt(const SceneOptions& options, int frame_index) {
  if (!options.gain_end || options.frame_count <= 1) return options.gain;
  const double f = static_cast<double>(frame_index) / (options.frame_count - 1);
  return options.gain + (*options.gain_end - options.gain) * f;
}

// Light level relative to its mean, averaged over the exposure: the mains light follows
// 1 + depth * cos(2 pi 2 f_mains t + phase), whose mean over a window is the centre value
// scaled by sinc of half the window's phase span.
double FlickerAt(const SceneOptions& options, double mid_s) {
  if (!options.flicker.enabled || options.flicker.depth <= 0.0) return 1.0;
  const double omega = 2.0 * kPi * 2.0 * options.flicker.mains_hz;
  const double half = 0.5 * omega * options.camera.exposure_s;
  const double window = half > 1e-9 ? std::sin(half) / half : 1.0;
  return 1.0 + options.flicker.depth * std::cos(omega * mid_s + options.flicker.phase_rad) * window;
}

// Sensor: radiance -> DN with gain and flicker, shot + read noise, 8-bit clipping.
void ApplyCamera(const SceneOptions& options, int frame_index, double mid_s,
                 const cv::Mat& radiance, cv::Mat* bgr) {
  const float scale =
      static_cast<float>(255.0 * GainAt(options, frame_index) * FlickerAt(options, mid_s));
  const bool noise = options.camera.noise;
  const float inv_electrons = static_cast<float>(1.0 / options.camera.electrons_per_dn);
  const float read_var =
      static_cast<float>(options.camera.read_noise_dn * options.camera.read_noise_dn);
  const int rows = radiance.rows;
  const int cols3 = radiance.cols * 3;
  const std::uint64_t frame_key =
      Hash(options.seed, static_cast<std::uint64_t>(frame_index), 0xC0FFEEull);
  const int padded =
      (cols3 + FastNormalRow::kLanes - 1) / FastNormalRow::kLanes * FastNormalRow::kLanes;
  cv::parallel_for_(cv::Range(0, kNoiseStripes), [&](const cv::Range& range) {
    thread_local std::vector<float> noise_row;
    thread_local std::vector<float> value_row;
    noise_row.resize(static_cast<std::size_t>(padded));
    value_row.resize(static_cast<std::size_t>(cols3));
    for (int stripe = range.start; stripe < range.end; ++stripe) {
      FastNormalRow normal(Hash(frame_key, static_cast<std::uint64_t>(stripe)));
      const int y0 = rows * stripe / kNoiseStripes;
      const int y1 = rows * (stripe + 1) / kNoiseStripes;
      for (int y = y0; y < y1; ++y) {
        const float* src = radiance.ptr<float>(y);
        float* value = value_row.data();
        if (noise) {
          normal.Fill(noise_row.data(), padded);
          const float* n = noise_row.data();
          for (int i = 0; i < cols3; ++i) {
            const float v = src[i] * scale;
            value[i] = v + n[i] * std::sqrt(std::max(v, 0.0f) * inv_electrons + read_var);
          }
        } else {
          for (int i = 0; i < cols3; ++i) value[i] = src[i] * scale;
        }
        // Rounds and clips to 0..255 like the sensor's ADC.
        cv::Mat(1, cols3, CV_32F, value)
            .convertTo(cv::Mat(1, cols3, CV_8U, bgr->ptr<std::uint8_t>(y)), CV_8U);
      }
    }
  });
}

// ---- Background -------------------------------------------------------------------------

cv::Scalar Reflectance255(const cv::Vec3d& reflectance) {
  return cv::Scalar(255.0 * reflectance[0], 255.0 * reflectance[1], 255.0 * reflectance[2]);
}

// OpenCV's anti-aliased drawing works on 8-bit images with fixed-point sub-pixel coordinates.
constexpr int kShift = 4;
cv::Point Fixed(double x, double y) {
  return cv::Point(cv::saturate_cast<int>(x * (1 << kShift)),
                   cv::saturate_cast<int>(y * (1 << kShift)));
}
int FixedLength(double v) { return cv::saturate_cast<int>(v * (1 << kShift)); }

// A gray with a slight tint (most things in a gym or lab), sometimes a moderately coloured one.
cv::Vec3d MutedColor(cv::RNG& rng, double lo, double hi) {
  const double gray = rng.uniform(lo, hi);
  const double saturation = rng.uniform(0.0, 1.0) < 0.7 ? 0.06 : 0.3;
  cv::Vec3d c;
  for (int k = 0; k < 3; ++k) {
    c[k] = std::clamp(gray * (1.0 + rng.uniform(-saturation, saturation)), 0.0, 1.0);
  }
  return c;
}

void DrawWheelRim(const Circle& rim, cv::RNG& rng, cv::Mat* canvas) {
  const cv::Point centre = Fixed(rim.cx, rim.cy);
  const double tyre = std::max(3.0, 0.06 * rim.r);
  cv::circle(*canvas, centre, FixedLength(rim.r + 0.5 * tyre), Reflectance255({0.06, 0.06, 0.07}),
             static_cast<int>(std::round(tyre)), cv::LINE_AA, kShift);
  cv::circle(*canvas, centre, FixedLength(rim.r - 1.0), Reflectance255({0.52, 0.53, 0.55}),
             std::max(2, static_cast<int>(std::round(0.02 * rim.r))), cv::LINE_AA, kShift);
  // The push rim the athlete grips, slightly inside the wheel.
  cv::circle(*canvas, centre, FixedLength(0.88 * rim.r), Reflectance255({0.45, 0.46, 0.47}),
             std::max(2, static_cast<int>(std::round(0.025 * rim.r))), cv::LINE_AA, kShift);
  const int spokes = 12 + 2 * rng.uniform(0, 7);
  const double phase = rng.uniform(0.0, 2.0 * kPi);
  for (int s = 0; s < spokes; ++s) {
    const double a = phase + 2.0 * kPi * s / spokes;
    const double b = a + 0.25;  // tangential lacing
    cv::line(*canvas,
             Fixed(rim.cx + 0.08 * rim.r * std::cos(a), rim.cy + 0.08 * rim.r * std::sin(a)),
             Fixed(rim.cx + 0.97 * rim.r * std::cos(b), rim.cy + 0.97 * rim.r * std::sin(b)),
             Reflectance255({0.40, 0.41, 0.42}), 1, cv::LINE_AA, kShift);
  }
  cv::circle(*canvas, centre, FixedLength(std::max(3.0, 0.09 * rim.r)),
             Reflectance255({0.35, 0.35, 0.36}), cv::FILLED, cv::LINE_AA, kShift);
}

// Multi-octave value noise in [-1, 1]: smooth blotches plus fine grain, like painted walls,
// floor mats and concrete.
cv::Mat Texture(cv::Size size, cv::RNG& rng) {
  cv::Mat sum = cv::Mat::zeros(size, CV_32F);
  const std::array<int, 4> cells{96, 32, 8, 2};
  const std::array<double, 4> weights{0.45, 0.3, 0.15, 0.1};
  for (std::size_t o = 0; o < cells.size(); ++o) {
    cv::Mat coarse(size.height / cells[o] + 3, size.width / cells[o] + 3, CV_32F);
    rng.fill(coarse, cv::RNG::UNIFORM, -1.0, 1.0);
    cv::Mat fine;
    cv::resize(coarse, fine, cv::Size(coarse.cols * cells[o], coarse.rows * cells[o]), 0, 0,
               cv::INTER_CUBIC);
    sum += fine(cv::Rect(0, 0, size.width, size.height)) * weights[o];
  }
  return sum;
}

struct StaticBall {
  Circle circle;
  Material material;
};

}  // namespace

cv::Mat RenderBackground(const SceneOptions& options) {
  const cv::Size size = options.frame_size;
  const Light light = MakeLight(options.lighting);
  const ClutterOptions& clutter = options.clutter;
  cv::Mat radiance;
  if (!clutter.enabled) {
    radiance.create(size, CV_32FC3);
    radiance.setTo(cv::Scalar(clutter.base_bgr * (light.FlatFactor() * light.brightness)));
    return radiance;
  }
  cv::RNG rng(Hash(options.seed, 0xBAC6u));
  // Reflectance canvas: a wall above, a floor below the horizon.
  cv::Mat canvas(size, CV_8UC3);
  const int horizon = static_cast<int>(size.height * rng.uniform(0.55, 0.8));
  const cv::Vec3d floor = clutter.base_bgr * rng.uniform(0.6, 0.9) + cv::Vec3d(0.0, 0.01, 0.03);
  canvas.rowRange(0, horizon).setTo(Reflectance255(clutter.base_bgr));
  canvas.rowRange(horizon, size.height).setTo(Reflectance255(floor));
  for (int i = 0; i < clutter.rectangle_count; ++i) {
    const double w = rng.uniform(15.0, 0.3 * size.width);
    const double h = rng.uniform(15.0, 0.4 * size.height);
    const cv::RotatedRect rect(cv::Point2f(rng.uniform(0.0f, static_cast<float>(size.width)),
                                           rng.uniform(0.0f, static_cast<float>(size.height))),
                               cv::Size2f(static_cast<float>(w), static_cast<float>(h)),
                               rng.uniform(0.0f, 1.0f) < 0.6 ? 0.0f : rng.uniform(-30.0f, 30.0f));
    cv::Point2f corners[4];
    rect.points(corners);
    std::vector<cv::Point> poly;
    for (const cv::Point2f& p : corners) poly.push_back(Fixed(p.x, p.y));
    cv::fillConvexPoly(canvas, poly, Reflectance255(MutedColor(rng, 0.05, 0.5)), cv::LINE_AA,
                       kShift);
    if (rng.uniform(0.0, 1.0) < 0.5) {
      cv::polylines(canvas, poly, true, Reflectance255(MutedColor(rng, 0.05, 0.6)), 2, cv::LINE_AA,
                    kShift);
    }
  }
  for (int i = 0; i < clutter.line_count; ++i) {
    const double x0 = rng.uniform(-0.2, 1.2) * size.width;
    const double y0 = rng.uniform(-0.2, 1.2) * size.height;
    const double angle = rng.uniform(0.0, kPi);
    const double len = rng.uniform(0.2, 1.2) * size.width;
    cv::line(canvas, Fixed(x0, y0), Fixed(x0 + len * std::cos(angle), y0 + len * std::sin(angle)),
             Reflectance255(MutedColor(rng, 0.03, 0.6)), rng.uniform(1, 5), cv::LINE_AA, kShift);
  }
  std::vector<Circle> rims = clutter.wheel_rims;
  for (int i = 0; i < clutter.ring_count; ++i) {
    rims.push_back(Circle{rng.uniform(0.0, 1.0) * size.width, rng.uniform(0.0, 1.0) * size.height,
                          rng.uniform(40.0, 0.4 * size.height)});
  }
  for (const Circle& rim : rims) DrawWheelRim(rim, rng, &canvas);

  // Static balls and bolts, partly next to the markers' paths so detectors meet look-alikes.
  std::vector<StaticBall> balls;
  for (int i = 0; i < clutter.ball_count; ++i) {
    const bool gray = rng.uniform(0.0, 1.0) < 0.6;
    balls.push_back({Circle{rng.uniform(0.0, 1.0) * size.width, rng.uniform(0.0, 1.0) * size.height,
                            rng.uniform(4.0, 35.0)},
                     Material{gray ? MutedColor(rng, 0.3, 0.85) : MutedColor(rng, 0.2, 0.7),
                              rng.uniform(0.1, 0.6), rng.uniform(8.0, 60.0), rng.uniform(0.0, 0.3),
                              static_cast<std::uint64_t>(i) + 1000u}});
  }
  for (int i = 0; i < clutter.bolt_count; ++i) {
    balls.push_back(
        {Circle{rng.uniform(0.0, 1.0) * size.width, rng.uniform(0.0, 1.0) * size.height,
                rng.uniform(1.5, 5.0)},
         Material{MutedColor(rng, 0.55, 0.9), rng.uniform(0.4, 1.0), rng.uniform(20.0, 80.0)}});
  }
  const double duration_s = options.frame_count / options.fps;
  for (int i = 0; i < clutter.near_marker_distractors && !options.markers.empty(); ++i) {
    const MarkerSpec& marker = options.markers[static_cast<std::size_t>(
        rng.uniform(0, static_cast<int>(options.markers.size())))];
    const Circle at = marker.At(rng.uniform(0.0, duration_s));
    const double angle = rng.uniform(0.0, 2.0 * kPi);
    const double dist = at.r * rng.uniform(1.8, 4.5);
    const Circle place{at.cx + dist * std::cos(angle), at.cy + dist * std::sin(angle), at.r};
    const int kind = rng.uniform(0, 3);
    if (kind == 0) {
      balls.push_back({Circle{place.cx, place.cy, std::max(1.5, at.r * rng.uniform(0.2, 0.45))},
                       Material{MutedColor(rng, 0.55, 0.9), rng.uniform(0.4, 1.0), 40.0}});
    } else if (kind == 1) {
      Material look_alike = MaterialOf(marker);
      for (int k = 0; k < 3; ++k) {
        look_alike.albedo[k] =
            std::clamp(look_alike.albedo[k] + rng.uniform(-0.15, 0.15), 0.0, 1.0);
      }
      balls.push_back({Circle{place.cx, place.cy, at.r * rng.uniform(0.6, 1.4)}, look_alike});
    } else {
      cv::circle(canvas, Fixed(place.cx, place.cy), FixedLength(at.r * rng.uniform(1.0, 2.2)),
                 Reflectance255(MutedColor(rng, 0.35, 0.8)), rng.uniform(2, 4), cv::LINE_AA,
                 kShift);
    }
  }

  canvas.convertTo(radiance, CV_32FC3, 1.0 / 255.0);
  // Texture modulates reflectance (mostly luminance, a little chroma); an uneven light pool
  // makes the frame brighter near the lamp than in the corners.
  const cv::Mat texture = Texture(size, rng);
  const cv::Mat chroma = Texture(size, rng);
  const double lamp_x = rng.uniform(0.2, 0.8) * size.width;
  const double lamp_y = rng.uniform(-0.2, 0.4) * size.height;
  const double lamp_sigma = 0.7 * size.width;
  const float flat = static_cast<float>(light.FlatFactor() * light.brightness);
  const float amp = static_cast<float>(clutter.texture_amplitude);
  for (int y = 0; y < size.height; ++y) {
    cv::Vec3f* row = radiance.ptr<cv::Vec3f>(y);
    const float* tex = texture.ptr<float>(y);
    const float* chr = chroma.ptr<float>(y);
    for (int x = 0; x < size.width; ++x) {
      const double d2 = (x - lamp_x) * (x - lamp_x) + (y - lamp_y) * (y - lamp_y);
      const float pool =
          static_cast<float>(0.7 + 0.45 * std::exp(-d2 / (2.0 * lamp_sigma * lamp_sigma)));
      const float t = amp * tex[x];
      const float c = 0.1f * amp * chr[x];
      cv::Vec3f v = row[x];
      v[0] = std::max(0.0f, v[0] + t + c);
      v[1] = std::max(0.0f, v[1] + t);
      v[2] = std::max(0.0f, v[2] + t - c);
      row[x] = v * (flat * pool);
    }
  }
  Accumulator acc;
  for (const StaticBall& ball : balls) {
    if (options.lighting.contact_shadow)
      ApplyContactShadow(ball.circle, options.lighting, light, &radiance);
    const cv::Rect box = CircleBox(ball.circle, 1.0) & cv::Rect(0, 0, size.width, size.height);
    if (box.empty()) continue;
    acc.Reset(box);
    AccumulateSphere(ball.circle, ball.material, light, &acc);
    acc.CompositeOnto(&radiance, 1);
  }
  if (options.camera.optical_blur_sigma_px > 0.0) {
    cv::GaussianBlur(radiance, radiance, cv::Size(), options.camera.optical_blur_sigma_px,
                     options.camera.optical_blur_sigma_px, cv::BORDER_REPLICATE);
  }
  return radiance;
}

void RenderFrame(const SceneOptions& options, const cv::Mat& background,
                 std::uint64_t background_id, int frame_index, double mid_exposure_s, cv::Mat* bgr,
                 std::vector<GroundTruthRow>* truth) {
  // The working frame keeps the background between calls; only what the last frame drew over
  // is restored, which saves a full-frame copy per frame.
  thread_local std::uint64_t radiance_background_id = 0;
  thread_local cv::Mat radiance;
  thread_local std::vector<cv::Rect> dirty;
  thread_local Accumulator acc;
  thread_local std::vector<cv::Rect> touched;
  thread_local std::vector<Circle> circles;
  if (radiance_background_id != background_id || radiance.size() != background.size()) {
    background.copyTo(radiance);
    radiance_background_id = background_id;
  } else {
    for (const cv::Rect& r : dirty) background(r).copyTo(radiance(r));
  }
  dirty.clear();
  touched.clear();
  const Light light = MakeLight(options.lighting);
  const double t = mid_exposure_s;

  circles.clear();
  for (const MarkerSpec& marker : options.markers) circles.push_back(marker.At(t));
  // Limbs are blurred over the exposure like the markers they join, with a coarser time step:
  // their edges are long and soft, and they cover many pixels.
  constexpr double kLimbBlurStepPx = 1.5;
  const double exposure_s = options.camera.exposure_s;
  std::uint64_t limb_seed = Hash(options.seed, 0x11B5ull);
  const cv::Rect image(0, 0, radiance.cols, radiance.rows);
  for (const LimbSpec& limb : options.limbs) {
    ++limb_seed;
    auto end_at = [&](int id, double time_s) {
      for (const MarkerSpec& marker : options.markers) {
        if (marker.id == id) {
          const Circle c = marker.At(time_s);
          return cv::Point2d(c.cx, c.cy);
        }
      }
      return cv::Point2d(0.0, 0.0);
    };
    auto capsule_at = [&](double time_s) {
      const cv::Point2d a = end_at(limb.from_marker_id, time_s);
      const cv::Point2d b =
          limb.to_marker_id >= 0 ? end_at(limb.to_marker_id, time_s) : limb.to_point_px;
      return Capsule{a, b, 0.5 * limb.width_px};
    };
    const Capsule first = capsule_at(t - 0.5 * exposure_s);
    const Capsule last = capsule_at(t + 0.5 * exposure_s);
    const double travel_px = std::max(cv::norm(last.a - first.a), cv::norm(last.b - first.b));
    int samples = 1;
    if (options.camera.motion_blur && exposure_s > 0.0) {
      samples = std::clamp(1 + static_cast<int>(std::ceil(travel_px / kLimbBlurStepPx)), 1,
                           options.camera.blur_subsamples);
    }
    const cv::Rect box = (CapsuleBox(first) | CapsuleBox(last)) & image;
    if (box.empty()) continue;
    acc.Reset(box);
    for (int i = 0; i < samples; ++i) {
      AccumulateLimb(capsule_at(SampleTime(t, exposure_s, i, samples)), limb.color_bgr, limb_seed,
                     light, &acc);
    }
    acc.CompositeOnto(&radiance, samples);
    touched.push_back(box);
  }
  for (const MarkerSpec& ball : options.distractor_balls) {
    const cv::Rect box = DrawMovingSphere(ball, t, options, light, &acc, &radiance);
    if (!box.empty()) touched.push_back(box);
  }
  for (const MarkerSpec& marker : options.markers) {
    const cv::Rect box = DrawMovingSphere(marker, t, options, light, &acc, &radiance);
    if (!box.empty()) touched.push_back(box);
  }
  for (const OccluderSpec& occluder : options.occluders) {
    const cv::Rect box = DrawOccluder(occluder, t, options, light, &acc, &radiance);
    if (!box.empty()) touched.push_back(box);
  }
  ApplyOpticalBlur(options.camera.optical_blur_sigma_px, &touched, &radiance, &dirty);
  bgr->create(options.frame_size, CV_8UC3);
  ApplyCamera(options, frame_index, t, radiance, bgr);

  if (truth != nullptr) {
    truth->clear();
    for (std::size_t i = 0; i < options.markers.size(); ++i) {
      GroundTruthRow row;
      row.frame = frame_index;
      row.id = options.markers[i].id;
      row.circle = circles[i];
      row.visible = VisibleShare(options, circles, i, t);
      truth->push_back(row);
    }
  }
}

}  // namespace sphere::synth::internal
