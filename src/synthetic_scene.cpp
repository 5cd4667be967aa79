// Renderer of synthetic marker sequences. See include/sphere/synthetic_scene.hpp.
//
// Radiance is kept in float BGR where 1.0 maps to 255 DN at gain 1; the camera model (flicker,
// gain, shot + read noise, 8-bit clipping) is applied last, so every effect composes in linear
// light as it does in a real sensor.
#include "sphere/synthetic_scene.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <set>
#include <sstream>
#include <stdexcept>
#include <utility>

#include <opencv2/imgproc.hpp>

#include "synthetic_render.hpp"

namespace sphere::synth {
namespace {

constexpr double kMinRadiusPx = 0.5;

template <typename T>
std::string Str(const T& value) {
  std::ostringstream out;
  out << value;
  return out.str();
}

[[noreturn]] void Fail(const std::string& field, const std::string& value,
                       const std::string& rule) {
  throw std::invalid_argument("SceneOptions." + field + " is " + value + "; it must be " + rule +
                              ".");
}

void CheckRange(const std::string& field, double value, double lo, double hi) {
  if (!(value >= lo && value <= hi)) {
    Fail(field, Str(value), "in [" + Str(lo) + ", " + Str(hi) + "]");
  }
}

void CheckColor(const std::string& field, const cv::Vec3d& color) {
  for (int c = 0; c < 3; ++c) {
    if (!(color[c] >= 0.0 && color[c] <= 1.0)) {
      Fail(field, "(" + Str(color[0]) + ", " + Str(color[1]) + ", " + Str(color[2]) + ")",
           "a reflectance with each channel in [0, 1]");
    }
  }
}

void ValidateMarker(const std::string& field, const MarkerSpec& marker, double duration_s) {
  CheckColor(field + ".albedo_bgr", marker.albedo_bgr);
  CheckRange(field + ".specular", marker.specular, 0.0, 2.0);
  CheckRange(field + ".shininess", marker.shininess, 1.0, 500.0);
  CheckRange(field + ".surface_texture", marker.surface_texture, 0.0, 0.5);
  if (marker.motion == MotionKind::kLinear) {
    if (!(marker.start.r > 0.0)) Fail(field + ".start.r", Str(marker.start.r), "> 0");
    if (!std::isfinite(marker.start.cx) || !std::isfinite(marker.start.cy)) {
      Fail(field + ".start", "(" + Str(marker.start.cx) + ", " + Str(marker.start.cy) + ")",
           "finite");
    }
    const double end_r = marker.start.r + marker.radius_rate_px_per_s * duration_s;
    if (!(end_r >= kMinRadiusPx)) {
      Fail(field + ".radius_rate_px_per_s", Str(marker.radius_rate_px_per_s),
           "such that the radius stays >= 0.5 px over the clip (it reaches " + Str(end_r) + ")");
    }
    return;
  }
  if (marker.keyframes.empty()) Fail(field + ".keyframes", "empty", "non-empty for kKeyframes");
  for (std::size_t i = 0; i < marker.keyframes.size(); ++i) {
    const Keyframe& key = marker.keyframes[i];
    const std::string key_field = field + ".keyframes[" + Str(i) + "]";
    if (!(key.circle.r >= kMinRadiusPx)) Fail(key_field + ".circle.r", Str(key.circle.r), ">= 0.5");
    if (!std::isfinite(key.circle.cx) || !std::isfinite(key.circle.cy)) {
      Fail(key_field + ".circle", "not finite", "finite");
    }
    if (!(key.time_s >= 0.0) || (i > 0 && !(key.time_s > marker.keyframes[i - 1].time_s))) {
      Fail(key_field + ".time_s", Str(key.time_s), ">= 0 and strictly increasing");
    }
  }
}

// Hermite tangent of a uniform-in-time Catmull-Rom spline at keyframe i, per unit of segment
// [i, i+1] parameter (so the curve passes through every key with continuous velocity).
double Tangent(const std::vector<Keyframe>& keys, std::size_t i, double (*get)(const Keyframe&),
               double segment_s) {
  const std::size_t last = keys.size() - 1;
  const std::size_t prev = i == 0 ? 0 : i - 1;
  const std::size_t next = i == last ? last : i + 1;
  const double span_s = keys[next].time_s - keys[prev].time_s;
  if (span_s <= 0.0) return 0.0;
  return (get(keys[next]) - get(keys[prev])) / span_s * segment_s;
}

double GetX(const Keyframe& k) { return k.circle.cx; }
double GetY(const Keyframe& k) { return k.circle.cy; }
double GetR(const Keyframe& k) { return k.circle.r; }

}  // namespace

const char* ToString(MotionKind kind) {
  switch (kind) {
    case MotionKind::kLinear:
      return "linear";
    case MotionKind::kKeyframes:
      return "keyframes";
  }
  return "linear";
}

std::optional<MotionKind> MotionKindFromString(std::string_view text) {
  if (text == "linear") return MotionKind::kLinear;
  if (text == "keyframes") return MotionKind::kKeyframes;
  return std::nullopt;
}

const char* ToString(Interpolation interpolation) {
  switch (interpolation) {
    case Interpolation::kLinear:
      return "linear";
    case Interpolation::kSmooth:
      return "smooth";
  }
  return "linear";
}

std::optional<Interpolation> InterpolationFromString(std::string_view text) {
  if (text == "linear") return Interpolation::kLinear;
  if (text == "smooth") return Interpolation::kSmooth;
  return std::nullopt;
}

const char* ToString(Codec codec) {
  switch (codec) {
    case Codec::kH264:
      return "h264";
    case Codec::kLossless:
      return "lossless";
  }
  return "h264";
}

std::optional<Codec> CodecFromString(std::string_view text) {
  if (text == "h264") return Codec::kH264;
  if (text == "lossless") return Codec::kLossless;
  return std::nullopt;
}

Circle MarkerSpec::At(double t_s) const {
  if (motion == MotionKind::kLinear) {
    return Circle{start.cx + velocity_px_per_s.x * t_s, start.cy + velocity_px_per_s.y * t_s,
                  std::max(kMinRadiusPx, start.r + radius_rate_px_per_s * t_s)};
  }
  const std::vector<Keyframe>& keys = keyframes;
  if (keys.empty()) return start;
  if (t_s < 0.0 && keys.size() > 1 && keys.front().time_s <= 0.0) {
    // Only frame 0's exposure reaches before the clip: the marker was already moving then. Held
    // still, it drew frame 0's ball ~speed x exposure / 8 ahead of its ground truth (0.6 px at
    // 10 px/frame), the one frame whose truth initialises the trackers.
    const double segment_s = keys[1].time_s - keys[0].time_s;
    const double dt_s = t_s - keys[0].time_s;
    const Circle& k0 = keys[0].circle;
    return Circle{
        k0.cx + Tangent(keys, 0, GetX, segment_s) / segment_s * dt_s,
        k0.cy + Tangent(keys, 0, GetY, segment_s) / segment_s * dt_s,
        std::max(kMinRadiusPx, k0.r + Tangent(keys, 0, GetR, segment_s) / segment_s * dt_s)};
  }
  if (t_s <= keys.front().time_s) return keys.front().circle;
  if (t_s >= keys.back().time_s) return keys.back().circle;
  const auto upper = std::upper_bound(keys.begin(), keys.end(), t_s,
                                      [](double t, const Keyframe& k) { return t < k.time_s; });
  const std::size_t i1 = static_cast<std::size_t>(upper - keys.begin());
  const std::size_t i0 = i1 - 1;
  const double segment_s = keys[i1].time_s - keys[i0].time_s;
  const double u = (t_s - keys[i0].time_s) / segment_s;
  if (interpolation == Interpolation::kLinear) {
    const Circle& a = keys[i0].circle;
    const Circle& b = keys[i1].circle;
    return Circle{a.cx + (b.cx - a.cx) * u, a.cy + (b.cy - a.cy) * u, a.r + (b.r - a.r) * u};
  }
  const double u2 = u * u;
  const double u3 = u2 * u;
  const double h00 = 2 * u3 - 3 * u2 + 1;
  const double h10 = u3 - 2 * u2 + u;
  const double h01 = -2 * u3 + 3 * u2;
  const double h11 = u3 - u2;
  auto hermite = [&](double (*get)(const Keyframe&)) {
    return h00 * get(keys[i0]) + h10 * Tangent(keys, i0, get, segment_s) + h01 * get(keys[i1]) +
           h11 * Tangent(keys, i1, get, segment_s);
  };
  return Circle{hermite(GetX), hermite(GetY), std::max(kMinRadiusPx, hermite(GetR))};
}

MarkerSpec MarkerSpec::Static(int id, Circle circle) { return Linear(id, circle, {0.0, 0.0}); }

MarkerSpec MarkerSpec::Linear(int id, Circle start, cv::Point2d velocity_px_per_s,
                              double radius_rate_px_per_s) {
  MarkerSpec marker;
  marker.id = id;
  marker.motion = MotionKind::kLinear;
  marker.start = start;
  marker.velocity_px_per_s = velocity_px_per_s;
  marker.radius_rate_px_per_s = radius_rate_px_per_s;
  return marker;
}

MarkerSpec MarkerSpec::Approach(int id, Circle start, double end_radius_px, double duration_s) {
  // Radius is inversely proportional to depth; depth changes linearly in time.
  constexpr double kKeyStep_s = 1.0 / 120.0;
  std::vector<Keyframe> keys;
  const int steps = std::max(1, static_cast<int>(std::ceil(duration_s / kKeyStep_s)));
  const double inv_start = 1.0 / start.r;
  const double inv_end = 1.0 / std::max(end_radius_px, kMinRadiusPx);
  for (int i = 0; i <= steps; ++i) {
    const double f = static_cast<double>(i) / steps;
    keys.push_back(Keyframe{
        f * duration_s, Circle{start.cx, start.cy, 1.0 / (inv_start + (inv_end - inv_start) * f)}});
  }
  MarkerSpec marker = FromKeyframes(id, std::move(keys), Interpolation::kSmooth);
  marker.start = start;
  return marker;
}

MarkerSpec MarkerSpec::FromKeyframes(int id, std::vector<Keyframe> keyframes,
                                     Interpolation interpolation) {
  MarkerSpec marker;
  marker.id = id;
  marker.motion = MotionKind::kKeyframes;
  if (!keyframes.empty()) marker.start = keyframes.front().circle;
  marker.keyframes = std::move(keyframes);
  marker.interpolation = interpolation;
  return marker;
}

void SceneOptions::Validate() const {
  if (frame_size.width < 16 || frame_size.width > 8192 || frame_size.height < 16 ||
      frame_size.height > 8192) {
    Fail("frame_size", Str(frame_size.width) + "x" + Str(frame_size.height),
         "between 16 and 8192 px on each side");
  }
  CheckRange("fps", fps, 1.0, 10000.0);
  if (frame_count < 1) Fail("frame_count", Str(frame_count), ">= 1");
  const double duration_s = frame_count / fps;
  std::set<int> ids;
  for (std::size_t i = 0; i < markers.size(); ++i) {
    ValidateMarker("markers[" + Str(i) + "]", markers[i], duration_s);
    if (!ids.insert(markers[i].id).second) {
      Fail("markers[" + Str(i) + "].id", Str(markers[i].id), "unique among markers");
    }
  }
  for (std::size_t i = 0; i < distractor_balls.size(); ++i) {
    ValidateMarker("distractor_balls[" + Str(i) + "]", distractor_balls[i], duration_s);
  }
  for (std::size_t i = 0; i < occluders.size(); ++i) {
    const std::string field = "occluders[" + Str(i) + "]";
    if (!(occluders[i].size_px.width > 0.0) || !(occluders[i].size_px.height > 0.0)) {
      Fail(field + ".size_px",
           Str(occluders[i].size_px.width) + "x" + Str(occluders[i].size_px.height),
           "> 0 in both dimensions");
    }
    CheckColor(field + ".color_bgr", occluders[i].color_bgr);
  }
  const cv::Vec3d& dir = lighting.direction;
  if (!(cv::norm(dir) > 1e-9)) Fail("lighting.direction", "(0, 0, 0)", "a non-zero vector");
  CheckRange("lighting.ambient", lighting.ambient, 0.0, 1.0);
  CheckRange("lighting.diffuse", lighting.diffuse, 0.0, 2.0);
  CheckRange("lighting.shadow_strength", lighting.shadow_strength, 0.0, 1.0);
  CheckRange("lighting.shadow_offset", lighting.shadow_offset, 0.0, 2.0);
  CheckRange("lighting.scene_brightness", lighting.scene_brightness, 0.05, 4.0);
  CheckRange("camera.exposure_s", camera.exposure_s, 0.0, 1.0 / fps);
  if (camera.blur_subsamples < 1 || camera.blur_subsamples > 64) {
    Fail("camera.blur_subsamples", Str(camera.blur_subsamples), "in [1, 64]");
  }
  CheckRange("camera.optical_blur_sigma_px", camera.optical_blur_sigma_px, 0.0, 3.0);
  if (!(camera.electrons_per_dn > 0.0) || !std::isfinite(camera.electrons_per_dn)) {
    Fail("camera.electrons_per_dn", Str(camera.electrons_per_dn), "> 0");
  }
  CheckRange("camera.read_noise_dn", camera.read_noise_dn, 0.0, 50.0);
  CheckRange("flicker.mains_hz", flicker.mains_hz, 40.0, 70.0);
  CheckRange("flicker.depth", flicker.depth, 0.0, 0.9);
  if (!std::isfinite(flicker.phase_rad))
    Fail("flicker.phase_rad", Str(flicker.phase_rad), "finite");
  CheckRange("gain", gain, 0.05, 4.0);
  if (gain_end) CheckRange("gain_end", *gain_end, 0.05, 4.0);
  CheckColor("clutter.base_bgr", clutter.base_bgr);
  CheckRange("clutter.texture_amplitude", clutter.texture_amplitude, 0.0, 0.5);
  auto check_count = [](const std::string& field, int value, int hi) {
    if (value < 0 || value > hi) Fail(field, Str(value), "in [0, " + Str(hi) + "]");
  };
  check_count("clutter.line_count", clutter.line_count, 200);
  check_count("clutter.rectangle_count", clutter.rectangle_count, 200);
  check_count("clutter.bolt_count", clutter.bolt_count, 500);
  check_count("clutter.ball_count", clutter.ball_count, 200);
  check_count("clutter.ring_count", clutter.ring_count, 20);
  check_count("clutter.near_marker_distractors", clutter.near_marker_distractors, 500);
  for (std::size_t i = 0; i < clutter.wheel_rims.size(); ++i) {
    if (!(clutter.wheel_rims[i].r > 0.0)) {
      Fail("clutter.wheel_rims[" + Str(i) + "].r", Str(clutter.wheel_rims[i].r), "> 0");
    }
  }
  for (std::size_t i = 0; i < limbs.size(); ++i) {
    const std::string field = "limbs[" + Str(i) + "]";
    if (ids.count(limbs[i].from_marker_id) == 0) {
      Fail(field + ".from_marker_id", Str(limbs[i].from_marker_id), "the id of a marker");
    }
    if (limbs[i].to_marker_id >= 0 && ids.count(limbs[i].to_marker_id) == 0) {
      Fail(field + ".to_marker_id", Str(limbs[i].to_marker_id),
           "the id of a marker, or negative to use to_point_px");
    }
    if (!(limbs[i].width_px > 0.0)) Fail(field + ".width_px", Str(limbs[i].width_px), "> 0");
    CheckColor(field + ".color_bgr", limbs[i].color_bgr);
  }
}

void DisableEffects(SceneOptions* options) {
  options->lighting.shading = false;
  options->lighting.specular = false;
  options->lighting.contact_shadow = false;
  options->camera.motion_blur = false;
  options->camera.optical_blur_sigma_px = 0.0;
  options->camera.noise = false;
  options->flicker.enabled = false;
  options->clutter.enabled = false;
  options->gain = 1.0;
  options->gain_end.reset();
  for (MarkerSpec& marker : options->markers) marker.surface_texture = 0.0;
  for (MarkerSpec& ball : options->distractor_balls) ball.surface_texture = 0.0;
}

SceneRenderer::SceneRenderer(SceneOptions options) : options_(std::move(options)) {
  options_.Validate();
  static std::atomic<std::uint64_t> next_id{1};
  background_id_ = next_id++;
  background_ = internal::RenderBackground(options_);
}

double SceneRenderer::FrameTime(int frame_index) const { return frame_index / options_.fps; }

void SceneRenderer::Render(int frame_index, cv::Mat* bgr,
                           std::vector<GroundTruthRow>* truth) const {
  internal::RenderFrame(options_, background_, background_id_, frame_index, FrameTime(frame_index),
                        bgr, truth);
}

}  // namespace sphere::synth
