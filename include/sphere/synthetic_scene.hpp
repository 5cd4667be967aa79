// Synthetic 240 fps sphere-marker sequences with exact ground truth.
//
// The renderer draws shaded, anti-aliased spheres with a contact shadow over a prerendered
// cluttered background, integrates motion blur over the exposure, adds flicker, gain (with
// clipping) and sensor noise, and reports per marker the true centre, radius and visible share
// at the middle of the exposure, in the coordinate convention of types.hpp (the centre of pixel
// (col, row) is at (x, y) = (col, row)).
//
// Usage: one gray marker moving right at 2400 px/s (10 px/frame at 240 fps), everything on:
//
//   sphere::synth::SceneOptions options;
//   options.markers.push_back(sphere::synth::MarkerSpec::Linear(0, {100.3, 240.7, 12.0},
//                                                               {2400.0, 0.0}));
//   sphere::synth::SceneRenderer renderer(options);
//   cv::Mat bgr;
//   std::vector<sphere::GroundTruthRow> truth;
//   renderer.Render(5, &bgr, &truth);
//
// For an idealised frame (flat disc, no noise, no blur, no clutter...), call
// DisableEffects(&options) and switch single effects back on, e.g.
// `options.camera.noise = true;`. A marker approaching the camera:
// `MarkerSpec::Approach(0, {424, 240, 6}, 45.0, 4.0)` (radius 6 -> 45 px in 4 s). Any path:
// `MarkerSpec::FromKeyframes(0, {{0.0, {100, 200, 10}}, {0.5, {300, 150, 14}}, {1.0, {500, 250,
// 10}}})`. Effects: options.lighting.{shading, specular, contact_shadow, direction},
// options.camera.{noise, motion_blur, exposure_s, optical_blur_sigma_px}, options.flicker.enabled,
// options.gain / gain_end, options.clutter.enabled, options.occluders.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/types.hpp"

namespace sphere::synth {

// How a marker's circle moves over time.
enum class MotionKind {
  kLinear,     // start + velocity * t, radius + radius_rate * t (static when both are zero)
  kKeyframes,  // interpolated between keyframes; held constant before the first / after the last,
               // except before t = 0 (frame 0's exposure), where a marker keyed at t = 0 keeps
               // its velocity at t = 0
};
const char* ToString(MotionKind kind);
std::optional<MotionKind> MotionKindFromString(std::string_view text);

// How kKeyframes motion is interpolated.
enum class Interpolation {
  kLinear,  // piecewise linear (velocity jumps at keyframes)
  kSmooth,  // Catmull-Rom (Hermite, time-scaled tangents): passes through keys, smooth velocity
};
const char* ToString(Interpolation interpolation);
std::optional<Interpolation> InterpolationFromString(std::string_view text);

struct Keyframe {
  double time_s = 0.0;  // s, >= 0, strictly increasing along the list
  Circle circle;        // px; circle.r > 0
};

// One sphere: its motion and its material. Gray by default (low saturation, like the thesis's
// markers).
struct MarkerSpec {
  int id = 0;  // identity written to the ground truth; unique among markers
  MotionKind motion = MotionKind::kLinear;
  Circle start{424.0, 240.0, 12.0};         // px, circle at t = 0 (kLinear); r > 0
  cv::Point2d velocity_px_per_s{0.0, 0.0};  // px/s (kLinear)
  double radius_rate_px_per_s = 0.0;        // px/s (kLinear); radius must stay >= 0.5 px
  std::vector<Keyframe> keyframes;          // kKeyframes: at least one
  Interpolation interpolation = Interpolation::kSmooth;  // kKeyframes
  cv::Vec3d albedo_bgr{0.60, 0.59, 0.57};                // reflectance per channel, 0..1
  double specular = 0.35;                                // specular highlight strength, 0..2
  double shininess = 25.0;                               // Phong exponent, 1..500
  double surface_texture = 0.06;  // relative albedo variation (scuffs, seams, print), 0..0.5

  // The true circle at time t_s (s).
  Circle At(double t_s) const;

  static MarkerSpec Static(int id, Circle circle);
  static MarkerSpec Linear(int id, Circle start, cv::Point2d velocity_px_per_s,
                           double radius_rate_px_per_s = 0.0);
  // Moves straight towards the camera: the radius grows as 1/depth from start.r to
  // end_radius_px over duration_s (then holds); the centre stays put.
  static MarkerSpec Approach(int id, Circle start, double end_radius_px, double duration_s);
  static MarkerSpec FromKeyframes(int id, std::vector<Keyframe> keyframes,
                                  Interpolation interpolation = Interpolation::kSmooth);
};

// A flat opaque bar (an arm, a pole, a passing person) moving in front of everything.
struct OccluderSpec {
  cv::Point2d start_px{0.0, 0.0};           // px, centre at t = 0
  cv::Point2d velocity_px_per_s{0.0, 0.0};  // px/s
  cv::Size2d size_px{60.0, 400.0};          // px, width x height, both > 0
  double angle_deg = 0.0;                   // deg, rotation of the bar, any value
  cv::Vec3d color_bgr{0.25, 0.22, 0.20};    // reflectance per channel, 0..1
};

// A body segment (upper arm, forearm, trunk) drawn as a rounded bar between a marker and
// another marker or a fixed point, behind the markers, so markers sit on moving clothing/skin
// as on a real athlete rather than on the static background.
struct LimbSpec {
  int from_marker_id = 0;                 // id of a marker in SceneOptions::markers
  int to_marker_id = -1;                  // id of a marker, or < 0 to end at to_point_px
  cv::Point2d to_point_px{0.0, 0.0};      // px, fixed end when to_marker_id < 0
  double width_px = 30.0;                 // px, > 0
  cv::Vec3d color_bgr{0.16, 0.15, 0.15};  // reflectance per channel, 0..1
};

struct LightingOptions {
  // Direction from the surface towards the light in camera coordinates (x right, y down, z
  // towards the camera); any non-zero vector, normalised internally. Default: upper left.
  cv::Vec3d direction{-0.45, -0.6, 0.66};
  bool shading = true;            // false: flat discs of albedo * (ambient + diffuse)
  double ambient = 0.30;          // share of unshadowed light, 0..1
  double diffuse = 0.70;          // Lambert weight, 0..2
  bool specular = true;           // highlight on (uses each marker's specular/shininess)
  bool contact_shadow = true;     // soft shadow under each marker, offset away from the light
  double shadow_strength = 0.45;  // darkening at the shadow's centre, 0..1
  double shadow_offset = 0.35;    // shadow offset in marker radii, 0..2
  double scene_brightness = 1.0;  // scales all radiance (1 = markers near 150 DN), 0.05..4
};

struct CameraOptions {
  double exposure_s = 1.0 / 480.0;  // s, shutter open time, 0..1/fps
  bool motion_blur = true;          // integrate over the exposure (false: instant at mid-exposure)
  int blur_subsamples = 32;         // max time samples over the exposure (fewer when slow), 1..64
  double optical_blur_sigma_px = 0.6;  // px, Gaussian lens PSF, 0 (off)..3
  bool noise = true;                   // shot + read noise
  double electrons_per_dn = 6.0;       // shot noise: variance = signal_dn / electrons_per_dn, > 0
  double read_noise_dn = 1.6;          // DN, Gaussian read noise sigma, 0..50
};

// Mains-powered light at 2 x mains frequency (120 Hz for 60 Hz mains); at 240 fps the light
// level alternates frame to frame.
struct FlickerOptions {
  bool enabled = true;
  double mains_hz = 60.0;  // Hz, 40..70; the light flickers at twice this
  double depth = 0.08;     // relative peak amplitude of the light variation, 0..0.9
  double phase_rad = 0.0;  // rad, any value
};

struct ClutterOptions {
  bool enabled = true;                   // false: smooth background of base_bgr only
  cv::Vec3d base_bgr{0.20, 0.19, 0.18};  // background reflectance, 0..1 (dark-ish gym/lab)
  double texture_amplitude = 0.05;       // +- reflectance of multi-scale texture, 0..0.5
  int line_count = 8;                    // straight lines (floor joints, cables, edges), 0..200
  int rectangle_count = 6;               // posters, boxes, equipment, 0..200
  int bolt_count = 10;                   // small bright shaded discs r 1.5..5 px, 0..500
  int ball_count = 3;                    // other balls, r 4..35 px, gray or coloured, 0..200
  int ring_count = 1;                    // wheel-rim-like rings with spokes, 0..20
  int near_marker_distractors = 0;       // extra bolts/balls/rings next to marker paths, 0..500
  std::vector<Circle> wheel_rims;        // px, wheel rims with spokes at given places (r > 0)
};

struct SceneOptions {
  cv::Size frame_size{848, 480};             // px, each side 16..8192
  double fps = 240.0;                        // frames/s, 1..10000
  int frame_count = 960;                     // >= 1
  std::uint64_t seed = 1;                    // drives background, clutter and noise
  std::vector<MarkerSpec> markers;           // ground truth is reported for these
  std::vector<MarkerSpec> distractor_balls;  // moving balls without ground truth, drawn behind
  std::vector<OccluderSpec> occluders;       // drawn in front of everything
  std::vector<LimbSpec> limbs;               // drawn behind the markers, over distractors
  LightingOptions lighting;
  CameraOptions camera;
  FlickerOptions flicker;
  double gain = 1.0;               // global brightness gain at frame 0, 0.05..4 (clips above 255)
  std::optional<double> gain_end;  // gain at the last frame (linear sweep), same range
  ClutterOptions clutter;

  // Throws std::invalid_argument naming the field, its value and the rule.
  void Validate() const;
};

// Switches every effect off: flat unshaded untextured discs, no shadow, blur, noise, flicker,
// clutter (background base_bgr), gain 1. Markers, occluders and distractors are kept.
void DisableEffects(SceneOptions* options);

// Named presets: "athlete", "approach", "occlusion", "fast", "brightness", "distractors",
// "exits", "lowlight". Throws std::invalid_argument listing the valid names on an unknown one.
SceneOptions PresetOptions(std::string_view preset, int frame_count, std::uint64_t seed);
std::vector<std::string> PresetNames();

class SceneRenderer {
 public:
  explicit SceneRenderer(SceneOptions options);  // validates; throws std::invalid_argument
  const SceneOptions& options() const { return options_; }
  int FrameCount() const { return options_.frame_count; }
  cv::Size FrameSize() const { return options_.frame_size; }
  double Fps() const { return options_.fps; }
  double FrameTime(int frame_index) const;  // s, middle of the exposure of that frame

  // Deterministic for (options, frame_index), callable in any order and from several threads.
  // bgr is CV_8UC3. truth gets one GroundTruthRow per marker (visible = share of its disc inside
  // the image and not covered by an occluder or a later marker, 0..1; rows are present even
  // when visible == 0).
  void Render(int frame_index, cv::Mat* bgr, std::vector<GroundTruthRow>* truth) const;

 private:
  SceneOptions options_;
  cv::Mat background_;  // CV_32FC3 radiance, prerendered once (static scene), never modified
  std::uint64_t background_id_ = 0;  // unique per constructed renderer (copies share it)
};

// Writes the whole clip: .mp4 = H.264 through OpenCV's FFmpeg backend, .mkv = lossless (FFV1),
// and the ground truth CSV `frame,id,cx,cy,r,visible`. Throws std::runtime_error naming the
// path when it cannot write.
void WriteClip(const SceneRenderer& renderer, const std::string& video_path,
               const std::string& ground_truth_csv_path);

// Encodes frames to a temporary file with the given codec and decodes them back, so tests can
// see real compression artefacts in memory. Removes the temp file. Throws std::runtime_error
// when the codec is unavailable.
enum class Codec { kH264, kLossless };
const char* ToString(Codec codec);
std::optional<Codec> CodecFromString(std::string_view text);
void RoundTripThroughCodec(const std::vector<cv::Mat>& frames, double fps, Codec codec,
                           std::vector<cv::Mat>* decoded);

}  // namespace sphere::synth
