// Calibration tests (issue 8): held-out improvement on scenes whose look differs from the
// defaults, Kalman noise recovery, end to end, bad input.
#include "sphere/calibration.hpp"

#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <random>

#include <gtest/gtest.h>
#include <Eigen/Cholesky>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "sphere/engine_config.hpp"
#include "sphere/metrics.hpp"
#include "sphere/synthetic_scene.hpp"
#include "sphere/trajectory_io.hpp"
#include "support/look_scenes.hpp"

namespace sphere {
namespace {

// Issue 8 "Done when".
constexpr double kMaxNoiseRelativeError = 0.20;  // Kalman noise recovered within 20 %

// Short clips: labelled frames are spread over the clip so fit and check frames differ in pose.
constexpr int kClipFrames = 240;

// --- Kalman noise --------------------------------------------------------------------------

// Simulates the filter's own model exactly: white acceleration integrated over each frame
// (x_{k+1} = F x_k + w, w ~ N(0, Q(dt))), measured with known white noise.
std::vector<MeasuredTrack> SimulateTracks(const KalmanFilter::Options& truth, double sigma_pos_px,
                                          double sigma_r_px, int tracks, int steps, double dt_s,
                                          std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  const KalmanFilter filter(truth);
  const KalmanFilter::Transition f = KalmanFilter::TransitionFor(dt_s);
  const KalmanFilter::Covariance q = filter.ProcessNoiseFor(dt_s);
  const Eigen::LLT<KalmanFilter::Covariance> llt(q);
  const KalmanFilter::Covariance l = llt.matrixL();
  std::vector<MeasuredTrack> out;
  for (int t = 0; t < tracks; ++t) {
    KalmanFilter::State x;
    x << 400.0, 240.0, 300.0 * unit(rng), 300.0 * unit(rng), 15.0, 0.0;
    MeasuredTrack track;
    for (int k = 0; k < steps; ++k) {
      if (k > 0) {
        KalmanFilter::State w;
        for (int i = 0; i < 6; ++i) w[i] = unit(rng);
        x = f * x + l * w;
      }
      track.times_s.push_back(k * dt_s);
      track.circles.push_back(Circle{x[0] + sigma_pos_px * unit(rng),
                                     x[1] + sigma_pos_px * unit(rng),
                                     x[4] + sigma_r_px * unit(rng)});
    }
    out.push_back(std::move(track));
  }
  return out;
}

TEST(KalmanNoiseFitTest, RecoversSimulatedNoiseWithin20Percent) {
  KalmanFilter::Options truth;
  truth.position_accel_psd = 4.0e6;  // px^2/s^3, the engine's default regime
  truth.radius_accel_psd = 1.0e5;
  constexpr double kTrueSigmaPosPx = 0.3, kTrueSigmaRPx = 0.2;
  const std::vector<MeasuredTrack> tracks =
      SimulateTracks(truth, kTrueSigmaPosPx, kTrueSigmaRPx, 8, 500, 1.0 / 240.0, 7);
  KalmanNoiseFitOptions options;
  // Start far from the truth (factors 4-10) so the test says something about convergence.
  options.start_filter.position_accel_psd = 4.0e5;
  options.start_filter.radius_accel_psd = 1.0e6;
  options.start_position_sigma_px = 1.2;
  options.start_radius_sigma_px = 0.05;
  const KalmanNoiseFit fit = FitKalmanNoise(tracks, options);
  std::printf("q_pos %.4g q_r %.4g sigma_pos %.4g sigma_r %.4g, NLL %.4f -> %.4f, %d iterations\n",
              fit.position_accel_psd, fit.radius_accel_psd, fit.position_sigma_px,
              fit.radius_sigma_px, fit.initial_nll, fit.final_nll, fit.iterations);
  auto rel = [](double a, double b) { return std::abs(a - b) / b; };
  EXPECT_LT(rel(fit.position_accel_psd, truth.position_accel_psd), kMaxNoiseRelativeError);
  EXPECT_LT(rel(fit.radius_accel_psd, truth.radius_accel_psd), kMaxNoiseRelativeError);
  EXPECT_LT(rel(fit.position_sigma_px, kTrueSigmaPosPx), kMaxNoiseRelativeError);
  EXPECT_LT(rel(fit.radius_sigma_px, kTrueSigmaRPx), kMaxNoiseRelativeError);
  EXPECT_LT(fit.final_nll, fit.initial_nll);
}

TEST(KalmanNoiseFitTest, TooFewInnovationsIsAnErrorSayingHowMany) {
  const std::vector<MeasuredTrack> tracks =
      SimulateTracks(KalmanFilter::Options{}, 0.3, 0.2, 1, 6, 1.0 / 240.0, 3);
  try {
    FitKalmanNoise(tracks);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("at least 10"), std::string::npos) << e.what();
  }
}

// --- Discrete parameters and the split ------------------------------------------------------

// Four frames of two plain markers of radii r0 and r1 moving over a noisy 320x240 frame, with
// their true circles.
void RenderTwoMarkers(std::uint64_t seed, double r0, double r1, std::vector<cv::Mat>* frames,
                      std::vector<std::vector<Circle>>* circles) {
  synth::SceneOptions o;
  o.frame_size = {320, 240};
  o.frame_count = 8;
  o.seed = seed;
  synth::DisableEffects(&o);
  o.camera.noise = true;
  o.markers.push_back(synth::MarkerSpec::Linear(0, {90.3, 120.6, r0}, {240.0, 0.0}));
  o.markers.push_back(synth::MarkerSpec::Linear(1, {220.4, 100.2, r1}, {-200.0, 24.0}));
  const synth::SceneRenderer renderer(o);
  for (int i = 0; i < 4; ++i) {
    cv::Mat bgr;
    std::vector<GroundTruthRow> truth;
    renderer.Render(i * 2, &bgr, &truth);
    frames->push_back(bgr);
    circles->push_back({truth[0].circle, truth[1].circle});
  }
}

TEST(HoughParameterSearchTest, DiscreteParametersAreEnumeratedAndTheWorkingSourceChosen) {
  std::vector<cv::Mat> frames;
  std::vector<std::vector<Circle>> circles;
  RenderTwoMarkers(3, 14.0, 16.0, &frames, &circles);
  MarkerDetector::Options start;
  start.source = DetectorSource::kHsv;
  // A signature that matches nothing here: only an edge-based source can find the markers, so
  // the enumeration must leave kHsv.
  start.hsv.signature.val_min = 250;
  HoughParameterSearchOptions options;
  options.fit_score_weights = false;
  const HoughParameterSearchResult result = SearchHoughParameters(start, frames, circles, options);
  // kHsv x downscales {1, 2} + (kBoth, kHough) x 2 methods x 2 dp x downscales {1, 2}.
  constexpr std::size_t kExpectedCombinations = 2 + 2 * 2 * 2 * 2;
  EXPECT_EQ(result.choices.size(), kExpectedCombinations);
  EXPECT_NE(result.options.source, DetectorSource::kHsv);
  EXPECT_LT(result.after.error, result.before.error);
  EXPECT_EQ(result.after.recall, 1.0);
}

// Labels with a nominal radius (real footage marked with clicks, av1's r = 12 for every ball):
// radius windows drawn from them exclude the markers, and the search must not hand back a
// detector worse than the one it started from.
TEST(HoughParameterSearchTest, NeverEndsWorseThanItsStartOnTheFittedFrames) {
  std::vector<cv::Mat> frames;
  std::vector<std::vector<Circle>> nominal;
  RenderTwoMarkers(4, 24.0, 26.0, &frames, &nominal);
  constexpr double kNominalRadiusPx = 8.0;  // a third of the true radii
  for (auto& circles : nominal)
    for (Circle& c : circles) c.r = kNominalRadiusPx;
  HoughParameterSearchOptions options;
  options.fit_score_weights = false;
  const HoughParameterSearchResult result =
      SearchHoughParameters(MarkerDetector::Options{}, frames, nominal, options);
  EXPECT_LE(result.after.error, result.before.error);
}

TEST(CalibrationSplitTest, DeterministicBySeedAndNeitherSetEmpty) {
  std::vector<int> fit_a, check_a, fit_b, check_b, fit_c, check_c;
  SplitFitCheck(30, 0.7, 5, &fit_a, &check_a);
  SplitFitCheck(30, 0.7, 5, &fit_b, &check_b);
  SplitFitCheck(30, 0.7, 6, &fit_c, &check_c);
  EXPECT_EQ(fit_a, fit_b);
  EXPECT_EQ(check_a, check_b);
  EXPECT_NE(fit_a, fit_c);
  EXPECT_EQ(fit_a.size(), 21u);
  EXPECT_EQ(check_a.size(), 9u);
  SplitFitCheck(3, 0.99, 1, &fit_a, &check_a);
  EXPECT_EQ(fit_a.size(), 2u);
  EXPECT_EQ(check_a.size(), 1u);
}

// --- End to end -----------------------------------------------------------------------------

enum class EngineStart { kFromTruth, kAutomaticAcquisition };

// The engine over the frames that were not labelled, started from the truth of the first frame
// or, as sphere_tracker does with only a video given, by acquiring the markers itself.
SequenceMetrics RunEngine(const Engine::Options& options, const std::vector<cv::Mat>& frames,
                          const std::vector<double>& times_s,
                          const std::vector<std::vector<GroundTruthRow>>& truth,
                          const std::vector<bool>& labelled, EngineStart start) {
  auto engine = Engine::Create(options);
  std::vector<Circle> circles;
  std::vector<int> ids;
  for (const GroundTruthRow& row : truth[0]) {
    circles.push_back(row.circle);
    ids.push_back(row.id);
  }
  if (start == EngineStart::kFromTruth) {
    engine->Init(frames[0], times_s[0], circles, ids, 0);
  } else {
    engine->Acquire(frames[0], times_s[0], static_cast<int>(circles.size()), 0);
  }
  std::vector<TrajectoryRow> output;
  std::vector<GroundTruthRow> scored_truth;
  for (std::size_t i = 1; i < frames.size(); ++i) {
    const FrameResult& r = engine->Process(frames[i], times_s[i], static_cast<std::int64_t>(i));
    if (labelled[i]) continue;
    AppendTrajectoryRows(r, &output);
    scored_truth.insert(scored_truth.end(), truth[i].begin(), truth[i].end());
  }
  return Evaluate(scored_truth, output);
}

TEST(CalibrationEndToEndTest, CalibratedConfigImprovesEnginePrecisionOnTheRestOfTheClip) {
  constexpr int kFrames = 120;
  constexpr int kLabels = 8;
  synth::SceneOptions scene = testing::LookScene("coloured", kClipFrames, 9);
  scene.frame_count = kFrames;
  const synth::SceneRenderer renderer(scene);
  std::vector<cv::Mat> frames(kFrames);
  std::vector<double> times_s(kFrames);
  std::vector<std::vector<GroundTruthRow>> truth(kFrames);
  for (int i = 0; i < kFrames; ++i) {
    renderer.Render(i, &frames[static_cast<std::size_t>(i)], &truth[static_cast<std::size_t>(i)]);
    times_s[static_cast<std::size_t>(i)] = renderer.FrameTime(i);
  }
  std::vector<LabelledFrame> labelled;
  std::vector<bool> is_labelled(kFrames, false);
  for (int k = 0; k < kLabels; ++k) {
    const int i = k * (kFrames / kLabels);
    is_labelled[static_cast<std::size_t>(i)] = true;
    LabelledFrame f;
    f.frame_index = i;
    f.time_s = times_s[static_cast<std::size_t>(i)];
    f.image = frames[static_cast<std::size_t>(i)];
    for (const GroundTruthRow& row : truth[static_cast<std::size_t>(i)])
      if (row.visible >= 0.5) f.markers.push_back(row);
    labelled.push_back(std::move(f));
  }
  std::size_t next = 0;
  const FrameSource clip = [&](cv::Mat* frame, std::int64_t* index, double* time_s) {
    if (next >= frames.size()) return false;
    *frame = frames[next];
    *index = static_cast<std::int64_t>(next);
    *time_s = times_s[next];
    ++next;
    return true;
  };
  const CalibrationResult result = Calibrate(Engine::Options{}, labelled, clip, {});
  EXPECT_TRUE(result.summary.noise_fitted) << result.summary.message;
  std::printf("%s", result.summary.BriefReport().c_str());

  // The written config is what sphere_tracker --config reads.
  const std::string path =
      (std::filesystem::temp_directory_path() / "calibration_test_config.yaml").string();
  SaveEngineConfig(path, result.options);
  const Engine::Options loaded = LoadEngineConfig(path);
  std::filesystem::remove(path);
  EXPECT_EQ(loaded.detection.hsv.signature.hue_min, result.options.detection.hsv.signature.hue_min);

  for (const EngineStart start : {EngineStart::kFromTruth, EngineStart::kAutomaticAcquisition}) {
    const SequenceMetrics before =
        RunEngine(Engine::Options{}, frames, times_s, truth, is_labelled, start);
    const SequenceMetrics after = RunEngine(loaded, frames, times_s, truth, is_labelled, start);
    std::printf("%s: precision@1px %.3f -> %.3f, lost %.3f -> %.3f, identity switches %d -> %d\n",
                start == EngineStart::kFromTruth ? "from truth" : "acquired",
                before.precision_at_1px, after.precision_at_1px, before.lost_share,
                after.lost_share, before.identity_switches, after.identity_switches);
    // Started from the truth, the default detector already follows these markers (colour plays
    // no part once the ROI is known): the calibration earns its keep where a lab needs it, in
    // finding orange markers the default gray signature cannot see.
    if (start == EngineStart::kAutomaticAcquisition) {
      EXPECT_GT(after.precision_at_1px, before.precision_at_1px);
      EXPECT_LT(after.lost_share, before.lost_share);
    }
  }
}

// --- Bad input ------------------------------------------------------------------------------

class CalibrationBadInputTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("calibration_bad_input_" +
            std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
    for (int i = 0; i < kVideoFrames; ++i) {
      char name[32];
      std::snprintf(name, sizeof(name), "%06d.png", i);
      cv::Mat frame(48, 64, CV_8UC3, cv::Scalar::all(40));
      cv::circle(frame, {32, 24}, 8, cv::Scalar::all(200), -1);
      ASSERT_TRUE(cv::imwrite((dir_ / name).string(), frame));
    }
    video_ = (dir_ / "%06d.png").string();
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::string WriteCsv(const std::string& text) {
    const std::string path = (dir_ / "labels.csv").string();
    std::ofstream(path) << text;
    return path;
  }
  static constexpr int kVideoFrames = 5;
  std::filesystem::path dir_;
  std::string video_;
};

TEST_F(CalibrationBadInputTest, MalformedRowReportsItsLine) {
  const std::string csv = WriteCsv("frame,id,cx,cy,r\n0,0,32,24,8\n1,0,abc,24,8\n2,0,32,24,8\n");
  try {
    LoadLabelledFrames(video_, csv);
    FAIL() << "expected CsvError";
  } catch (const CsvError& e) {
    EXPECT_EQ(e.line(), 3);
    EXPECT_NE(std::string(e.what()).find(":3:"), std::string::npos) << e.what();
  }
}

TEST_F(CalibrationBadInputTest, LabelOutsideTheFrameIsNamed) {
  const std::string csv = WriteCsv("frame,id,cx,cy,r\n0,0,32,24,8\n1,0,200,24,8\n2,0,32,24,8\n");
  try {
    LoadLabelledFrames(video_, csv);
    FAIL() << "expected CalibrationInputError";
  } catch (const CalibrationInputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("outside"), std::string::npos) << what;
    EXPECT_NE(what.find("frame 1"), std::string::npos) << what;
    EXPECT_NE(what.find("64x48"), std::string::npos) << what;
  }
}

TEST_F(CalibrationBadInputTest, LabelPastTheEndOfTheVideoIsNamed) {
  const std::string csv = WriteCsv("frame,id,cx,cy,r\n0,0,32,24,8\n1,0,32,24,8\n9,0,32,24,8\n");
  try {
    LoadLabelledFrames(video_, csv);
    FAIL() << "expected CalibrationInputError";
  } catch (const CalibrationInputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("frame 9"), std::string::npos) << what;
    EXPECT_NE(what.find("ends after 5 frames"), std::string::npos) << what;
  }
}

TEST_F(CalibrationBadInputTest, FewerThanThreeLabelledFramesSaysHowManyAreNeeded) {
  const std::string csv = WriteCsv("frame,id,cx,cy,r\n0,0,32,24,8\n1,0,32,24,8\n");
  try {
    LoadLabelledFrames(video_, csv);
    FAIL() << "expected CalibrationInputError";
  } catch (const CalibrationInputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("at least 3 annotated frames"), std::string::npos) << what;
    EXPECT_NE(what.find("labels 2"), std::string::npos) << what;
  }
  std::vector<LabelledFrame> two(2);
  EXPECT_THROW(Calibrate(Engine::Options{}, two, {}, {}), CalibrationInputError);
}

TEST_F(CalibrationBadInputTest, VideoThatCannotBeOpenedSaysSo) {
  const std::string csv = WriteCsv("frame,id,cx,cy,r\n0,0,32,24,8\n1,0,32,24,8\n2,0,32,24,8\n");
  try {
    LoadLabelledFrames((dir_ / "missing.mp4").string(), csv);
    FAIL() << "expected CalibrationInputError";
  } catch (const CalibrationInputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("cannot open the video"), std::string::npos) << what;
    EXPECT_NE(what.find("missing.mp4"), std::string::npos) << what;
  }
  // And a good input loads every labelled frame.
  const std::vector<LabelledFrame> labelled = LoadLabelledFrames(video_, csv);
  ASSERT_EQ(labelled.size(), 3u);
  EXPECT_EQ(labelled[2].frame_index, 2);
  EXPECT_EQ(labelled[2].image.cols, 64);
}

}  // namespace
}  // namespace sphere
