// Named scenario presets for the synthetic renderer. Each is named after what it tests.
#include <algorithm>
#include <cmath>
#include <functional>
#include <stdexcept>
#include <string>

#include "sphere/synthetic_scene.hpp"

namespace sphere::synth {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kKeyStep_s = 1.0 / 120.0;

double Ease(double u) { return u * u * (3.0 - 2.0 * u); }

// Samples f(t) into smooth keyframes covering the clip plus a margin, so the motion is defined
// (and ground truth exact) whatever frame_count is.
MarkerSpec SampledMarker(int id, double duration_s, const std::function<Circle(double)>& f,
                         double step_s = kKeyStep_s) {
  std::vector<Keyframe> keys;
  const int steps = static_cast<int>(std::ceil((duration_s + 0.1) / step_s));
  keys.reserve(static_cast<std::size_t>(steps) + 1);
  for (int i = 0; i <= steps; ++i) keys.push_back(Keyframe{i * step_s, f(i * step_s)});
  return MarkerSpec::FromKeyframes(id, std::move(keys), Interpolation::kSmooth);
}

double Duration(int frame_count, double fps) { return frame_count / fps; }

// Elbow of a two-link arm (upper arm, forearm) reaching from shoulder to wrist, bent backwards
// as a seated pusher's elbow is.
cv::Point2d Elbow(const cv::Point2d& shoulder, const cv::Point2d& wrist, double upper_px,
                  double fore_px) {
  const cv::Point2d sw = wrist - shoulder;
  const double d = std::clamp(std::hypot(sw.x, sw.y), std::abs(upper_px - fore_px) + 1.0,
                              upper_px + fore_px - 1.0);
  const cv::Point2d dir = sw * (1.0 / std::max(std::hypot(sw.x, sw.y), 1e-9));
  const double a = (upper_px * upper_px - fore_px * fore_px + d * d) / (2.0 * d);
  const double h = std::sqrt(std::max(0.0, upper_px * upper_px - a * a));
  const cv::Point2d base = shoulder + dir * a;
  const cv::Point2d perp(-dir.y, dir.x);
  // Always on the same side of the shoulder-wrist line (behind and below it for a wrist
  // below the shoulder), so the elbow never flips between the two solutions.
  const cv::Point2d planar = base + perp * h;
  // The real upper arm also swings out of the image plane (shoulder abduction), so its image
  // sweeps a smaller angle than planar inverse kinematics gives and the forearm foreshortens:
  // compress the upper arm's angle towards its mean (down and back).
  constexpr double kMeanAngle = 1.85;  // rad, image angle of the upper arm at mid-cycle
  constexpr double kSwingShare = 0.55;
  const double planar_angle = std::atan2(planar.y - shoulder.y, planar.x - shoulder.x);
  const double angle = kMeanAngle + kSwingShare * (planar_angle - kMeanAngle);
  return shoulder + cv::Point2d(std::cos(angle), std::sin(angle)) * upper_px;
}

// Six markers (ids 0..5: left/right shoulder, elbow, wrist) of a wheelchair athlete seen from
// the side, pushing to the right at about one cycle per second. The far-side arm (odd ids) is
// offset, smaller and drawn first, so the near arm may hide it.
SceneOptions AthleteOptions(int frame_count, std::uint64_t seed) {
  SceneOptions o;
  o.frame_count = frame_count;
  o.seed = seed;
  cv::RNG rng(seed * 7919u + 17u);
  const double duration_s = Duration(frame_count, o.fps);
  const double cycle_hz = rng.uniform(0.85, 1.15);
  const double push_share = rng.uniform(0.35, 0.45);
  const cv::Point2d hub(rng.uniform(400.0, 460.0), rng.uniform(320.0, 345.0));
  const double wheel_r = rng.uniform(140.0, 160.0);
  const double hand_r = 0.88 * wheel_r;
  const cv::Point2d shoulder0(hub.x - rng.uniform(50.0, 80.0), hub.y - rng.uniform(225.0, 245.0));
  const double upper_px = rng.uniform(135.0, 150.0);
  const double fore_px = rng.uniform(120.0, 135.0);
  const double start_deg = rng.uniform(-50.0, -35.0);
  const double end_deg = rng.uniform(55.0, 70.0);
  const double marker_r = rng.uniform(11.0, 13.0);

  auto phase_of = [=](double t, double lag) {
    const double p = (t + lag) * cycle_hz;
    return p - std::floor(p);
  };
  auto wrist_at = [=](double t, double lag) {
    const double p = phase_of(t, lag);
    double angle_deg;
    double radius = hand_r;
    if (p < push_share) {
      angle_deg = start_deg + (end_deg - start_deg) * Ease(p / push_share);
    } else {
      const double q = (p - push_share) / (1.0 - push_share);
      angle_deg = end_deg - (end_deg - start_deg) * Ease(q);
      radius = hand_r * (1.0 - 0.4 * std::sin(kPi * q));  // hand drops below the rim to return
    }
    const double a = angle_deg * kPi / 180.0;
    return cv::Point2d(hub.x + radius * std::sin(a), hub.y - radius * std::cos(a));
  };
  auto shoulder_at = [=](double t, double lag) {
    // The trunk leans forward during the push and back during recovery.
    const double p = phase_of(t, lag);
    const double lean = std::sin(2.0 * kPi * p - 0.5);
    return shoulder0 + cv::Point2d(10.0 * lean, 5.0 * lean);
  };
  // Far side: parallax shift and smaller (further away), slight lag between the arms.
  const cv::Point2d far_shift(rng.uniform(22.0, 34.0), rng.uniform(-16.0, -8.0));
  const double far_scale = 0.86;
  const double far_lag = rng.uniform(-0.03, 0.03);
  auto side = [&](int id, int joint, bool far) {
    const double lag = far ? far_lag : 0.0;
    const cv::Point2d shift = far ? far_shift : cv::Point2d(0.0, 0.0);
    const double r = marker_r * (far ? far_scale : 1.0) * (joint == 2 ? 0.95 : 1.0);
    return SampledMarker(id, duration_s, [=](double t) {
      const cv::Point2d s = shoulder_at(t, lag);
      const cv::Point2d w = wrist_at(t, lag);
      cv::Point2d p = joint == 0 ? s : joint == 2 ? w : Elbow(s, w, upper_px, fore_px);
      p += shift;
      // Small depth changes over the cycle change the apparent size a little.
      const double depth_wobble = 1.0 + 0.04 * std::sin(2.0 * kPi * phase_of(t, lag) + joint);
      return Circle{p.x, p.y, r * depth_wobble};
    });
  };
  // Draw order: far arm first.
  for (int joint = 0; joint < 3; ++joint) o.markers.push_back(side(2 * joint + 1, joint, true));
  for (int joint = 0; joint < 3; ++joint) o.markers.push_back(side(2 * joint, joint, false));
  for (MarkerSpec& m : o.markers) {
    const double gray = rng.uniform(0.55, 0.68);
    m.albedo_bgr = cv::Vec3d(gray + rng.uniform(-0.02, 0.02), gray, gray - rng.uniform(0.0, 0.03));
    // Matte plastic: a weak, broad highlight.
    m.specular = rng.uniform(0.08, 0.25);
    m.shininess = rng.uniform(6.0, 20.0);
    m.surface_texture = rng.uniform(0.03, 0.1);
  }
  // Clothing on the arms and trunk, under the markers.
  // A sports shirt: usually dark gray or navy, sometimes a lighter colour.
  const double cloth = rng.uniform(0.0, 1.0) < 0.6 ? rng.uniform(0.1, 0.2) : rng.uniform(0.2, 0.4);
  const cv::Vec3d shirt(cloth * rng.uniform(0.9, 1.4), cloth * rng.uniform(0.85, 1.1),
                        cloth * rng.uniform(0.8, 1.1));
  const cv::Vec3d far_shirt = shirt * 0.7;
  o.limbs.push_back(LimbSpec{1, 3, {}, 30.0, far_shirt});
  o.limbs.push_back(LimbSpec{3, 5, {}, 24.0, far_shirt});
  o.limbs.push_back(LimbSpec{0, -1, {shoulder0.x - 35.0, hub.y - 20.0}, 80.0, shirt * 0.9});
  o.limbs.push_back(LimbSpec{0, 2, {}, 34.0, shirt});
  o.limbs.push_back(LimbSpec{2, 4, {}, 27.0, shirt});
  // The head: a large ball of skin tone following the shoulders.
  MarkerSpec head = SampledMarker(
      -1, duration_s,
      [=](double t) {
        const cv::Point2d s = shoulder_at(t, 0.0);
        return Circle{s.x + 12.0, s.y - 70.0, 36.0};
      },
      1.0 / 30.0);
  head.albedo_bgr = cv::Vec3d(0.38, 0.47, 0.62);
  head.specular = 0.08;
  head.shininess = 8.0;
  o.distractor_balls.push_back(head);

  o.clutter.wheel_rims.push_back(
      Circle{hub.x + far_shift.x, hub.y + far_shift.y, wheel_r * far_scale});
  o.clutter.wheel_rims.push_back(Circle{hub.x, hub.y, wheel_r});
  o.clutter.ring_count = 0;
  const double wall = rng.uniform(0.16, 0.26);
  o.clutter.base_bgr =
      cv::Vec3d(wall * rng.uniform(0.92, 1.02), wall, wall * rng.uniform(1.0, 1.08));
  o.clutter.bolt_count = 12;
  o.clutter.ball_count = 3;
  o.clutter.line_count = 8;
  o.clutter.rectangle_count = 6;
  o.lighting.direction = cv::Vec3d(rng.uniform(-0.6, 0.2), rng.uniform(-0.8, -0.4), 0.7);
  // The camera's exposure is not locked to the mains: some clips alternate strongly, some less.
  o.flicker.phase_rad = rng.uniform(-0.7, 0.7);
  return o;
}

SceneOptions ApproachOptions(int frame_count, std::uint64_t seed) {
  SceneOptions o;
  o.frame_count = frame_count;
  o.seed = seed;
  cv::RNG rng(seed * 104729u + 3u);
  const double duration_s = Duration(frame_count, o.fps);
  const cv::Point2d from(rng.uniform(250.0, 600.0), rng.uniform(150.0, 330.0));
  const cv::Point2d to(o.frame_size.width * 0.5 + rng.uniform(-80.0, 80.0),
                       o.frame_size.height * 0.5 + rng.uniform(-40.0, 40.0));
  constexpr double kStartRadiusPx = 7.0;
  constexpr double kEndRadiusPx = 42.0;
  // Depth changes linearly; the radius follows 1 / depth.
  o.markers.push_back(SampledMarker(0, duration_s, [=](double t) {
    const double f = std::clamp(t / duration_s, 0.0, 1.0);
    const double r = 1.0 / (1.0 / kStartRadiusPx + (1.0 / kEndRadiusPx - 1.0 / kStartRadiusPx) * f);
    const cv::Point2d p = from + (to - from) * f;
    return Circle{p.x, p.y, r};
  }));
  o.clutter.ball_count = 5;
  o.clutter.ring_count = 2;
  return o;
}

// Markers wandering slowly while bars (arms, poles, passers-by) sweep in front of them.
SceneOptions OcclusionOptions(int frame_count, std::uint64_t seed) {
  SceneOptions o = AthleteOptions(frame_count, seed);
  cv::RNG rng(seed * 15485863u + 5u);
  const double duration_s = Duration(frame_count, o.fps);
  const double speed = rng.uniform(350.0, 600.0);
  const double spacing_px = rng.uniform(350.0, 500.0);
  const int count = static_cast<int>(std::ceil(duration_s * speed / spacing_px)) + 2;
  for (int k = 0; k < count; ++k) {
    OccluderSpec bar;
    const bool left_to_right = k % 2 == 0;
    const double lead = 60.0 + k * spacing_px;
    bar.start_px = cv::Point2d(left_to_right ? -lead : o.frame_size.width + lead,
                               o.frame_size.height * rng.uniform(0.3, 0.7));
    bar.velocity_px_per_s = cv::Point2d(left_to_right ? speed : -speed, rng.uniform(-40.0, 40.0));
    bar.size_px = cv::Size2d(rng.uniform(35.0, 90.0), rng.uniform(300.0, 700.0));
    bar.angle_deg = rng.uniform(-25.0, 25.0);
    const double g = rng.uniform(0.08, 0.45);
    bar.color_bgr = cv::Vec3d(g, g * rng.uniform(0.9, 1.1), g * rng.uniform(0.85, 1.15));
    for (int c = 0; c < 3; ++c) bar.color_bgr[c] = std::clamp(bar.color_bgr[c], 0.0, 1.0);
    o.occluders.push_back(bar);
  }
  return o;
}

// Markers on circles at >= 15 px/frame (18..24 px/frame) with a long motion-blur streak.
SceneOptions FastOptions(int frame_count, std::uint64_t seed) {
  SceneOptions o;
  o.frame_count = frame_count;
  o.seed = seed;
  cv::RNG rng(seed * 32452843u + 7u);
  const double duration_s = Duration(frame_count, o.fps);
  for (int id = 0; id < 3; ++id) {
    const double speed_px_per_frame = rng.uniform(18.0, 24.0);
    const double orbit_r = rng.uniform(70.0, 170.0);
    const cv::Point2d centre(rng.uniform(orbit_r + 20.0, o.frame_size.width - orbit_r - 20.0),
                             rng.uniform(std::min(orbit_r + 20.0, 240.0),
                                         std::max(o.frame_size.height - orbit_r - 20.0, 240.0)));
    const double omega = speed_px_per_frame * o.fps / orbit_r * (id % 2 == 0 ? 1.0 : -1.0);
    const double phase = rng.uniform(0.0, 2.0 * kPi);
    const double r = rng.uniform(9.0, 15.0);
    // Sampled finely: a circle from few keys would cut corners and slow down between keys.
    o.markers.push_back(SampledMarker(
        id, duration_s,
        [=](double t) {
          return Circle{centre.x + orbit_r * std::cos(omega * t + phase),
                        centre.y + orbit_r * std::sin(omega * t + phase), r};
        },
        1.0 / (4.0 * o.fps)));
  }
  return o;
}

// Markers that sweep beyond the frame edges and come back.
SceneOptions ExitsOptions(int frame_count, std::uint64_t seed) {
  SceneOptions o;
  o.frame_count = frame_count;
  o.seed = seed;
  cv::RNG rng(seed * 49979687u + 11u);
  const double duration_s = Duration(frame_count, o.fps);
  const double w = o.frame_size.width;
  const double h = o.frame_size.height;
  for (int id = 0; id < 3; ++id) {
    const double period_s = rng.uniform(1.2, 2.0);
    // Every marker starts in view (trackers are initialised from frame 0, as in OTB's
    // one-pass evaluation), then leaves and comes back.
    const double phase = rng.uniform(-0.45, 0.45) + (id % 2 == 0 ? 0.0 : kPi);
    const double r = rng.uniform(9.0, 14.0);
    const bool horizontal = id != 2;
    const double across = horizontal ? rng.uniform(0.25, 0.75) * h : rng.uniform(0.25, 0.75) * w;
    o.markers.push_back(SampledMarker(id, duration_s, [=](double t) {
      const double s = std::sin(2.0 * kPi * t / period_s + phase);
      const double wobble = 30.0 * std::sin(2.0 * kPi * t / (1.7 * period_s));
      if (horizontal) return Circle{0.5 * w + 0.72 * w * s, across + wobble, r};
      return Circle{across + wobble, 0.5 * h + 0.8 * h * s, r};
    }));
  }
  return o;
}

}  // namespace

std::vector<std::string> PresetNames() {
  return {"athlete",    "approach",    "occlusion", "fast",
          "brightness", "distractors", "exits",     "lowlight"};
}

SceneOptions PresetOptions(std::string_view preset, int frame_count, std::uint64_t seed) {
  if (preset == "athlete") return AthleteOptions(frame_count, seed);
  if (preset == "approach") return ApproachOptions(frame_count, seed);
  if (preset == "occlusion") return OcclusionOptions(frame_count, seed);
  if (preset == "fast") return FastOptions(frame_count, seed);
  if (preset == "exits") return ExitsOptions(frame_count, seed);
  if (preset == "brightness") {
    SceneOptions o = AthleteOptions(frame_count, seed);
    o.gain = 0.15;
    o.gain_end = 2.3;
    return o;
  }
  if (preset == "distractors") {
    SceneOptions o = AthleteOptions(frame_count, seed);
    cv::RNG rng(seed * 86028121u + 13u);
    o.clutter.near_marker_distractors = 40;
    o.clutter.bolt_count = 40;
    o.clutter.ball_count = 12;
    o.clutter.ring_count = 4;
    // Loose balls rolling through the scene, gray like the markers.
    for (int k = 0; k < 3; ++k) {
      const cv::Point2d start(rng.uniform(0.0, 848.0), rng.uniform(0.0, 480.0));
      const cv::Point2d velocity(rng.uniform(-150.0, 150.0), rng.uniform(-60.0, 60.0));
      MarkerSpec ball =
          MarkerSpec::Linear(100 + k, Circle{start.x, start.y, rng.uniform(8.0, 18.0)}, velocity);
      const double gray = rng.uniform(0.45, 0.75);
      ball.albedo_bgr = cv::Vec3d(gray, gray, gray);
      o.distractor_balls.push_back(ball);
    }
    return o;
  }
  if (preset == "lowlight") {
    SceneOptions o = AthleteOptions(frame_count, seed);
    o.gain = 0.25;
    o.camera.electrons_per_dn = 1.2;
    o.camera.read_noise_dn = 3.5;
    return o;
  }
  std::string names;
  for (const std::string& name : PresetNames()) names += (names.empty() ? "" : ", ") + name;
  throw std::invalid_argument("unknown preset \"" + std::string(preset) +
                              "\"; valid presets: " + names + ".");
}

}  // namespace sphere::synth
