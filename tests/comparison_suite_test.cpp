// The comparison suite on a tiny configuration (one preset, 30 frames, two OpenCV peers, the
// Hough baseline and a two-gain brightness study): every output is written and readable and
// the figures are sane, with the engine at least as precise as each peer (issue 9).
#include "sphere/comparison_suite.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

namespace sphere {
namespace {

constexpr int kFrames = 30;
constexpr int kBrightnessFrames = 12;  // the brightness study only needs to run, not to score
constexpr int kPeerRepeats = 2;
constexpr std::uint64_t kSeed = 2019;
constexpr int kAthleteMarkers = 6;
// The engine on 30 frames of the athlete clip through H.264 (issue 6 asks <= 0.25 px median
// on the presets; a short clip is kept a little looser than that for codec noise).
constexpr double kMaxEngineMedianErrorPx = 0.5;

ComparisonOptions TinyOptions() {
  ComparisonOptions o;
  o.presets = {"athlete"};
  o.frames = kFrames;
  o.seed = kSeed;
  o.peers = {PeerKind::kKcf, PeerKind::kMosse};
  o.brightness_peers = o.peers;
  o.peer_repeats = kPeerRepeats;
  o.brightness_gains = {0.4, 1.0};
  o.brightness_frames = kBrightnessFrames;
  return o;
}

// Shared by the tests: the tiny run takes a few seconds.
const ComparisonReport& TinyReport() {
  static const ComparisonReport report = RunComparison(TinyOptions());
  return report;
}

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream file(path, std::ios::binary);
  std::ostringstream text;
  text << file.rdbuf();
  return text.str();
}

void ExpectSane(const TrackerResult& r) {
  SCOPED_TRACE(r.scenario + " / " + r.tracker);
  ASSERT_FALSE(r.runs.empty());
  EXPECT_EQ(r.runs.size(), r.fps.size());
  for (const SequenceMetrics& m : r.runs) {
    EXPECT_GT(m.frames_scored, 0);
    EXPECT_GE(m.precision_at_1px, 0.0);
    EXPECT_LE(m.precision_at_1px, m.precision_at_2px);
    EXPECT_LE(m.precision_at_2px, 1.0);
    EXPECT_GE(m.success_auc, 0.0);
    EXPECT_LE(m.success_auc, 20.0 / 21.0 + 1e-9);
    EXPECT_GE(m.failure_events, 0);
  }
  for (double fps : r.fps) EXPECT_GT(fps, 0.0);
}

TEST(ComparisonSuiteTest, EveryTrackerIsScoredAndTheEngineIsAtLeastAsPrecise) {
  const ComparisonReport& report = TinyReport();
  ASSERT_EQ(report.scenarios, std::vector<std::string>{"athlete"});
  const std::vector<const TrackerResult*> athlete = report.Scenario("athlete");
  // Engine, two peers, Hough baseline.
  ASSERT_EQ(athlete.size(), 4u);
  EXPECT_EQ(athlete[0]->tracker, "sphere engine");
  EXPECT_EQ(athlete[1]->tracker, "OpenCV kcf");
  EXPECT_EQ(athlete[2]->tracker, "OpenCV mosse");
  EXPECT_EQ(athlete[3]->tracker, "Hough per frame");
  EXPECT_EQ(athlete[1]->runs.size(), static_cast<std::size_t>(kPeerRepeats));
  for (const TrackerResult* r : athlete) {
    ExpectSane(*r);
    EXPECT_EQ(r->markers, kAthleteMarkers);
    EXPECT_EQ(r->frames, kFrames);
  }
  const TrackerResult& ours = *athlete[0];
  EXPECT_LE(ours.median_error_px().mean, kMaxEngineMedianErrorPx);
  for (std::size_t i = 1; i < athlete.size(); ++i) {
    EXPECT_GE(ours.precision_at_2px().mean, athlete[i]->precision_at_2px().mean)
        << athlete[i]->tracker;
  }
}

TEST(ComparisonSuiteTest, PoolingOneScenarioGivesThatScenario) {
  const ComparisonReport& report = TinyReport();
  const std::vector<const TrackerResult*> athlete = report.Scenario("athlete");
  const std::vector<const TrackerResult*> pooled = report.Scenario("pooled");
  ASSERT_EQ(pooled.size(), athlete.size());
  for (std::size_t i = 0; i < pooled.size(); ++i) {
    SCOPED_TRACE(pooled[i]->tracker);
    ASSERT_EQ(pooled[i]->runs.size(), athlete[i]->runs.size());
    for (std::size_t k = 0; k < pooled[i]->runs.size(); ++k) {
      EXPECT_EQ(pooled[i]->runs[k].frames_scored, athlete[i]->runs[k].frames_scored);
      EXPECT_DOUBLE_EQ(pooled[i]->runs[k].precision_at_2px, athlete[i]->runs[k].precision_at_2px);
      EXPECT_EQ(pooled[i]->runs[k].failure_events, athlete[i]->runs[k].failure_events);
      EXPECT_NEAR(pooled[i]->fps[k], athlete[i]->fps[k], 1e-6 * athlete[i]->fps[k]);
    }
  }
}

TEST(ComparisonSuiteTest, BrightnessStudyCoversEveryGainAndBrighterMarkersHaveHigherV) {
  const ComparisonReport& report = TinyReport();
  ASSERT_EQ(report.brightness.size(), 2u);
  for (const BrightnessPoint& point : report.brightness) {
    ASSERT_EQ(point.trackers.size(), 4u);
    for (const TrackerResult& r : point.trackers) ExpectSane(r);
    EXPECT_GT(point.marker_value_mean, 0.0);
    EXPECT_LE(point.marker_value_mean, 255.0);
  }
  EXPECT_GT(report.brightness[1].marker_value_mean, report.brightness[0].marker_value_mean);
}

TEST(ComparisonSuiteTest, WritesTablesJsonAndReadablePlots) {
  const ComparisonReport& report = TinyReport();
  const std::filesystem::path dir =
      std::filesystem::path(::testing::TempDir()) / "comparison_suite_test";
  std::filesystem::remove_all(dir);
  const std::vector<std::string> written = WriteComparisonOutputs(report, dir.string(), "cmd");
  EXPECT_EQ(written.size(), 8u);  // md, json, 2 x (athlete, pooled) plots, 2 brightness plots

  const std::string markdown = ReadFile(dir / "results.md");
  EXPECT_NE(markdown.find("Command: `cmd`"), std::string::npos);
  EXPECT_NE(markdown.find("| sphere engine |"), std::string::npos);
  EXPECT_NE(markdown.find("| OpenCV kcf |"), std::string::npos);
  EXPECT_NE(markdown.find("| Hough per frame |"), std::string::npos);
  EXPECT_NE(markdown.find("## Brightness study"), std::string::npos);
  EXPECT_NE(markdown.find("## Where the engine loses"), std::string::npos);
  EXPECT_NE(markdown.find("OpenCV " CV_VERSION), std::string::npos);

  const std::string json = ReadFile(dir / "results.json");
  ASSERT_FALSE(json.empty());
  EXPECT_EQ(json.front(), '{');
  EXPECT_NE(json.find("\"brightness\": ["), std::string::npos);
  EXPECT_NE(json.find("\"tracker\": \"OpenCV mosse\""), std::string::npos);

  for (const char* png :
       {"precision_athlete.png", "success_athlete.png", "precision_pooled.png",
        "success_pooled.png", "brightness_precision.png", "brightness_error.png"}) {
    const cv::Mat image = cv::imread((dir / png).string(), cv::IMREAD_COLOR);
    ASSERT_FALSE(image.empty()) << png;
    EXPECT_EQ(image.cols, report.options.plot_width_px) << png;
    EXPECT_EQ(image.rows, report.options.plot_height_px) << png;
  }
}

TEST(ComparisonSuiteTest, InvalidOptionsNameTheField) {
  ComparisonOptions o = TinyOptions();
  o.frames = 1;
  try {
    o.Validate();
    FAIL() << "frames = 1 was accepted";
  } catch (const std::invalid_argument& error) {
    EXPECT_NE(std::string(error.what()).find("frames is 1"), std::string::npos) << error.what();
  }
  o = TinyOptions();
  o.presets = {"moon"};
  EXPECT_THROW(o.Validate(), std::invalid_argument);
  o = TinyOptions();
  o.brightness_gains = {5.0};
  EXPECT_THROW(o.Validate(), std::invalid_argument);
  o = TinyOptions();
  o.peers = {PeerKind::kKcf, PeerKind::kKcf};
  EXPECT_THROW(o.Validate(), std::invalid_argument);
}

}  // namespace
}  // namespace sphere
