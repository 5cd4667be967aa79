// Tests of the synthetic renderer: determinism, exact ground truth, each effect, each preset's
// defining property, clip writing and option validation.
#include "sphere/synthetic_scene.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

namespace sphere::synth {
namespace {

constexpr double kMaxCentroidErrorPx = 0.02;
constexpr double kMaxAreaRadiusErrorPx = 0.05;
constexpr double kMaxVisibleError = 0.01;
constexpr double kFastMinSpeedPxPerFrame = 15.0;
constexpr double kApproachMaxStartRadiusPx = 7.5;
constexpr double kApproachMinEndRadiusPx = 40.0;
constexpr double kMaxNoiseSigmaRelError = 0.1;
constexpr int kMinHiddenSamples = 10;  // occlusion preset, 96 sampled frames x 6 markers
constexpr int kMinPartlyHiddenSamples = 5;

// One marker on a flat background with every effect off.
SceneOptions IdealScene(const MarkerSpec& marker, int frame_count = 4) {
  SceneOptions options;
  options.frame_count = frame_count;
  options.markers.push_back(marker);
  DisableEffects(&options);
  return options;
}

cv::Mat Gray(const cv::Mat& bgr) {
  cv::Mat gray;
  cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
  cv::Mat gray_f;
  gray.convertTo(gray_f, CV_64F);
  return gray_f;
}

struct Moments {
  double mass = 0.0;
  double cx = 0.0;
  double cy = 0.0;
  double var_x = 0.0;
  double var_y = 0.0;
};

// Moments of (image - background level), over the whole image.
Moments ContrastMoments(const cv::Mat& gray, double background_level) {
  Moments m;
  double sx = 0.0;
  double sy = 0.0;
  double sxx = 0.0;
  double syy = 0.0;
  for (int y = 0; y < gray.rows; ++y) {
    for (int x = 0; x < gray.cols; ++x) {
      const double w = gray.at<double>(y, x) - background_level;
      m.mass += w;
      sx += w * x;
      sy += w * y;
      sxx += w * x * x;
      syy += w * y * y;
    }
  }
  m.cx = sx / m.mass;
  m.cy = sy / m.mass;
  m.var_x = sxx / m.mass - m.cx * m.cx;
  m.var_y = syy / m.mass - m.cy * m.cy;
  return m;
}

TEST(SceneRenderer, SameSeedGivesIdenticalFramesInAnyOrder) {
  const SceneRenderer a(PresetOptions("athlete", 20, 7));
  const SceneRenderer b(PresetOptions("athlete", 20, 7));
  cv::Mat fa;
  cv::Mat fb;
  std::vector<GroundTruthRow> ta;
  std::vector<GroundTruthRow> tb;
  b.Render(13, &fb, &tb);  // b renders another frame first: results must not depend on order
  for (int frame : {5, 13, 0}) {
    a.Render(frame, &fa, &ta);
    b.Render(frame, &fb, &tb);
    EXPECT_EQ(cv::norm(fa, fb, cv::NORM_INF), 0.0) << "frame " << frame;
    ASSERT_EQ(ta.size(), tb.size());
    for (std::size_t i = 0; i < ta.size(); ++i) {
      EXPECT_EQ(ta[i].circle.cx, tb[i].circle.cx);
      EXPECT_EQ(ta[i].visible, tb[i].visible);
    }
  }
}

TEST(SceneRenderer, DifferentSeedGivesDifferentFrames) {
  const SceneRenderer a(PresetOptions("athlete", 4, 1));
  const SceneRenderer b(PresetOptions("athlete", 4, 2));
  cv::Mat fa;
  cv::Mat fb;
  std::vector<GroundTruthRow> truth;
  a.Render(1, &fa, &truth);
  b.Render(1, &fb, &truth);
  EXPECT_GT(cv::norm(fa, fb, cv::NORM_L1) / fa.total(), 5.0);
}

TEST(SceneRenderer, NoiseDiffersBetweenFramesOfAStaticScene) {
  SceneOptions options = IdealScene(MarkerSpec::Static(0, {100.0, 100.0, 10.0}));
  options.camera.noise = true;
  const SceneRenderer renderer(options);
  cv::Mat f0;
  cv::Mat f1;
  renderer.Render(0, &f0, nullptr);
  renderer.Render(1, &f1, nullptr);
  EXPECT_GT(cv::norm(f0, f1, cv::NORM_L1) / f0.total(), 0.5);
}

// The intensity-weighted centroid of a flat, unshaded, noise-free disc is its true centre and
// its contrast mass gives its area, for sub-pixel centres and several radii.
TEST(SceneRenderer, FlatDiscMatchesGroundTruthCentreAndRadius) {
  const std::vector<Circle> circles{
      {100.37, 80.81, 10.3}, {60.5, 70.25, 5.2}, {200.13, 150.77, 23.6}, {300.91, 200.02, 41.05}};
  double worst_centre_px = 0.0;
  double worst_radius_px = 0.0;
  for (const Circle& circle : circles) {
    const SceneRenderer renderer(IdealScene(MarkerSpec::Static(3, circle)));
    cv::Mat bgr;
    std::vector<GroundTruthRow> truth;
    renderer.Render(2, &bgr, &truth);
    ASSERT_EQ(truth.size(), 1u);
    EXPECT_EQ(truth[0].id, 3);
    EXPECT_EQ(truth[0].frame, 2);
    EXPECT_DOUBLE_EQ(truth[0].circle.cx, circle.cx);
    EXPECT_DOUBLE_EQ(truth[0].circle.r, circle.r);
    EXPECT_DOUBLE_EQ(truth[0].visible, 1.0);
    const cv::Mat gray = Gray(bgr);
    const double background = gray.at<double>(0, 0);
    const double disc = gray.at<double>(static_cast<int>(std::round(circle.cy)),
                                        static_cast<int>(std::round(circle.cx)));
    ASSERT_GT(disc - background, 50.0);
    const Moments m = ContrastMoments(gray, background);
    EXPECT_NEAR(m.cx, circle.cx, kMaxCentroidErrorPx) << "r " << circle.r;
    EXPECT_NEAR(m.cy, circle.cy, kMaxCentroidErrorPx) << "r " << circle.r;
    const double radius_from_area = std::sqrt(m.mass / (disc - background) / CV_PI);
    EXPECT_NEAR(radius_from_area, circle.r, kMaxAreaRadiusErrorPx);
    worst_centre_px =
        std::max({worst_centre_px, std::abs(m.cx - circle.cx), std::abs(m.cy - circle.cy)});
    worst_radius_px = std::max(worst_radius_px, std::abs(radius_from_area - circle.r));
  }
  RecordProperty("worst_centre_error_micropx", static_cast<int>(1e6 * worst_centre_px));
  RecordProperty("worst_radius_error_micropx", static_cast<int>(1e6 * worst_radius_px));
}

// Ground truth of a moving marker is its centre at the middle of the exposure: the centroid
// of the symmetric blur streak.
TEST(SceneRenderer, BlurredMarkerCentroidIsMidExposureTruth) {
  SceneOptions options =
      IdealScene(MarkerSpec::Linear(0, {150.2, 120.6, 9.0}, {2400.0, -1200.0}, 0.0), 8);
  options.camera.motion_blur = true;
  const SceneRenderer renderer(options);
  cv::Mat bgr;
  std::vector<GroundTruthRow> truth;
  renderer.Render(5, &bgr, &truth);
  const double t = renderer.FrameTime(5);
  EXPECT_DOUBLE_EQ(t, 5.0 / 240.0);
  EXPECT_DOUBLE_EQ(truth[0].circle.cx, 150.2 + 2400.0 * t);
  EXPECT_DOUBLE_EQ(truth[0].circle.cy, 120.6 - 1200.0 * t);
  const cv::Mat gray = Gray(bgr);
  const Moments m = ContrastMoments(gray, gray.at<double>(0, 0));
  EXPECT_NEAR(m.cx, truth[0].circle.cx, kMaxCentroidErrorPx);
  EXPECT_NEAR(m.cy, truth[0].circle.cy, kMaxCentroidErrorPx);
}

// Frame 0's exposure starts before the clip: a keyframed marker moving at t = 0 must be drawn
// moving then too, or frame 0 (whose truth initialises every tracker) is drawn ahead of its truth.
TEST(SceneRenderer, KeyframedMarkerOnFrameZeroIsDrawnAtItsTruth) {
  for (const Interpolation interpolation : {Interpolation::kLinear, Interpolation::kSmooth}) {
    // 10 px per frame along x, 5 up: evenly spaced collinear keys, so both interpolations
    // move at constant velocity.
    const MarkerSpec marker = MarkerSpec::FromKeyframes(
        0,
        {{0.0, {150.2, 120.6, 9.0}}, {0.5, {1350.2, -479.4, 9.0}}, {1.0, {2550.2, -1079.4, 9.0}}},
        interpolation);
    SceneOptions options = IdealScene(marker, 8);
    options.camera.motion_blur = true;
    const SceneRenderer renderer(options);
    cv::Mat bgr;
    std::vector<GroundTruthRow> truth;
    renderer.Render(0, &bgr, &truth);
    const cv::Mat gray = Gray(bgr);
    const Moments m = ContrastMoments(gray, gray.at<double>(0, 0));
    EXPECT_NEAR(m.cx, truth[0].circle.cx, kMaxCentroidErrorPx) << ToString(interpolation);
    EXPECT_NEAR(m.cy, truth[0].circle.cy, kMaxCentroidErrorPx) << ToString(interpolation);
  }
}

// A marker moving at 20 px/frame with a half-frame exposure is smeared over 10 px along x.
TEST(SceneRenderer, MotionBlurSpreadsAlongTheMotion) {
  constexpr double kSpeedPxPerS = 20.0 * 240.0;
  constexpr double kStreakPx = kSpeedPxPerS / 480.0;
  SceneOptions options =
      IdealScene(MarkerSpec::Linear(0, {100.0, 200.0, 8.0}, {kSpeedPxPerS, 0.0}));
  options.camera.motion_blur = true;
  cv::Mat bgr;
  SceneRenderer(options).Render(1, &bgr, nullptr);
  Moments blurred = ContrastMoments(Gray(bgr), Gray(bgr).at<double>(0, 0));
  options.camera.motion_blur = false;
  SceneRenderer(options).Render(1, &bgr, nullptr);
  Moments sharp = ContrastMoments(Gray(bgr), Gray(bgr).at<double>(0, 0));
  // A box blur of length L adds L^2 / 12 to the variance along the motion only.
  RecordProperty("added_variance_x_millipx2",
                 static_cast<int>(1000 * (blurred.var_x - sharp.var_x)));
  RecordProperty("expected_millipx2", static_cast<int>(1000 * kStreakPx * kStreakPx / 12.0));
  EXPECT_NEAR(blurred.var_x - sharp.var_x, kStreakPx * kStreakPx / 12.0, 0.5);
  EXPECT_NEAR(blurred.var_y, sharp.var_y, 0.05);
  EXPECT_NEAR(sharp.var_x, sharp.var_y, 0.05);
}

TEST(SceneRenderer, VisibleShareAtTheFrameBorder) {
  struct Case {
    Circle circle;
    double visible;
  };
  // The image spans [-0.5, W - 0.5] x [-0.5, H - 0.5].
  const std::vector<Case> cases{{{-0.5, 200.0, 12.0}, 0.5},         {{847.5, 100.0, 20.0}, 0.5},
                                {{-0.5, -0.5, 15.0}, 0.25},         {{-13.0, 200.0, 12.0}, 0.0},
                                {{400.0, 479.5 + 30.0, 12.0}, 0.0}, {{11.5, 200.0, 12.0}, 1.0}};
  for (const Case& c : cases) {
    const SceneRenderer renderer(IdealScene(MarkerSpec::Static(0, c.circle)));
    cv::Mat bgr;
    std::vector<GroundTruthRow> truth;
    renderer.Render(0, &bgr, &truth);
    ASSERT_EQ(truth.size(), 1u);
    EXPECT_NEAR(truth[0].visible, c.visible, kMaxVisibleError)
        << "circle " << c.circle.cx << "," << c.circle.cy;
  }
}

TEST(SceneRenderer, VisibleShareUnderAnOccluder) {
  SceneOptions options = IdealScene(MarkerSpec::Static(0, {300.0, 200.0, 15.0}));
  OccluderSpec bar;
  bar.size_px = {100.0, 300.0};
  bar.start_px = {300.0 - 50.0, 200.0};  // right edge through the marker's centre
  bar.color_bgr = {0.05, 0.05, 0.05};
  options.occluders.push_back(bar);
  const SceneRenderer renderer(options);
  cv::Mat bgr;
  std::vector<GroundTruthRow> truth;
  renderer.Render(0, &bgr, &truth);
  EXPECT_NEAR(truth[0].visible, 0.5, kMaxVisibleError);
  const cv::Mat gray = Gray(bgr);
  EXPECT_LT(gray.at<double>(200, 292), 20.0);   // hidden half shows the dark bar
  EXPECT_GT(gray.at<double>(200, 308), 120.0);  // visible half shows the marker

  // A bar moving over the marker: fully hidden in the middle of its pass.
  options.occluders[0].start_px = {300.0 - 240.0, 200.0};
  options.occluders[0].velocity_px_per_s = {240.0 * 240.0 / 10.0, 0.0};  // centred at frame 10
  options.frame_count = 20;
  const SceneRenderer moving(options);
  moving.Render(10, &bgr, &truth);
  EXPECT_NEAR(truth[0].visible, 0.0, kMaxVisibleError);
  moving.Render(0, &bgr, &truth);
  EXPECT_NEAR(truth[0].visible, 1.0, kMaxVisibleError);
}

TEST(SceneRenderer, LaterMarkerHidesEarlierOne) {
  SceneOptions options = IdealScene(MarkerSpec::Static(0, {300.0, 200.0, 12.0}));
  options.markers.push_back(MarkerSpec::Static(1, {300.0, 200.0, 13.0}));
  std::vector<GroundTruthRow> truth;
  cv::Mat bgr;
  SceneRenderer(options).Render(0, &bgr, &truth);
  EXPECT_NEAR(truth[0].visible, 0.0, kMaxVisibleError);
  EXPECT_NEAR(truth[1].visible, 1.0, kMaxVisibleError);
}

TEST(SceneRenderer, GainScalesAndClips) {
  SceneOptions options = IdealScene(MarkerSpec::Static(0, {300.0, 200.0, 20.0}));
  cv::Mat unit;
  SceneRenderer(options).Render(0, &unit, nullptr);
  options.gain = 2.3;
  cv::Mat bright;
  SceneRenderer(options).Render(0, &bright, nullptr);
  options.gain = 0.15;
  cv::Mat dark;
  SceneRenderer(options).Render(0, &dark, nullptr);
  const cv::Vec3b marker_unit = unit.at<cv::Vec3b>(200, 300);
  ASSERT_GT(marker_unit[1] * 2.3, 255.0);  // the marker must be bright enough to clip
  EXPECT_EQ(bright.at<cv::Vec3b>(200, 300), cv::Vec3b(255, 255, 255));
  const double bg_unit = unit.at<cv::Vec3b>(10, 10)[1];
  EXPECT_NEAR(bright.at<cv::Vec3b>(10, 10)[1], bg_unit * 2.3, 1.5);
  EXPECT_NEAR(dark.at<cv::Vec3b>(200, 300)[1], marker_unit[1] * 0.15, 1.0);
}

TEST(SceneRenderer, GainSweepsLinearlyOverTheClip) {
  SceneOptions options = IdealScene(MarkerSpec::Static(0, {300.0, 200.0, 20.0}), 11);
  options.gain = 0.2;
  options.gain_end = 1.2;
  const SceneRenderer renderer(options);
  cv::Mat first;
  cv::Mat middle;
  renderer.Render(0, &first, nullptr);
  renderer.Render(5, &middle, nullptr);
  EXPECT_NEAR(middle.at<cv::Vec3b>(200, 300)[1], first.at<cv::Vec3b>(200, 300)[1] * 0.7 / 0.2, 2.0);
}

// 120 Hz light seen at 240 fps: bright, dark, bright, dark...
TEST(SceneRenderer, FlickerAlternatesFrameToFrame) {
  SceneOptions options = IdealScene(MarkerSpec::Static(0, {300.0, 200.0, 20.0}), 8);
  options.flicker.enabled = true;
  const SceneRenderer renderer(options);
  std::vector<double> means;
  cv::Mat bgr;
  for (int i = 0; i < 8; ++i) {
    renderer.Render(i, &bgr, nullptr);
    means.push_back(cv::mean(bgr)[1]);
  }
  for (int i = 1; i < 8; ++i) {
    const double step = means[static_cast<std::size_t>(i)] - means[static_cast<std::size_t>(i) - 1];
    EXPECT_GT(std::abs(step), 0.05 * means[0]) << "frame " << i;
    if (i >= 2) {
      const double previous =
          means[static_cast<std::size_t>(i) - 1] - means[static_cast<std::size_t>(i) - 2];
      EXPECT_LT(step * previous, 0.0) << "frame " << i;
    }
  }
}

TEST(SceneRenderer, NoiseHasTheModelledSigma) {
  SceneOptions options = IdealScene(MarkerSpec::Static(0, {-100.0, -100.0, 5.0}), 2);
  options.camera.noise = true;
  options.clutter.base_bgr = {0.4, 0.4, 0.4};
  const SceneRenderer renderer(options);
  cv::Mat bgr;
  renderer.Render(0, &bgr, nullptr);
  cv::Mat channel;
  cv::extractChannel(bgr, channel, 1);
  cv::Scalar mean;
  cv::Scalar stddev;
  cv::meanStdDev(channel, mean, stddev);
  const double expected = std::sqrt(mean[0] / options.camera.electrons_per_dn +
                                    options.camera.read_noise_dn * options.camera.read_noise_dn);
  EXPECT_NEAR(stddev[0], expected, kMaxNoiseSigmaRelError * expected);
}

TEST(SceneRenderer, ShadingIsBrighterTowardsTheLight) {
  SceneOptions options = IdealScene(MarkerSpec::Static(0, {300.0, 200.0, 30.0}));
  options.lighting.shading = true;
  options.lighting.specular = true;
  options.lighting.direction = {-1.0, 0.0, 1.0};  // light from the left
  cv::Mat bgr;
  SceneRenderer(options).Render(0, &bgr, nullptr);
  const cv::Mat gray = Gray(bgr);
  EXPECT_GT(gray.at<double>(200, 285), gray.at<double>(200, 315) + 30.0);
  options.lighting.contact_shadow = true;
  cv::Mat shadowed;
  SceneRenderer(options).Render(0, &shadowed, nullptr);
  // The shadow falls to the right, away from the light.
  const cv::Mat shadowed_gray = Gray(shadowed);
  EXPECT_LT(shadowed_gray.at<double>(200, 334), gray.at<double>(200, 334) - 5.0);
  EXPECT_NEAR(shadowed_gray.at<double>(200, 262), gray.at<double>(200, 262), 1.0);
}

TEST(MarkerSpec, KeyframesPassThroughKeysWithSmoothMotion) {
  const MarkerSpec m = MarkerSpec::FromKeyframes(
      0, {{0.0, {0.0, 0.0, 10.0}}, {1.0, {100.0, 0.0, 12.0}}, {2.0, {100.0, 100.0, 14.0}}});
  EXPECT_DOUBLE_EQ(m.At(1.0).cx, 100.0);
  EXPECT_DOUBLE_EQ(m.At(2.0).cy, 100.0);
  EXPECT_DOUBLE_EQ(m.At(3.0).cy, 100.0);  // held after the last key
  // Continuous velocity across a key, and into the time before the clip (frame 0's exposure).
  constexpr double kDt = 1e-4;
  const double v_before_clip = (m.At(0.0).cx - m.At(-kDt).cx) / kDt;
  const double v_in_clip = (m.At(kDt).cx - m.At(0.0).cx) / kDt;
  EXPECT_NEAR(v_before_clip, v_in_clip, 0.1);
  const double v_before = (m.At(1.0).cx - m.At(1.0 - kDt).cx) / kDt;
  const double v_after = (m.At(1.0 + kDt).cx - m.At(1.0).cx) / kDt;
  EXPECT_NEAR(v_before, v_after, 0.1);
  const MarkerSpec linear = MarkerSpec::FromKeyframes(
      0, {{0.0, {0.0, 0.0, 10.0}}, {1.0, {100.0, 50.0, 20.0}}}, Interpolation::kLinear);
  EXPECT_DOUBLE_EQ(linear.At(0.25).cy, 12.5);
  EXPECT_DOUBLE_EQ(linear.At(0.5).r, 15.0);
}

TEST(MarkerSpec, ApproachGrowsTheRadius) {
  const MarkerSpec m = MarkerSpec::Approach(0, {424.0, 240.0, 6.0}, 45.0, 4.0);
  EXPECT_NEAR(m.At(0.0).r, 6.0, 1e-9);
  EXPECT_NEAR(m.At(4.0).r, 45.0, 1e-9);
  EXPECT_NEAR(m.At(2.0).r, 1.0 / (0.5 / 6.0 + 0.5 / 45.0), 1e-3);  // perspective, 1 / depth
  EXPECT_DOUBLE_EQ(m.At(2.0).cx, 424.0);
}

// ---- Presets -------------------------------------------------------------------------------

std::vector<std::vector<GroundTruthRow>> SampledTruth(const SceneRenderer& renderer, int step) {
  std::vector<std::vector<GroundTruthRow>> all;
  cv::Mat bgr;
  std::vector<GroundTruthRow> truth;
  for (int i = 0; i < renderer.FrameCount(); i += step) {
    renderer.Render(i, &bgr, &truth);
    all.push_back(truth);
  }
  return all;
}

TEST(Presets, EveryPresetRendersAllMarkersIn848x480) {
  for (const std::string& name : PresetNames()) {
    const SceneRenderer renderer(PresetOptions(name, 24, 5));
    EXPECT_EQ(renderer.FrameSize(), cv::Size(848, 480)) << name;
    EXPECT_DOUBLE_EQ(renderer.Fps(), 240.0) << name;
    cv::Mat bgr;
    std::vector<GroundTruthRow> truth;
    renderer.Render(23, &bgr, &truth);
    EXPECT_EQ(bgr.type(), CV_8UC3) << name;
    EXPECT_EQ(truth.size(), renderer.options().markers.size()) << name;
    EXPECT_FALSE(truth.empty()) << name;
  }
}

TEST(Presets, UnknownPresetListsValidNames) {
  try {
    PresetOptions("sideways", 10, 1);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("sideways"), std::string::npos);
    for (const std::string& name : PresetNames()) EXPECT_NE(message.find(name), std::string::npos);
  }
}

double PathLength(const MarkerSpec& marker, double duration_s) {
  double length = 0.0;
  Circle previous = marker.At(0.0);
  for (int i = 1; i <= 240; ++i) {
    const Circle c = marker.At(duration_s * i / 240.0);
    length += std::hypot(c.cx - previous.cx, c.cy - previous.cy);
    previous = c;
  }
  return length;
}

TEST(Presets, AthleteHasSixMarkersWithWristsMovingMost) {
  const SceneOptions options = PresetOptions("athlete", 480, 1);
  ASSERT_EQ(options.markers.size(), 6u);
  std::vector<double> path(6, 0.0);
  for (const MarkerSpec& m : options.markers) {
    ASSERT_GE(m.id, 0);
    ASSERT_LT(m.id, 6);
    path[static_cast<std::size_t>(m.id)] = PathLength(m, 2.0);
  }
  for (int side = 0; side < 2; ++side) {
    const double shoulder = path[static_cast<std::size_t>(side)];
    const double elbow = path[static_cast<std::size_t>(2 + side)];
    const double wrist = path[static_cast<std::size_t>(4 + side)];
    EXPECT_GT(wrist, 1.3 * elbow) << "side " << side;
    EXPECT_GT(elbow, 2.0 * shoulder) << "side " << side;
    EXPECT_GT(wrist, 300.0) << "side " << side;  // about one push cycle per second
  }
  // Gray markers: low saturation.
  for (const MarkerSpec& m : options.markers) {
    EXPECT_LT(std::abs(m.albedo_bgr[0] - m.albedo_bgr[2]), 0.08);
  }
}

TEST(Presets, ApproachRadiusGoesFrom7To42) {
  const SceneOptions options = PresetOptions("approach", 960, 2);
  ASSERT_EQ(options.markers.size(), 1u);
  const MarkerSpec& m = options.markers[0];
  EXPECT_LE(m.At(0.0).r, kApproachMaxStartRadiusPx);
  EXPECT_GE(m.At((options.frame_count - 1) / options.fps).r, kApproachMinEndRadiusPx);
  const SceneRenderer renderer(options);
  cv::Mat bgr;
  std::vector<GroundTruthRow> truth;
  renderer.Render(959, &bgr, &truth);
  EXPECT_GE(truth[0].circle.r, kApproachMinEndRadiusPx);
  EXPECT_GT(truth[0].visible, 0.99);
}

TEST(Presets, FastMovesAtLeast15PxPerFrame) {
  const SceneOptions options = PresetOptions("fast", 480, 3);
  ASSERT_FALSE(options.markers.empty());
  for (const MarkerSpec& m : options.markers) {
    for (int i = 1; i < options.frame_count; ++i) {
      const Circle a = m.At((i - 1) / options.fps);
      const Circle b = m.At(i / options.fps);
      ASSERT_GE(std::hypot(b.cx - a.cx, b.cy - a.cy), kFastMinSpeedPxPerFrame)
          << "marker " << m.id << " frame " << i;
    }
  }
}

TEST(Presets, ExitsHasMarkersLeavingAndReentering) {
  const SceneRenderer renderer(PresetOptions("exits", 960, 4));
  const auto truth = SampledTruth(renderer, 8);
  for (std::size_t marker = 0; marker < truth.front().size(); ++marker) {
    bool gone = false;
    bool back = false;
    for (const auto& frame : truth) {
      if (frame[marker].visible == 0.0) gone = true;
      if (gone && frame[marker].visible == 1.0) back = true;
    }
    EXPECT_TRUE(gone && back) << "marker " << marker;
  }
}

TEST(Presets, OcclusionHidesMarkersInsideTheFrame) {
  const SceneRenderer renderer(PresetOptions("occlusion", 960, 5));
  const auto truth = SampledTruth(renderer, 10);
  int hidden = 0;
  int partly = 0;
  for (const auto& frame : truth) {
    for (const GroundTruthRow& row : frame) {
      const bool in_frame = row.circle.cx > row.circle.r && row.circle.cx < 848 - row.circle.r &&
                            row.circle.cy > row.circle.r && row.circle.cy < 480 - row.circle.r;
      if (!in_frame) continue;
      if (row.visible < 0.05) ++hidden;
      if (row.visible > 0.2 && row.visible < 0.8) ++partly;
    }
  }
  RecordProperty("hidden_samples", hidden);
  RecordProperty("partly_hidden_samples", partly);
  // Bars pass every ~0.8 s over six markers: dozens of hidden and partly hidden samples.
  EXPECT_GE(hidden, kMinHiddenSamples) << "partly " << partly;
  EXPECT_GE(partly, kMinPartlyHiddenSamples) << "hidden " << hidden;
}

TEST(Presets, BrightnessSweepsFromDarkToClipped) {
  const SceneOptions options = PresetOptions("brightness", 96, 6);
  EXPECT_DOUBLE_EQ(options.gain, 0.15);
  ASSERT_TRUE(options.gain_end.has_value());
  EXPECT_DOUBLE_EQ(*options.gain_end, 2.3);
  const SceneRenderer renderer(options);
  cv::Mat first;
  cv::Mat last;
  renderer.Render(0, &first, nullptr);
  renderer.Render(95, &last, nullptr);
  EXPECT_LT(cv::mean(first)[1], 15.0);
  EXPECT_GT(cv::mean(last)[1], 8.0 * cv::mean(first)[1]);
  // Markers clip at the bright end.
  std::vector<GroundTruthRow> truth;
  renderer.Render(95, &last, &truth);
  int clipped = 0;
  for (const GroundTruthRow& row : truth) {
    const cv::Point p(static_cast<int>(std::round(row.circle.cx)),
                      static_cast<int>(std::round(row.circle.cy)));
    if (cv::Rect(0, 0, 848, 480).contains(p) && last.at<cv::Vec3b>(p)[1] == 255) ++clipped;
  }
  EXPECT_GE(clipped, 3);
}

// Distractors: many look-alike circles close to the markers' paths, plus rolling gray balls.
TEST(Presets, DistractorsAddsLookAlikesNearMarkers) {
  const SceneOptions athlete = PresetOptions("athlete", 48, 7);
  const SceneOptions options = PresetOptions("distractors", 48, 7);
  EXPECT_GE(options.clutter.near_marker_distractors, 20);
  EXPECT_GT(options.distractor_balls.size(), athlete.distractor_balls.size());
  EXPECT_GT(options.clutter.bolt_count + options.clutter.ball_count,
            athlete.clutter.bolt_count + athlete.clutter.ball_count);
  // The background around the markers' paths holds more edges than the athlete's.
  auto edge_energy = [](const SceneOptions& o) {
    SceneOptions still = o;
    still.markers.clear();
    still.limbs.clear();
    still.distractor_balls.clear();
    still.camera.noise = false;
    cv::Mat bgr;
    SceneRenderer(still).Render(0, &bgr, nullptr);
    cv::Mat gray;
    cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
    cv::Mat lap;
    cv::Laplacian(gray, lap, CV_32F);
    return cv::norm(lap, cv::NORM_L1);
  };
  EXPECT_GT(edge_energy(options), 1.2 * edge_energy(athlete));
}

TEST(Presets, LowlightIsDarkAndNoisy) {
  const SceneOptions options = PresetOptions("lowlight", 8, 8);
  EXPECT_GE(options.gain, 0.2);
  EXPECT_LE(options.gain, 0.3);
  // Relative noise in a background patch from the difference of two frames of equal flicker
  // phase (frames 0 and 2); markers never reach the top-left corner.
  auto relative_noise = [](const SceneOptions& o) {
    const SceneRenderer renderer(o);
    cv::Mat a;
    cv::Mat b;
    renderer.Render(0, &a, nullptr);
    renderer.Render(2, &b, nullptr);
    const cv::Rect patch(0, 0, 60, 40);
    cv::Mat fa;
    cv::Mat fb;
    a(patch).convertTo(fa, CV_32F);
    b(patch).convertTo(fb, CV_32F);
    cv::Scalar mean;
    cv::Scalar stddev;
    cv::meanStdDev(fa - fb, mean, stddev);
    return stddev[0] / std::sqrt(2.0) / std::max(1.0, cv::mean(fa)[0]);
  };
  const SceneOptions athlete = PresetOptions("athlete", 8, 8);
  EXPECT_GT(relative_noise(options), 2.0 * relative_noise(athlete));
}

// ---- Clips and codecs ----------------------------------------------------------------------

std::filesystem::path TempDir() {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() /
      ("sphere_synthetic_test_" +
       std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "_" +
       ::testing::UnitTest::GetInstance()->current_test_info()->name());
  std::filesystem::create_directories(dir);
  return dir;
}

TEST(WriteClip, WritesVideoAndGroundTruthThatReadBack) {
  constexpr int kFrames = 24;
  const SceneRenderer renderer(PresetOptions("athlete", kFrames, 9));
  const std::filesystem::path dir = TempDir();
  for (const std::string ext : {".mp4", ".mkv"}) {
    const std::string video = (dir / ("clip" + ext)).string();
    const std::string csv = (dir / ("clip" + ext + "_gt.csv")).string();
    WriteClip(renderer, video, csv);
    cv::VideoCapture capture(video, cv::CAP_FFMPEG);
    ASSERT_TRUE(capture.isOpened()) << video;
    int count = 0;
    cv::Mat frame;
    cv::Mat first;
    while (capture.read(frame)) {
      if (count == 0) first = frame.clone();
      EXPECT_EQ(frame.size(), cv::Size(848, 480));
      ++count;
    }
    EXPECT_EQ(count, kFrames) << video;
    std::ifstream in(csv);
    std::string line;
    std::getline(in, line);
    EXPECT_EQ(line, "frame,id,cx,cy,r,visible");
    int rows = 0;
    while (std::getline(in, line)) ++rows;
    EXPECT_EQ(rows, kFrames * 6);
    if (ext == ".mkv") {  // lossless
      cv::Mat rendered;
      renderer.Render(0, &rendered, nullptr);
      EXPECT_EQ(cv::norm(first, rendered, cv::NORM_INF), 0.0);
    }
  }
  std::filesystem::remove_all(dir);
}

TEST(WriteClip, ThrowsNamingAnUnwritablePath) {
  const SceneRenderer renderer(PresetOptions("athlete", 2, 1));
  const std::string bad = "/nonexistent_dir_for_sphere/clip.mp4";
  try {
    WriteClip(renderer, bad, "/nonexistent_dir_for_sphere/clip_gt.csv");
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent_dir_for_sphere/clip"), std::string::npos);
  }
  EXPECT_THROW(WriteClip(renderer, "/tmp/clip.xyz", "/tmp/clip_gt.csv"), std::runtime_error);
}

TEST(RoundTripThroughCodec, H264AddsArtefactsLosslessDoesNot) {
  const SceneRenderer renderer(PresetOptions("athlete", 6, 10));
  std::vector<cv::Mat> frames(6);
  for (int i = 0; i < 6; ++i) renderer.Render(i, &frames[static_cast<std::size_t>(i)], nullptr);
  std::vector<cv::Mat> h264;
  RoundTripThroughCodec(frames, 240.0, Codec::kH264, &h264);
  ASSERT_EQ(h264.size(), frames.size());
  const double error = cv::norm(h264[3], frames[3], cv::NORM_L1) / frames[3].total() / 3.0;
  EXPECT_GT(error, 0.2);   // real compression artefacts
  EXPECT_LT(error, 10.0);  // but still the same picture
  std::vector<cv::Mat> lossless;
  RoundTripThroughCodec(frames, 240.0, Codec::kLossless, &lossless);
  ASSERT_EQ(lossless.size(), frames.size());
  EXPECT_EQ(cv::norm(lossless[3], frames[3], cv::NORM_INF), 0.0);
}

// ---- Validation ----------------------------------------------------------------------------

void ExpectInvalid(const SceneOptions& options, const std::string& field) {
  try {
    SceneRenderer renderer(options);
    FAIL() << "no exception for " << field;
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
  }
}

TEST(SceneOptions, BadOptionsThrowNamingTheField) {
  SceneOptions base;
  base.markers.push_back(MarkerSpec::Static(0, {100.0, 100.0, 10.0}));
  EXPECT_NO_THROW(base.Validate());
  SceneOptions o = base;
  o.frame_count = 0;
  ExpectInvalid(o, "frame_count");
  o = base;
  o.fps = -1.0;
  ExpectInvalid(o, "fps");
  o = base;
  o.frame_size = {0, 480};
  ExpectInvalid(o, "frame_size");
  o = base;
  o.markers[0].start.r = -1.0;
  ExpectInvalid(o, "markers[0].start.r");
  o = base;
  o.markers.push_back(MarkerSpec::Static(0, {10.0, 10.0, 5.0}));
  ExpectInvalid(o, "markers[1].id");
  o = base;
  o.markers[0].radius_rate_px_per_s = -100.0;
  ExpectInvalid(o, "markers[0].radius_rate_px_per_s");
  o = base;
  o.markers[0] = MarkerSpec::FromKeyframes(0, {{0.5, {1, 1, 5}}, {0.2, {1, 1, 5}}});
  ExpectInvalid(o, "markers[0].keyframes[1].time_s");
  o = base;
  o.markers[0].albedo_bgr = {1.5, 0.5, 0.5};
  ExpectInvalid(o, "markers[0].albedo_bgr");
  o = base;
  o.gain = 10.0;
  ExpectInvalid(o, "gain");
  o = base;
  o.gain_end = 0.0;
  ExpectInvalid(o, "gain_end");
  o = base;
  o.camera.exposure_s = 0.1;
  ExpectInvalid(o, "camera.exposure_s");
  o = base;
  o.camera.read_noise_dn = -1.0;
  ExpectInvalid(o, "camera.read_noise_dn");
  o = base;
  o.flicker.depth = 2.0;
  ExpectInvalid(o, "flicker.depth");
  o = base;
  o.lighting.direction = {0.0, 0.0, 0.0};
  ExpectInvalid(o, "lighting.direction");
  o = base;
  o.clutter.bolt_count = -3;
  ExpectInvalid(o, "clutter.bolt_count");
  o = base;
  o.occluders.push_back(OccluderSpec{});
  o.occluders[0].size_px = {0.0, 10.0};
  ExpectInvalid(o, "occluders[0].size_px");
  o = base;
  o.limbs.push_back(LimbSpec{});
  o.limbs[0].from_marker_id = 42;
  ExpectInvalid(o, "limbs[0].from_marker_id");
}

TEST(Enums, ToStringAndFromStringRoundTrip) {
  for (MotionKind k : {MotionKind::kLinear, MotionKind::kKeyframes}) {
    EXPECT_EQ(MotionKindFromString(ToString(k)), k);
  }
  for (Interpolation k : {Interpolation::kLinear, Interpolation::kSmooth}) {
    EXPECT_EQ(InterpolationFromString(ToString(k)), k);
  }
  for (Codec k : {Codec::kH264, Codec::kLossless}) EXPECT_EQ(CodecFromString(ToString(k)), k);
  EXPECT_FALSE(CodecFromString("vp9").has_value());
}

}  // namespace
}  // namespace sphere::synth
