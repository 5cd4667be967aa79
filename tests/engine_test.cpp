// Engine unit tests: contracts, bad input, identities on small synthetic scenes.
#include "sphere/engine.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "sphere/internal/first_look_agreement.hpp"
#include "sphere/internal/lazy_gray.hpp"
#include "sphere/metrics.hpp"
#include "sphere/trajectory_io.hpp"
#include "support/allocation_counter.hpp"
#include "support/engine_run.hpp"
#include "support/rendered_sequence.hpp"

namespace sphere {
namespace {

constexpr double kMaxStaticCentreErrorPx = 0.35;  // issue 6: median centre error

synth::SceneOptions TwoMarkerScene(int frames) {
  synth::SceneOptions o;
  o.frame_size = {320, 240};
  o.frame_count = frames;
  o.seed = 11;
  o.markers.push_back(synth::MarkerSpec::Linear(0, {100.3, 120.6, 11.0}, {240.0, 0.0}));
  o.markers.push_back(synth::MarkerSpec::Linear(1, {220.4, 110.2, 13.0}, {-200.0, 24.0}));
  return o;
}

// The engine refuses a marker's calibrated first look once its matches keep disagreeing with
// the marker's well-supported fits by more than kMaxFirstLookDisagreementPx (engine.cpp, 1.5
// px). One such fit can itself be off: on distractors seed 3 re-encoded, marker 4's only
// well-supported fit in 240 frames was 2.1 px off the truth, its look's match 0.18 px off,
// and that one sample (1.57 px) switched the look off for the rest of the clip. A single fit
// 1.6 px off the look (just over the bound) must not refuse it, first or among agreeing fits;
// a look that disagrees with every fit by 2 px (a start 1 px off, grown with the marker's
// scale on the approach preset) must be refused within kMinSamples fits.
constexpr double kEngineFirstLookBoundPx = 1.5;  // engine.cpp, kMaxFirstLookDisagreementPx
constexpr double kOneOffFitDisagreementPx = 1.6;
constexpr double kAgreeingFitDisagreementPx = 0.3;  // approach from the truth: 0.3..1.3 px
constexpr double kKeptOffsetDisagreementPx = 2.0;

TEST(FirstLookAgreementTest, OneFitOverTheBoundDoesNotRefuseTheLook) {
  internal::FirstLookAgreement agreement;
  agreement.Add(kOneOffFitDisagreementPx);
  EXPECT_FALSE(agreement.Refuses(kEngineFirstLookBoundPx)) << "one sample alone";
  for (int i = 0; i < 5; ++i) agreement.Add(kAgreeingFitDisagreementPx);
  agreement.Add(kOneOffFitDisagreementPx);
  EXPECT_FALSE(agreement.Refuses(kEngineFirstLookBoundPx)) << "one sample among agreeing ones";
}

TEST(FirstLookAgreementTest, ALookThatDisagreesWithEveryFitIsRefused) {
  internal::FirstLookAgreement agreement;
  for (int i = 0; i < internal::FirstLookAgreement::kMinSamples; ++i)
    agreement.Add(kKeptOffsetDisagreementPx);
  EXPECT_TRUE(agreement.Refuses(kEngineFirstLookBoundPx));
  agreement.Reset();  // a new start: a new look
  EXPECT_FALSE(agreement.Refuses(kEngineFirstLookBoundPx));
}

// The engine's lazily converted gray image (internal::LazyGray) must hold, wherever it was
// asked for, exactly the whole-frame conversion's values: the engine's CSV must not depend on
// which regions a frame's step read. Every 24-bit BGR colour appears once, on a frame whose
// size is no multiple of the tile, and regions are asked for in random, overlapping order.
TEST(LazyGrayTest, RegionsHoldTheWholeFrameConversionsValuesForEveryColour) {
  const cv::Size size(4099, 4093);  // 16.78 M pixels >= 2^24 colours
  cv::Mat frame(size, CV_8UC3);
  std::uint32_t colour = 0;
  for (int y = 0; y < size.height; ++y) {
    cv::Vec3b* row = frame.ptr<cv::Vec3b>(y);
    for (int x = 0; x < size.width; ++x, ++colour) {
      const std::uint32_t c = colour & 0xFFFFFFu;
      row[x] = cv::Vec3b(static_cast<std::uint8_t>(c), static_cast<std::uint8_t>(c >> 8),
                         static_cast<std::uint8_t>(c >> 16));
    }
  }
  cv::Mat expected;
  cv::cvtColor(frame, expected, cv::COLOR_BGR2GRAY);

  internal::LazyGray lazy;
  lazy.Begin(frame);
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> x_at(-50, size.width), y_at(-50, size.height), side(1, 300);
  constexpr int kRegions = 200;
  for (int i = 0; i < kRegions; ++i) {
    const cv::Rect region(x_at(rng), y_at(rng), side(rng), side(rng));
    lazy.Ensure(region);
    const cv::Rect inside = region & cv::Rect(cv::Point(0, 0), size);
    if (inside.area() == 0) continue;
    ASSERT_EQ(cv::norm(lazy.image()(inside), expected(inside), cv::NORM_INF), 0.0)
        << "region " << i << " " << region;
  }
  // The rest of the frame, around the regions already converted.
  lazy.EnsureAll();
  EXPECT_EQ(cv::norm(lazy.image(), expected, cv::NORM_INF), 0.0);
  lazy.End();
}

TEST(LazyGrayTest, OtherFormatsAreConvertedWholeAsToGray8Does) {
  cv::Mat bgra(37, 53, CV_8UC4);
  cv::randu(bgra, 0, 256);
  cv::Mat expected;
  ToGray8(bgra, &expected);
  internal::LazyGray lazy;
  lazy.Begin(bgra);
  EXPECT_EQ(cv::norm(lazy.image(), expected, cv::NORM_INF), 0.0);
  lazy.End();
}

TEST(EngineTest, OptionsRejectBadValuesNamingTheField) {
  Engine::Options o;
  o.max_coast_s = -1;
  try {
    Engine::Create(o);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("max_coast_s"), std::string::npos) << e.what();
  }
  o = Engine::Options{};
  o.max_markers = 0;
  EXPECT_THROW(Engine::Create(o), std::invalid_argument);
}

// The options added for fast markers, partial discs and manoeuvres are validated like the rest.
TEST(EngineTest, NewMotionAndSizeOptionsRejectBadValuesNamingTheField) {
  const auto expect_named = [](const Engine::Options& o, const std::string& field) {
    try {
      Engine::Create(o);
      ADD_FAILURE() << "expected std::invalid_argument for " << field;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  Engine::Options o;
  o.blur_speed_px_per_frame = 0;
  expect_named(o, "blur_speed_px_per_frame");
  o = Engine::Options{};
  o.blur_max_edge_sigma_px = 11;
  expect_named(o, "blur_max_edge_sigma_px");
  o = Engine::Options{};
  o.look_prior_sigma_radii = -1;
  expect_named(o, "look_prior_sigma_radii");
  o = Engine::Options{};
  o.turn_min_speed_px_per_frame = 0;
  expect_named(o, "turn_min_speed_px_per_frame");
  o = Engine::Options{};
  o.min_whole_disc_radius_ratio = 1.5;
  expect_named(o, "min_whole_disc_radius_ratio");
  o = Engine::Options{};
  o.max_radius_log_rate_per_s = 0;
  expect_named(o, "max_radius_log_rate_per_s");
  o = Engine::Options{};
  o.filter.max_accel_psd_scale = 0.5;
  expect_named(o, "max_accel_psd_scale");
  o = Engine::Options{};
  o.filter.nis_fading_weight = 0;
  expect_named(o, "nis_fading_weight");
}

TEST(EngineTest, InitRejectsCirclesOutsideTheFrameAndDuplicates) {
  auto engine = Engine::Create({});
  const cv::Mat frame(240, 320, CV_8UC3, cv::Scalar::all(50));
  try {
    engine->Init(frame, 0.0, {Circle{400, 10, 8}});
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("not inside"), std::string::npos) << e.what();
  }
  try {
    engine->Init(frame, 0.0, {Circle{100, 100, 10}, Circle{101, 100, 10}});
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("overlap"), std::string::npos) << e.what();
  }
  EXPECT_THROW(engine->Init(frame, 0.0, {Circle{100, 100, -3}}), std::invalid_argument);
  EXPECT_THROW(engine->Init(cv::Mat(), 0.0, {Circle{100, 100, 5}}), std::invalid_argument);
}

TEST(EngineTest, FrameOfAnotherSizeOrTypeGivesAnErrorStatusNotACrash) {
  const testing::RenderedSequence seq = testing::Render(TwoMarkerScene(3), false);
  std::vector<Circle> circles;
  std::vector<int> ids;
  seq.FirstFrameCircles(&circles, &ids);
  auto engine = Engine::Create({});
  engine->Init(seq.frames[0], seq.times_s[0], circles, ids);

  const FrameResult& wrong_size = engine->Process(cv::Mat(100, 100, CV_8UC3), seq.times_s[1]);
  EXPECT_FALSE(wrong_size.ok());
  EXPECT_NE(wrong_size.error.find("must match the first"), std::string::npos) << wrong_size.error;
  for (const MarkerState& m : wrong_size.markers) EXPECT_EQ(m.status, MarkerStatus::kLost);

  cv::Mat gray;
  cv::cvtColor(seq.frames[1], gray, cv::COLOR_BGR2GRAY);
  EXPECT_FALSE(engine->Process(gray, seq.times_s[1]).ok());

  const FrameResult& stale_time = engine->Process(seq.frames[1], seq.times_s[0]);
  EXPECT_FALSE(stale_time.ok());
  EXPECT_NE(stale_time.error.find("timestamp"), std::string::npos);

  // The engine recovers on the next good frame.
  const FrameResult& good = engine->Process(seq.frames[2], seq.times_s[2]);
  EXPECT_TRUE(good.ok()) << good.error;
  EXPECT_EQ(good.markers_found, 2);
}

// Tracks a two-marker sequence with the default engine from its frame-0 truth and scores it.
void TrackTwoMarkersFromFrameZero(const testing::RenderedSequence& seq, SequenceMetrics* m) {
  std::vector<Circle> circles;
  std::vector<int> ids;
  seq.FirstFrameCircles(&circles, &ids);
  ASSERT_EQ(circles.size(), 2u);
  auto engine = Engine::Create({});
  engine->Init(seq.frames[0], seq.times_s[0], circles, ids);
  std::string error;
  const std::vector<TrajectoryRow> output = testing::TrackRestOfSequence(*engine, seq, &error);
  ASSERT_TRUE(error.empty()) << error;
  *m = Evaluate(seq.truth, output);
}

TEST(EngineTest, FollowsTwoMovingMarkersWithSubPixelAccuracyAndTheirIds) {
  const testing::RenderedSequence seq = testing::Render(TwoMarkerScene(60), true);
  SequenceMetrics m;
  ASSERT_NO_FATAL_FAILURE(TrackTwoMarkersFromFrameZero(seq, &m));
  EXPECT_EQ(m.failure_events, 0);
  EXPECT_EQ(m.identity_switches, 0);
  EXPECT_LE(m.median_error_px, kMaxStaticCentreErrorPx) << m.BriefReport();
  for (const MarkerMetrics& mm : m.markers) EXPECT_EQ(mm.gt_id, mm.output_id);
}

// The test above missed issue 6's median by 2x (0.63 px) until the first look measured such
// half-rim fits (README); its truth was not at fault. The same scene with unshaded balls (flat
// discs; H.264, clutter, blur, noise and flicker as above) is tracked at a median of 0.09 px,
// so the renderer's mid-exposure truth, the timestamps the helper renders with and the
// filter's lag on a 1 px/frame marker leave at most that. What the shaded balls add is the
// refiner's bias: seeded from the true circle their fits hold half their rims and sit
// 0.3-0.5 px towards the light.
TEST(EngineTest, FollowsTwoUnshadedMovingMarkersAtTheirMidExposureTruth) {
  // Measured 0.091 px. A truth or timestamp a sixth of a frame off (0.17 px at 1 px/frame),
  // or a filter lagging by as much, would put the median above it.
  constexpr double kMaxUnshadedMedianErrorPx = 0.15;
  synth::SceneOptions scene = TwoMarkerScene(60);
  scene.lighting.shading = false;
  const testing::RenderedSequence seq = testing::Render(scene, true);
  SequenceMetrics m;
  ASSERT_NO_FATAL_FAILURE(TrackTwoMarkersFromFrameZero(seq, &m));
  EXPECT_EQ(m.failure_events, 0) << m.BriefReport();
  EXPECT_EQ(m.identity_switches, 0) << m.BriefReport();
  EXPECT_LE(m.median_error_px, kMaxUnshadedMedianErrorPx) << m.BriefReport();
}

// Issue 6, athlete seed 5: gray balls lit from above and in front on a surface as bright as
// their ambient-lit limb (there a light blue shirt). Below and beside the centre the limb has no
// step to its background, and the edges the refiner finds there are the shading's fall-off,
// 1..2.5 px inside the rim, all on one smaller circle shifted towards the light: a whole,
// well-supported fit (85 % of the rays, rms 0.26 px) that is 0.6 px off. The same two markers as
// TwoMarkerScene, on a flat background of their limb's level.
synth::SceneOptions LimbOnItsOwnLevelScene(int frames) {
  synth::SceneOptions o = TwoMarkerScene(frames);
  o.lighting.direction = cv::Vec3d(0.0, -0.5, 0.87);
  o.lighting.contact_shadow = false;
  constexpr double kAlbedo = 0.56;
  for (synth::MarkerSpec& m : o.markers) {
    m.albedo_bgr = cv::Vec3d::all(kAlbedo);
    m.specular = 0.15;  // matte plastic, as the athlete preset's
    m.shininess = 12.0;
  }
  // A flat surface facing the camera reflects ambient + diffuse * L.z; the limb, ambient only.
  const cv::Vec3d l = cv::normalize(o.lighting.direction);
  const double flat = o.lighting.ambient + o.lighting.diffuse * l[2];
  o.clutter.enabled = false;
  o.clutter.base_bgr = cv::Vec3d::all(kAlbedo * o.lighting.ambient / flat);
  return o;
}

// Such a fit is measured beside the marker's first look, which does not depend on where the
// edges are (engine.cpp, the first look of a whole rim). Here the whole dark half of each rim
// meets its own level (no contact shadow), so fits are worse than on the preset: without the
// look on whole rims the median is 0.77 px (P@1 0.63), with it 0.55 px (P@1 0.78); fits and
// look fused at equal sigmas leave about half the fits' bias. The bound lies between the two:
// it fails when whole-rim fits are trusted alone again. Issue 6's 0.35 px is not reached here
// (partial-arc fits still pull at their loosened sigma).
TEST(EngineTest, MarkersWhoseLimbMeetsABackgroundOfItsOwnLevelAreLessPulledTowardsTheLight) {
  constexpr double kMaxMedianErrorPx = 0.65;
  const testing::RenderedSequence seq = testing::Render(LimbOnItsOwnLevelScene(60), true);
  SequenceMetrics m;
  ASSERT_NO_FATAL_FAILURE(TrackTwoMarkersFromFrameZero(seq, &m));
  EXPECT_EQ(m.failure_events, 0) << m.BriefReport();
  EXPECT_EQ(m.identity_switches, 0) << m.BriefReport();
  EXPECT_LE(m.median_error_px, kMaxMedianErrorPx) << m.BriefReport();
}

// Issue 6, fast markers: two markers at 20 px/frame (240 fps, half-frame exposure, so smeared
// over 10 px) on circular orbits that touch, heading the same way where they meet and bending
// apart, the second in front of the first, which coasts behind it on its turn. The
// measurements beside the other marker before they meet are pulled towards it; when they set
// the hidden marker's turn rate, its coast ends pixels off its orbit (on the fast preset 14 px
// after 5 frames: a failure event).
synth::SceneOptions TouchingOrbitsScene(int frames) {
  synth::SceneOptions o;
  o.frame_size = {640, 480};
  o.frame_count = frames;
  o.seed = 5;
  constexpr double kSpeedPxPerFrame = 20.0;
  constexpr double kOrbitPx = 150.0;
  const double omega_rad_s = kSpeedPxPerFrame * o.fps / kOrbitPx;
  const double duration_s = frames / o.fps;
  // Both pass (320, 240) heading up at frame 20; the orbits' centres lie on either side.
  const double meeting_s = 20.0 / o.fps;
  for (int id = 0; id < 2; ++id) {
    const double sense = id == 0 ? 1.0 : -1.0;
    const cv::Point2d centre(id == 0 ? 320.0 + kOrbitPx : 320.0 - kOrbitPx, 240.0);
    const double phase = id == 0 ? CV_PI : 0.0;
    std::vector<synth::Keyframe> keys;
    for (double t = 0.0; t <= duration_s + 1e-9; t += 0.25 / o.fps) {
      const double a = phase + sense * omega_rad_s * (t - meeting_s);
      keys.push_back({t, Circle{centre.x + kOrbitPx * std::cos(a),
                                centre.y + kOrbitPx * std::sin(a), id == 0 ? 12.0 : 13.0}});
    }
    o.markers.push_back(synth::MarkerSpec::FromKeyframes(id, keys));
  }
  return o;
}

TEST(EngineTest, FastMarkerCoastingBehindAnotherStaysOnItsOrbit) {
  const testing::RenderedSequence seq = testing::Render(TouchingOrbitsScene(40), true);
  SequenceMetrics m;
  ASSERT_NO_FATAL_FAILURE(TrackTwoMarkersFromFrameZero(seq, &m));
  EXPECT_EQ(m.failure_events, 0) << m.BriefReport();
  EXPECT_EQ(m.identity_switches, 0) << m.BriefReport();
}

// A 320x240 clip in which marker 0 follows `path` (out of the frame and back) while a ball of
// its size and look, id 1, rests at `look_alike`.
testing::RenderedSequence RenderExitAndReturn(int frames, const std::vector<synth::Keyframe>& path,
                                              const Circle& look_alike) {
  synth::SceneOptions o;
  o.frame_size = {320, 240};
  o.frame_count = frames;
  o.seed = 23;
  o.markers.push_back(synth::MarkerSpec::FromKeyframes(0, path, synth::Interpolation::kLinear));
  o.markers.push_back(synth::MarkerSpec::Static(1, look_alike));
  return testing::Render(o, true);
}

// Tracks marker 0 of `seq`, which leaves the frame and comes back, from its frame-0 truth, and
// checks issue 6's rules for an exit: no ghost (`measured` while under 10 % visible, design.md),
// never reported on `look_alike` (when `predicted_counts`, not even as a prediction), and
// measured again within 10 frames of being >= 50 % visible.
void ExpectExitAndReturnWithoutTheLookAlike(const testing::RenderedSequence& seq,
                                            const Circle& look_alike, bool predicted_counts) {
  constexpr double kGhostVisible = 0.1;
  constexpr int kMaxReacquireFrames = 10;
  auto engine = Engine::Create({});
  engine->Init(seq.frames[0], seq.times_s[0], {seq.truth.front().circle}, {0});
  ASSERT_EQ(seq.truth.front().id, 0);
  int ghosts = 0, on_look_alike = 0;
  bool was_out = false;
  std::int64_t back_frame = -1, remeasured_frame = -1;
  for (std::size_t i = 1; i < seq.frames.size(); ++i) {
    const FrameResult& r = engine->Process(seq.frames[i], seq.times_s[i]);
    ASSERT_TRUE(r.ok()) << r.error;
    ASSERT_EQ(r.markers.size(), 1u);
    const MarkerState& m = r.markers[0];
    const GroundTruthRow* truth = nullptr;
    for (const GroundTruthRow& row : seq.truth) {
      if (row.frame == static_cast<std::int64_t>(i) && row.id == 0) truth = &row;
    }
    ASSERT_NE(truth, nullptr);
    if (truth->visible < kGhostVisible) {
      was_out = true;
      if (m.status == MarkerStatus::kMeasured) ++ghosts;
    }
    const bool reported = m.status == MarkerStatus::kMeasured ||
                          (predicted_counts && m.status == MarkerStatus::kPredicted);
    if (reported &&
        std::hypot(m.circle.cx - look_alike.cx, m.circle.cy - look_alike.cy) < look_alike.r)
      ++on_look_alike;
    if (was_out && back_frame < 0 && truth->visible >= 0.5) back_frame = r.frame_index;
    if (back_frame >= 0 && remeasured_frame < 0 && m.status == MarkerStatus::kMeasured &&
        std::hypot(m.circle.cx - truth->circle.cx, m.circle.cy - truth->circle.cy) <=
            truth->circle.r)
      remeasured_frame = r.frame_index;
  }
  ASSERT_TRUE(was_out);
  ASSERT_GE(back_frame, 0);
  EXPECT_EQ(ghosts, 0);
  EXPECT_EQ(on_look_alike, 0);
  ASSERT_GE(remeasured_frame, 0) << "the marker was not measured again after it came back";
  EXPECT_LE(remeasured_frame - back_frame, kMaxReacquireFrames)
      << "back in view at frame " << back_frame << ", measured at " << remeasured_frame;
}

// A marker sweeps out of the frame's left edge and comes back, while a ball of the same size
// and look rests deep inside the frame, within re-acquisition reach of the exit point. The
// marker must come back with its id, and the ball must never be reported as the marker
// (a ghost: `measured` while the marker is out of view).
TEST(EngineTest, MarkerLeavingTheFrameComesBackWithItsIdAndNoLookAlikeTakesItsPlace) {
  const Circle look_alike{150.0, 110.0, 11.0};
  const testing::RenderedSequence seq = RenderExitAndReturn(96,
                                                            {{0.0, {60.0, 200.0, 11.0}},
                                                             {0.1, {-40.0, 196.0, 11.0}},
                                                             {0.25, {-40.0, 192.0, 11.0}},
                                                             {0.45, {100.0, 184.0, 11.0}}},
                                                            look_alike);
  ExpectExitAndReturnWithoutTheLookAlike(seq, look_alike, /*predicted_counts=*/true);
}

// A marker that left the frame is not taken back by a disc that lay still inside the border
// while it was out (exits preset, seed 42: a static disc 16 px inside the left border, 32 px
// from where a marker left, held its id for 190 frames, 104 of them with the marker out). The
// look-alike here lies inside the entry margin (r + two frames at the re-acquisition speed,
// 31 px) and within the search's reach two frames after the loss; the marker comes back
// ~80 px above it and must be measured again there, not on the look-alike. (Coming back 40 px
// from it, the marker was re-acquired as a cut disc and its next fit jumped onto the still
// disc: the wide start of a re-acquired track, which this rule does not cover.)
TEST(EngineTest, MarkerThatLeftIsNotTakenBackByAStillDiscInsideTheBorder) {
  const Circle still_disc{18.0, 150.0, 11.0};  // 18 px inside the left border
  const testing::RenderedSequence seq = RenderExitAndReturn(120,
                                                            {{0.0, {60.0, 120.0, 11.0}},
                                                             {0.1, {-40.0, 118.0, 11.0}},
                                                             {0.3, {-40.0, 70.0, 11.0}},
                                                             {0.45, {100.0, 60.0, 11.0}}},
                                                            still_disc);
  ExpectExitAndReturnWithoutTheLookAlike(seq, still_disc, /*predicted_counts=*/false);
}

// A marker that left the frame comes back far from where it went out, sooner than the search's
// reach grows to it (Options::reacquire_speed_px_s), and stops just inside the border: it may
// be taken back only once the reach covers it, and must be then, though its disc has stayed in
// one place for a few frames. Scenery is told from it by what was in view on the frame it was
// lost on, not by what stayed still since: a memory of where whole discs had been seen since the
// loss refused this marker for as long as it rested (never measured again here), and missed a
// still ball whose fits alternate between two circles 6 px apart (exits, seed 42, re-encoded:
// 30 % ghosts). Here it leaves 180 px below its return point and is whole again ~10 frames
// after its loss, when the reach is ~120 px; the reach covers it ~6 frames later.
TEST(EngineTest, MarkerThatComesBackAndStopsInsideTheBorderIsTakenBack) {
  const Circle look_alike{250.0, 60.0, 11.0};  // deep inside: never a returning marker
  const testing::RenderedSequence seq = RenderExitAndReturn(72,
                                                            {{0.0, {40.0, 225.0, 11.0}},
                                                             {0.03, {-20.0, 225.0, 11.0}},
                                                             {0.04, {-20.0, 45.0, 11.0}},
                                                             {0.05, {-20.0, 45.0, 11.0}},
                                                             {0.07, {16.0, 45.0, 11.0}},
                                                             {0.3, {16.0, 45.0, 11.0}}},
                                                            look_alike);
  ExpectExitAndReturnWithoutTheLookAlike(seq, look_alike, /*predicted_counts=*/true);
}

// A marker coasts behind an occluder while a flat disc of its size and gray level sits within
// the coast's drift bound (Options::coast_drift_px_s) but off its path, and a second marker
// waits near where the first comes out. The flat disc passes every test of size, score and
// mean gray a coasting marker's candidate faces; only its look tells it from the marker (on
// the occlusion preset, seed 11, an occluder's corner took a coasting marker 82 px from its
// prediction, and the marker's ids then swapped with its neighbour's). Neither marker may be
// reported on the disc, the hidden one must be measured again soon after it comes out, and
// the waiting one must keep its place and id.
TEST(EngineTest, CoastingMarkerIsNotTakenBackByAFlatLookAlikeNorItsNeighbourByIt) {
  constexpr int kMaxReacquireFrames = 10;  // issue 6: measured again within 10 frames of >= 50 %
  constexpr double kNeighbourMaxErrorPx = 2.0;  // P@2 of issue 6: the waiting marker stays put
  synth::SceneOptions o;
  o.frame_size = {320, 240};
  o.frame_count = 90;
  o.seed = 29;
  // 2 px/frame at 240 fps: hidden behind the bar (x 120..160) for about 20 frames (0.08 s),
  // within max_coast_s, so it coasts rather than being lost.
  o.markers.push_back(synth::MarkerSpec::Linear(0, {60.0, 120.0, 11.0}, {480.0, 0.0}));
  const Circle neighbour{205.0, 96.0, 11.0};
  o.markers.push_back(synth::MarkerSpec::Static(1, neighbour));
  synth::OccluderSpec bar;
  bar.start_px = {140.0, 120.0};
  bar.size_px = {40.0, 400.0};
  o.occluders.push_back(bar);
  testing::RenderedSequence seq = testing::Render(o, true);

  // The look-alike: 35..45 px from the hidden marker's path while it coasts (its drift bound
  // reaches 11 + 800 px/s * coast time, 45 px after 10 frames), painted flat at the marker's
  // mean gray with a little noise, as a piece of background would be.
  const Circle look_alike{178.0, 158.0, 11.0};
  cv::Mat gray0;
  cv::cvtColor(seq.frames[0], gray0, cv::COLOR_BGR2GRAY);
  cv::Mat disc_mask = cv::Mat::zeros(gray0.size(), CV_8U);
  cv::circle(disc_mask, cv::Point(60, 120), 10, cv::Scalar(255), cv::FILLED);
  const double marker_gray = cv::mean(gray0, disc_mask)[0];
  cv::RNG rng(7);
  for (cv::Mat& frame : seq.frames) {
    constexpr int kShift = 4;  // sub-pixel centre for cv::circle
    cv::circle(frame,
               cv::Point(static_cast<int>(look_alike.cx * (1 << kShift)),
                         static_cast<int>(look_alike.cy * (1 << kShift))),
               static_cast<int>(look_alike.r * (1 << kShift)), cv::Scalar::all(marker_gray),
               cv::FILLED, cv::LINE_AA, kShift);
    // The noise covers the whole disc and its surround, so the disc stays flat on average.
    const int half = static_cast<int>(look_alike.r) + 4;
    const cv::Rect box(static_cast<int>(look_alike.cx) - half,
                       static_cast<int>(look_alike.cy) - half, 2 * half + 1, 2 * half + 1);
    cv::Mat noise(box.size(), CV_8UC3);
    rng.fill(noise, cv::RNG::UNIFORM, 0, 4);
    frame(box) += noise;
  }

  std::vector<Circle> circles;
  std::vector<int> ids;
  seq.FirstFrameCircles(&circles, &ids);
  ASSERT_EQ(circles.size(), 2u);
  auto engine = Engine::Create({});
  engine->Init(seq.frames[0], seq.times_s[0], circles, ids);
  int on_look_alike = 0, neighbour_off = 0;
  bool was_hidden = false;
  std::int64_t back_frame = -1, remeasured_frame = -1;
  for (std::size_t i = 1; i < seq.frames.size(); ++i) {
    const FrameResult& r = engine->Process(seq.frames[i], seq.times_s[i]);
    ASSERT_TRUE(r.ok()) << r.error;
    ASSERT_EQ(r.markers.size(), 2u);
    const GroundTruthRow* truth = nullptr;
    for (const GroundTruthRow& row : seq.truth) {
      if (row.frame == static_cast<std::int64_t>(i) && row.id == 0) truth = &row;
    }
    ASSERT_NE(truth, nullptr);
    for (const MarkerState& m : r.markers) {
      if (m.status != MarkerStatus::kLost &&
          std::hypot(m.circle.cx - look_alike.cx, m.circle.cy - look_alike.cy) < look_alike.r)
        ++on_look_alike;
      if (m.id == 1 &&
          std::hypot(m.circle.cx - neighbour.cx, m.circle.cy - neighbour.cy) > kNeighbourMaxErrorPx)
        ++neighbour_off;
      if (m.id != 0) continue;
      if (truth->visible == 0.0) was_hidden = true;
      if (was_hidden && back_frame < 0 && truth->visible >= 0.5) back_frame = r.frame_index;
      if (back_frame >= 0 && remeasured_frame < 0 && m.status == MarkerStatus::kMeasured &&
          std::hypot(m.circle.cx - truth->circle.cx, m.circle.cy - truth->circle.cy) <= 1.0)
        remeasured_frame = r.frame_index;
    }
  }
  ASSERT_TRUE(was_hidden);
  ASSERT_GE(back_frame, 0);
  EXPECT_EQ(on_look_alike, 0);
  EXPECT_EQ(neighbour_off, 0);
  ASSERT_GE(remeasured_frame, 0) << "the hidden marker was not measured again after it came out";
  EXPECT_LE(remeasured_frame - back_frame, kMaxReacquireFrames)
      << "out at frame " << back_frame << ", measured at " << remeasured_frame;
}

TEST(EngineTest, AcquiringMoreMarkersThanExistAcquiresWhatExistsAndSaysSo) {
  // No clutter: the scene holds exactly two spheres (clutter would add other balls).
  synth::SceneOptions scene = TwoMarkerScene(2);
  scene.clutter.enabled = false;
  const testing::RenderedSequence seq = testing::Render(scene, false);
  auto engine = Engine::Create({});
  const int found = engine->Acquire(seq.frames[0], seq.times_s[0], 6);
  EXPECT_EQ(found, 2);
  EXPECT_EQ(engine->InitialResult().markers_requested, 6);
  EXPECT_EQ(engine->InitialResult().markers_found, found);
  const FrameResult& next = engine->Process(seq.frames[1], seq.times_s[1]);
  EXPECT_EQ(next.markers_requested, 6);
  EXPECT_EQ(next.markers_found, 2);
}

TEST(EngineTest, AcquisitionRankingOptionsRejectBadValuesNamingTheField) {
  Engine::Options o;
  o.acquisition_contrast_ratio = 1.5;
  try {
    Engine::Create(o);
    ADD_FAILURE() << "expected std::invalid_argument for acquisition_contrast_ratio";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("acquisition_contrast_ratio"), std::string::npos);
  }
  o = Engine::Options{};
  o.acquisition_radius_log_sigma = 0;
  try {
    Engine::Create(o);
    ADD_FAILURE() << "expected std::invalid_argument for acquisition_radius_log_sigma";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("acquisition_radius_log_sigma"), std::string::npos);
  }
}

// A marker lost for good (gone from view) must not keep a ball that it cannot take back from
// being acquired near where it was lost. Before, every candidate within a lost marker's reach
// (max_reacquire_distance_px, reached 0.08 s after the loss at 240 fps) was left to it, also
// one of another look, which re-acquisition then refused: on av1 three markers lost for good
// kept the balls of other colours in their reach from being acquired for the rest of the
// clip. Here a bright ball is acquired, vanishes and is lost; a much darker ball then appears
// 120 px away and must be acquired, as a new marker, within the acquisition interval.
TEST(EngineTest, ABallUnlikeALostMarkerNearWhereItWasLostIsAcquired) {
  constexpr double kFps = 240.0;
  constexpr int kFrames = 180;
  constexpr int kFirstGoneFrame = 20;   // the bright ball vanishes (lost 0.25 s later)
  constexpr int kFirstDarkFrame = 120;  // the dark ball appears, its bright one long lost
  // acquisition_interval_s (0.1 s = 24 frames) plus two frames for the new track's start.
  constexpr int kMaxFramesToAcquire = 26;
  constexpr double kMatchPx = 2.0;  // a whole sharp disc of 12 px: fits are within tenths
  const Circle bright{200.0, 240.0, 12.0};
  const Circle dark{320.0, 240.0, 12.0};
  auto render = [&](int f) {
    cv::Mat frame(480, 640, CV_8UC3, cv::Scalar(40, 40, 40));
    // Gray levels of the two balls on a 40 background: relative disc means 5.7 and 3.0, half
    // apart, far outside appearance_tolerance (0.3), so the lost marker may not take the dark
    // one back (LooksLike).
    if (f < kFirstGoneFrame)
      cv::circle(frame, cv::Point(200, 240), 12, cv::Scalar(230, 230, 230), cv::FILLED,
                 cv::LINE_AA);
    if (f >= kFirstDarkFrame)
      cv::circle(frame, cv::Point(320, 240), 12, cv::Scalar(120, 120, 120), cv::FILLED,
                 cv::LINE_AA);
    cv::GaussianBlur(frame, frame, cv::Size(5, 5), 0.8);
    return frame;
  };
  auto engine = Engine::Create({});
  ASSERT_EQ(engine->Acquire(render(0), 0.0, 2), 1);
  const MarkerState& first = engine->InitialResult().markers.front();
  ASSERT_LE(std::hypot(first.circle.cx - bright.cx, first.circle.cy - bright.cy), kMatchPx);
  int acquired_frame = -1;
  bool lost_marker_on_dark = false;
  for (int f = 1; f < kFrames; ++f) {
    const FrameResult& r = engine->Process(render(f), f / kFps, f);
    ASSERT_TRUE(r.ok()) << r.error;
    for (const MarkerState& m : r.markers) {
      if (m.status != MarkerStatus::kMeasured) continue;
      if (std::hypot(m.circle.cx - dark.cx, m.circle.cy - dark.cy) > kMatchPx) continue;
      if (m.id == first.id) lost_marker_on_dark = true;
      if (acquired_frame < 0) acquired_frame = f;
    }
  }
  EXPECT_FALSE(lost_marker_on_dark) << "the lost bright marker took the dark ball";
  ASSERT_GE(acquired_frame, 0) << "the dark ball was never acquired";
  EXPECT_LE(acquired_frame - kFirstDarkFrame, kMaxFramesToAcquire)
      << "appeared at frame " << kFirstDarkFrame << ", acquired at " << acquired_frame;
}

// Automatic acquisition, the README's main command without --init-file: on an athlete-like
// clip through H.264 (six gray markers on the arms, a wheelchair with spokes and hubs behind)
// Acquire must pick the six markers, not a hub or a circle of spokes, and follow them about
// as well as a run initialised from the truth (P@1 0.997 on these clips; 0.83 with one
// non-marker acquired, the behaviour this test guards against). Two seeds: two scenes.
TEST(EngineTest, AutomaticAcquisitionOnAnAthleteClipFindsTheMarkersAndNothingElse) {
  constexpr int kFrames = 48;
  constexpr double kMinAutoPrecisionAt1 = 0.95;
  constexpr int kMaxSpuriousOutputs = 0;
  for (const std::uint64_t seed : {2019u, 7u}) {
    SCOPED_TRACE("athlete preset, seed " + std::to_string(seed));
    const testing::RenderedSequence seq = testing::RenderPreset("athlete", kFrames, seed);
    std::vector<Circle> circles;
    std::vector<int> ids;
    seq.FirstFrameCircles(&circles, &ids);
    auto engine = Engine::Create({});
    const int wanted = static_cast<int>(circles.size());
    EXPECT_EQ(engine->Acquire(seq.frames[0], seq.times_s[0], wanted), wanted);
    std::string error;
    const std::vector<TrajectoryRow> output = testing::TrackRestOfSequence(*engine, seq, &error);
    ASSERT_TRUE(error.empty()) << error;
    const SequenceMetrics m = Evaluate(seq.truth, output);
    std::cout << "seed " << seed << ": " << m.BriefReport() << "\n";
    EXPECT_LE(m.spurious_outputs, kMaxSpuriousOutputs) << m.BriefReport();
    EXPECT_GE(m.precision_at_1px, kMinAutoPrecisionAt1) << m.BriefReport();
    for (const MarkerMetrics& mm : m.markers) EXPECT_GE(mm.output_id, 0) << "GT " << mm.gt_id;
  }
}

TEST(EngineTest, SmoothedTrajectoryHasOneRowPerMarkerPerFrame) {
  const testing::RenderedSequence seq = testing::Render(TwoMarkerScene(30), false);
  std::vector<Circle> circles;
  std::vector<int> ids;
  seq.FirstFrameCircles(&circles, &ids);
  Engine::Options o;
  o.record_for_smoothing = true;
  auto engine = Engine::Create(o);
  engine->Init(seq.frames[0], seq.times_s[0], circles, ids);
  const std::vector<TrajectoryRow> filtered = testing::TrackRestOfSequence(*engine, seq);
  const std::vector<TrajectoryRow> smoothed = engine->SmoothedTrajectory();
  ASSERT_EQ(smoothed.size(), filtered.size());
  const SequenceMetrics f = Evaluate(seq.truth, filtered);
  const SequenceMetrics s = Evaluate(seq.truth, smoothed);
  EXPECT_LE(s.median_error_px, f.median_error_px + 0.02) << "smoothing must not hurt";
}

// Issue 6: Process allocates nothing in steady state (after the first frames have sized every
// scratch buffer), on the ROI path the markers take on almost every frame.
TEST(EngineTest, ProcessAllocatesNothingInSteadyState) {
  constexpr int kWarmUpFrames = 30;
  constexpr std::int64_t kMaxSteadyStateAllocations = 0;
  const testing::RenderedSequence seq = testing::Render(TwoMarkerScene(90), false);
  std::vector<Circle> circles;
  std::vector<int> ids;
  seq.FirstFrameCircles(&circles, &ids);
  auto engine = Engine::Create({});
  engine->Init(seq.frames[0], seq.times_s[0], circles, ids);
  for (int i = 1; i < kWarmUpFrames; ++i) engine->Process(seq.frames[i], seq.times_s[i]);
  int measured = 0;
  testing::AllocationCountingScope counting;
  for (std::size_t i = kWarmUpFrames; i < seq.frames.size(); ++i) {
    const FrameResult& r = engine->Process(seq.frames[i], seq.times_s[i]);
    for (const MarkerState& m : r.markers) measured += m.status == MarkerStatus::kMeasured;
  }
  counting.Finish();
  std::cout << "steady state: " << counting.HeapAllocations() << " heap and "
            << counting.MatAllocations() << " cv::Mat allocations over "
            << seq.frames.size() - kWarmUpFrames << " frames (" << measured
            << " measured marker-frames)\n";
  EXPECT_GT(measured, 0);
  EXPECT_LE(counting.HeapAllocations(), kMaxSteadyStateAllocations);
  EXPECT_LE(counting.MatAllocations(), kMaxSteadyStateAllocations);
}

// Same frames, same trajectory: nothing of an earlier engine (nor of the heap it freed) may
// reach a later one in the same process, as in capture software that restarts tracking.
TEST(EngineTest, SameFramesGiveTheSameTrajectoryWhateverRanBeforeInTheProcess) {
  const testing::RenderedSequence seq = testing::Render(TwoMarkerScene(40), false);
  synth::SceneOptions other_scene = TwoMarkerScene(40);
  other_scene.seed = 12;
  other_scene.markers[0] = synth::MarkerSpec::Linear(0, {60.0, 60.0, 16.0}, {150.0, 90.0});
  const testing::RenderedSequence other = testing::Render(other_scene, false);
  const auto run = [](const testing::RenderedSequence& s) {
    std::vector<Circle> circles;
    std::vector<int> ids;
    s.FirstFrameCircles(&circles, &ids);
    auto engine = Engine::Create({});
    engine->Init(s.frames[0], s.times_s[0], circles, ids);
    return testing::TrackRestOfSequence(*engine, s);
  };
  const std::vector<TrajectoryRow> first = run(seq);
  run(other);
  const std::vector<TrajectoryRow> again = run(seq);
  ASSERT_EQ(first.size(), again.size());
  for (std::size_t i = 0; i < first.size(); ++i) {
    SCOPED_TRACE("row " + std::to_string(i));
    EXPECT_EQ(first[i].frame, again[i].frame);
    EXPECT_EQ(first[i].id, again[i].id);
    EXPECT_EQ(first[i].status, again[i].status);
    if (first[i].status == MarkerStatus::kLost) continue;
    // Bit-identical, not merely close: a difference means state leaked between runs.
    EXPECT_EQ(first[i].circle.cx, again[i].circle.cx);
    EXPECT_EQ(first[i].circle.cy, again[i].circle.cy);
    EXPECT_EQ(first[i].circle.r, again[i].circle.r);
  }
}

// Issue 6, real footage: automatic acquisition on ../shared/data/real/av1 (ten balls, two
// white, two pink and six orange, rolled and thrown over a white table, and an unlabelled
// globe; README.md there). The engine is given no signature: the default (a gray ball) is all
// it knows of the markers, so it must find coloured balls by their shape.
//
// Scored as a detector is (MarkerDetectorAcceptance.RealBallsAv1): a labelled centre is
// recalled when a `measured` output of its frame lies within kMatchPx; precision is the share
// of `measured` outputs within kMatchPx of a label of their frame. Identity switches are
// sphere_eval's (CLEAR-MOT, gated at the labels' nominal r = 12 px).
TEST(EngineRealFootageTest, AutomaticAcquisitionFindsTheRealBallsOfAv1) {
  // The clip gives no frame rate. 20 fps from the falling balls: ~13 px/frame^2 of vertical
  // acceleration at ~0.6 px/mm (a 40 mm ball is ~24 px across) is g at a 0.047 s frame period.
  constexpr double kFps = 20.0;
  constexpr int kBalls = 10;
  constexpr double kMatchPx = 3.0;  // the detector acceptance's tolerance on the same labels
  // Floors: main before this test threw on frame 22 (a look-only marker's radius ran below
  // zero), having recalled 6 labels (precision 0.076); with that fixed, acquisition by colour
  // alone scored recall 0.059 (16 of 273) and precision 0.072 (16 of 223); at the image
  // sequence's 240 fps default it acquired no ball at all. This engine: 0.125 and 0.125. The
  // floors lie between, a few labels below today's figures, because the clip is chaotic for a
  // tracker built for 240 fps (balls move 30-60 px a frame and bounce): at 15 and 30 fps the
  // figures are 0.161 / 0.149 and 0.132 / 0.120. Then 0.136 / 0.155 (37 of 273, 37 of 238);
  // with look-only chains anchored on the marker's appearance, far fits asked to look like it
  // and lost markers reserving only what they may take back: 0.179 / 0.259 (49 of 273, 49 of
  // 189). The floors are a few labels below those figures.
  constexpr double kMinRecall = 0.16;
  constexpr double kMinPrecision = 0.23;
  // Not an improvement claim (main switched 2 on its 6 recalled labels): a guard against
  // tracks hopping between balls, at twice today's 3.
  constexpr int kMaxIdentitySwitches = 6;
  const std::filesystem::path dir = std::filesystem::path(SPHERE_REAL_DATA_DIR) / "av1";
  if (!std::filesystem::exists(dir / "gt.csv")) GTEST_SKIP() << "no real data at " << dir;
  const std::vector<GroundTruthRow> truth = ReadGroundTruthCsv((dir / "gt.csv").string());
  std::map<std::int64_t, std::vector<Circle>> labels;
  for (const GroundTruthRow& row : truth) labels[row.frame].push_back(row.circle);

  Engine::Options options;
  options.max_markers = kBalls;
  auto engine = Engine::Create(options);
  std::vector<TrajectoryRow> rows;
  for (int f = 0;; ++f) {
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.jpg", f);
    const std::filesystem::path path = dir / "frames" / name;
    if (!std::filesystem::exists(path)) break;
    const cv::Mat frame = cv::imread(path.string(), cv::IMREAD_COLOR);
    ASSERT_FALSE(frame.empty()) << path;
    const double time_s = f / kFps;
    if (f == 0) {
      engine->Acquire(frame, time_s, kBalls, 0);
      AppendTrajectoryRows(engine->InitialResult(), &rows);
    } else {
      const FrameResult& result = engine->Process(frame, time_s, f);
      ASSERT_TRUE(result.ok()) << "frame " << f << ": " << result.error;
      AppendTrajectoryRows(result, &rows);
    }
  }
  ASSERT_FALSE(rows.empty());

  std::map<std::int64_t, std::vector<Circle>> outputs;
  for (const TrajectoryRow& row : rows) {
    if (row.status == MarkerStatus::kMeasured) outputs[row.frame].push_back(row.circle);
  }
  // Of the circles of `from`, how many (into *total), and how many have a circle of `to` on
  // the same frame within kMatchPx (into *matched).
  auto count_matched = [&](std::map<std::int64_t, std::vector<Circle>>& from,
                           std::map<std::int64_t, std::vector<Circle>>& to, int* total,
                           int* matched) {
    for (const auto& [frame, circles] : from) {
      for (const Circle& c : circles) {
        ++*total;
        const std::vector<Circle>& others = to[frame];
        if (std::any_of(others.begin(), others.end(), [&](const Circle& o) {
              return std::hypot(o.cx - c.cx, o.cy - c.cy) <= kMatchPx;
            }))
          ++*matched;
      }
    }
  };
  int labelled = 0, recalled = 0, measured = 0, correct = 0;
  count_matched(labels, outputs, &labelled, &recalled);
  count_matched(outputs, labels, &measured, &correct);
  const double recall = static_cast<double>(recalled) / std::max(1, labelled);
  const double precision = static_cast<double>(correct) / std::max(1, measured);
  const SequenceMetrics m = Evaluate(truth, rows);
  std::printf(
      "engine on real av1 (automatic acquisition, %d balls, %.0f fps): recall %.3f (%d / %d) at "
      "<= %.0f px, precision %.3f (%d / %d), %d identity switches\n",
      kBalls, kFps, recall, recalled, labelled, kMatchPx, precision, correct, measured,
      m.identity_switches);
  EXPECT_GE(recall, kMinRecall);
  EXPECT_GE(precision, kMinPrecision);
  EXPECT_LE(m.identity_switches, kMaxIdentitySwitches) << m.BriefReport();
}

}  // namespace
}  // namespace sphere
