#include "sphere/metrics.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <cctype>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace sphere {
namespace {

// Hand-computed answers are exact up to floating-point rounding.
constexpr double kExact = 1e-12;
// OTB success AUC of a perfect tracker: IoU = 1 exceeds 20 of the 21 thresholds.
constexpr double kPerfectAuc = 20.0 / 21.0;

GroundTruthRow Truth(std::int64_t frame, int id, double cx, double cy, double r,
                     double visible = 1.0) {
  return {frame, id, {cx, cy, r}, visible};
}

TrajectoryRow Out(std::int64_t frame, int id, double cx, double cy, double r,
                  MarkerStatus status = MarkerStatus::kMeasured) {
  return {frame, static_cast<double>(frame) / 240.0, id, {cx, cy, r}, status, 1.0};
}

TrajectoryRow Lost(std::int64_t frame, int id) {
  return {frame, static_cast<double>(frame) / 240.0, id, {}, MarkerStatus::kLost, 0.0};
}

std::vector<TrajectoryRow> AsOutput(const std::vector<GroundTruthRow>& truth) {
  std::vector<TrajectoryRow> rows;
  for (const auto& row : truth) {
    rows.push_back(Out(row.frame, row.id, row.circle.cx, row.circle.cy, row.circle.r));
  }
  return rows;
}

TEST(MetricsTest, GroundTruthAgainstItselfIsPerfect) {
  std::vector<GroundTruthRow> truth;
  for (int frame = 0; frame < 20; ++frame) {
    truth.push_back(Truth(frame, 0, 100.0 + 3.3 * frame, 50.0, 12.0));
    truth.push_back(Truth(frame, 1, 300.0, 80.0 - 1.7 * frame, 7.5));
  }
  const SequenceMetrics m = Evaluate(truth, AsOutput(truth));
  EXPECT_EQ(m.frames_scored, 40);
  EXPECT_EQ(m.frames_output, 40);
  EXPECT_DOUBLE_EQ(m.precision_at_1px, 1.0);
  EXPECT_DOUBLE_EQ(m.precision_at_2px, 1.0);
  EXPECT_DOUBLE_EQ(m.precision_at_5px, 1.0);
  EXPECT_DOUBLE_EQ(m.lost_share, 0.0);
  EXPECT_EQ(m.failure_events, 0);
  EXPECT_DOUBLE_EQ(m.median_error_px, 0.0);
  EXPECT_DOUBLE_EQ(m.p95_error_px, 0.0);
  EXPECT_DOUBLE_EQ(m.median_radius_error_px, 0.0);
  EXPECT_NEAR(m.success_auc, kPerfectAuc, kExact);
  EXPECT_EQ(m.identity_switches, 0);
  EXPECT_EQ(m.ghosts, 0);
  EXPECT_EQ(m.spurious_outputs, 0);
  ASSERT_EQ(m.markers.size(), 2u);
  EXPECT_EQ(m.markers[0].output_id, 0);
  EXPECT_EQ(m.markers[1].output_id, 1);
  EXPECT_EQ(m.precision_curve.size(), 51u);
  EXPECT_EQ(m.success_curve.size(), 21u);
  EXPECT_DOUBLE_EQ(m.precision_curve.front(), 1.0);
  EXPECT_DOUBLE_EQ(m.success_curve.back(), 0.0);
}

// r = 10; errors 0.5, 1.5, 5 (a 3-4-5 triangle) and one lost frame.
TEST(MetricsTest, PrecisionAtThresholdsCountsLostAsMiss) {
  const std::vector<GroundTruthRow> truth = {Truth(0, 0, 50, 50, 10), Truth(1, 0, 50, 50, 10),
                                             Truth(2, 0, 50, 50, 10), Truth(3, 0, 50, 50, 10)};
  const std::vector<TrajectoryRow> output = {Out(0, 0, 50.5, 50, 10), Out(1, 0, 50, 51.5, 10),
                                             Out(2, 0, 53, 54, 10), Lost(3, 0)};
  const SequenceMetrics m = Evaluate(truth, output);
  EXPECT_NEAR(m.precision_at_1px, 1.0 / 4.0, kExact);
  EXPECT_NEAR(m.precision_at_2px, 2.0 / 4.0, kExact);
  EXPECT_NEAR(m.precision_at_5px, 3.0 / 4.0, kExact);  // e = 5 is within 5 px
  ASSERT_EQ(m.precision_at_thresholds.size(), 3u);
  EXPECT_NEAR(m.precision_at_thresholds[2], 3.0 / 4.0, kExact);
  EXPECT_NEAR(m.precision_curve[0], 0.0, kExact);
  EXPECT_NEAR(m.precision_curve[50], 3.0 / 4.0, kExact);
}

// r = 4. Scored frames: t, lost (e = 5 > r), t, [frame 3 only 30 % visible: not scored],
// no output, lost row, t  ->  3 lost of 6, failures at 0->1 and 2->4.
TEST(MetricsTest, LostShareAndFailureEventsSkipUnscoredFrames) {
  std::vector<GroundTruthRow> truth;
  for (int frame = 0; frame < 7; ++frame) {
    truth.push_back(Truth(frame, 0, 20, 20, 4, frame == 3 ? 0.3 : 1.0));
  }
  const std::vector<TrajectoryRow> output = {Out(0, 0, 20, 20, 4), Out(1, 0, 25, 20, 4),
                                             Out(2, 0, 20, 20, 4), Out(3, 0, 90, 90, 4),
                                             Lost(5, 0),           Out(6, 0, 20, 20, 4)};
  const SequenceMetrics m = Evaluate(truth, output);
  EXPECT_EQ(m.frames_scored, 6);
  EXPECT_NEAR(m.lost_share, 3.0 / 6.0, kExact);
  EXPECT_EQ(m.failure_events, 2);
  EXPECT_EQ(m.markers[0].failure_events, 2);
}

// r = 10; estimated radii 10.5, 9, 12, 10 -> errors {0, 0.5, 1, 2} -> median 0.75. The lost
// frame does not count.
TEST(MetricsTest, MedianRadiusErrorOverFramesWithOutput) {
  std::vector<GroundTruthRow> truth;
  for (int frame = 0; frame < 5; ++frame) truth.push_back(Truth(frame, 0, 40, 40, 10));
  const std::vector<TrajectoryRow> output = {Out(0, 0, 40, 40, 10.5), Out(1, 0, 40, 40, 9),
                                             Out(2, 0, 40, 40, 12), Out(3, 0, 40, 40, 10),
                                             Lost(4, 0)};
  const SequenceMetrics m = Evaluate(truth, output);
  EXPECT_NEAR(m.median_radius_error_px, 0.75, kExact);
}

// Errors 0, 1, ..., 10 px (r = 20) -> median 5, p95 at position 0.95 * 10 = 9.5 -> 9.5.
TEST(MetricsTest, MedianAndP95CentreErrorInterpolate) {
  std::vector<GroundTruthRow> truth;
  std::vector<TrajectoryRow> output;
  for (int frame = 0; frame <= 10; ++frame) {
    truth.push_back(Truth(frame, 0, 100, 100, 20));
    output.push_back(Out(frame, 0, 100 + frame, 100, 20));
  }
  truth.push_back(Truth(11, 0, 100, 100, 20));  // no output: excluded from the statistics
  const SequenceMetrics m = Evaluate(truth, output);
  EXPECT_NEAR(m.median_error_px, 5.0, kExact);
  EXPECT_NEAR(m.p95_error_px, 9.5, kExact);
  EXPECT_EQ(m.frames_output, 11);
}

TEST(MetricsTest, StatisticsOfNoOutputAreNaN) {
  const SequenceMetrics m = Evaluate({Truth(0, 0, 1, 1, 5)}, {});
  EXPECT_TRUE(std::isnan(m.median_error_px));
  EXPECT_DOUBLE_EQ(m.lost_share, 1.0);
  EXPECT_EQ(m.markers[0].output_id, -1);
}

// r = 10. Frame 0 exact (IoU 1); frame 1 shifted 10 px: boxes [-10,10] and [0,20] overlap
// 10 x 20 = 200 of 400 + 400 - 200 = 600 -> IoU 1/3; frame 2 no output (IoU 0).
// Thresholds 0..0.30 (7 of them): 2/3; 0.35..0.95 (13): 1/3; 1.0: 0 -> AUC = 9/21 = 3/7.
TEST(MetricsTest, SuccessAucOfOtbBoxes) {
  const std::vector<GroundTruthRow> truth = {Truth(0, 0, 0, 0, 10), Truth(1, 0, 0, 0, 10),
                                             Truth(2, 0, 0, 0, 10)};
  const std::vector<TrajectoryRow> output = {Out(0, 0, 0, 0, 10), Out(1, 0, 10, 0, 10)};
  const SequenceMetrics m = Evaluate(truth, output);
  EXPECT_NEAR(m.success_auc, 3.0 / 7.0, kExact);
  EXPECT_NEAR(m.success_curve[6], 2.0 / 3.0, kExact);  // threshold 0.30
  EXPECT_NEAR(m.success_curve[7], 1.0 / 3.0, kExact);  // threshold 0.35
  EXPECT_NEAR(m.success_curve[20], 0.0, kExact);
}

// Marker 0: frame 1 (5 % visible) measured -> ghost; frame 2 (5 %) predicted -> coasting, not a
// ghost; frame 3 (30 %) measured -> neither scored nor ghost; frame 4 (0 %) lost.
// Marker 1 has no row on frame 1 (annotated by marker 0): invisible, and its measured output
// there is a ghost. Invisible marker-frames: 3 + 1 = 4; ghosts 2; rate 1/2.
TEST(MetricsTest, GhostsAreMeasuredOutputsOnInvisibleMarkers) {
  const std::vector<GroundTruthRow> truth = {
      Truth(0, 0, 10, 10, 5, 1.0), Truth(1, 0, 10, 10, 5, 0.05), Truth(2, 0, 10, 10, 5, 0.05),
      Truth(3, 0, 10, 10, 5, 0.3), Truth(4, 0, 10, 10, 5, 0.0),  Truth(0, 1, 80, 80, 5),
      Truth(2, 1, 80, 80, 5),      Truth(3, 1, 80, 80, 5),       Truth(4, 1, 80, 80, 5)};
  const std::vector<TrajectoryRow> output = {
      Out(0, 0, 10, 10, 5), Out(1, 0, 10, 10, 5), Out(2, 0, 10, 10, 5, MarkerStatus::kPredicted),
      Out(3, 0, 10, 10, 5), Lost(4, 0),           Out(0, 1, 80, 80, 5),
      Out(1, 1, 80, 80, 5), Out(2, 1, 80, 80, 5), Out(3, 1, 80, 80, 5),
      Out(4, 1, 80, 80, 5)};
  const SequenceMetrics m = Evaluate(truth, output);
  EXPECT_EQ(m.markers[0].ghosts, 1);
  EXPECT_EQ(m.markers[0].frames_invisible, 3);
  EXPECT_EQ(m.markers[1].ghosts, 1);
  EXPECT_EQ(m.markers[1].frames_invisible, 1);
  EXPECT_EQ(m.ghosts, 2);
  EXPECT_EQ(m.frames_invisible, 4);
  EXPECT_NEAR(m.ghost_rate, 0.5, kExact);
}

// GT 0 at (0,0), GT 1 at (100,0), r = 5. Outputs 10 and 11 follow them on frames 0-3 and swap
// on frames 4-5: both GT markers switch once (2 switches); the global mapping keeps 0->10,
// 1->11 (4 frames against 2), so each marker is lost on frames 4-5 (one failure each).
TEST(MetricsTest, IdentitySwitchesWhenOutputsSwap) {
  std::vector<GroundTruthRow> truth;
  std::vector<TrajectoryRow> output;
  for (int frame = 0; frame < 6; ++frame) {
    truth.push_back(Truth(frame, 0, 0, 0, 5));
    truth.push_back(Truth(frame, 1, 100, 0, 5));
    const bool swapped = frame >= 4;
    output.push_back(Out(frame, 10, swapped ? 100 : 0, 0, 5));
    output.push_back(Out(frame, 11, swapped ? 0 : 100, 0, 5));
  }
  const SequenceMetrics m = Evaluate(truth, output);
  EXPECT_EQ(m.identity_switches, 2);
  EXPECT_EQ(m.markers[0].identity_switches, 1);
  EXPECT_EQ(m.markers[0].output_id, 10);
  EXPECT_EQ(m.markers[1].output_id, 11);
  EXPECT_EQ(m.failure_events, 2);
  EXPECT_NEAR(m.lost_share, 4.0 / 12.0, kExact);
}

// GT 0 at (0,0) and GT 1 at (4,0), r = 5. On frame 1 output 10 sits at (3,0) and 11 at (1,0):
// a fresh Hungarian would swap them (1 + 1 < 3 + 3), but both pairs are still within the gate,
// so CLEAR-MOT keeps them: no switch.
TEST(MetricsTest, IdentityMatchesPersistWithinTheGate) {
  const std::vector<GroundTruthRow> truth = {Truth(0, 0, 0, 0, 5), Truth(0, 1, 4, 0, 5),
                                             Truth(1, 0, 0, 0, 5), Truth(1, 1, 4, 0, 5)};
  const std::vector<TrajectoryRow> output = {Out(0, 10, 0, 0, 5), Out(0, 11, 4, 0, 5),
                                             Out(1, 10, 3, 0, 5), Out(1, 11, 1, 0, 5)};
  EXPECT_EQ(Evaluate(truth, output).identity_switches, 0);
}

// Automatic acquisition numbers markers its own way: output 7 follows GT 0 and 5 follows GT 1.
// Output 99 measures a distractor: 2 spurious outputs, mapped to nothing.
TEST(MetricsTest, OutputIdsAreMappedGloballyAndSpuriousCounted) {
  std::vector<GroundTruthRow> truth;
  std::vector<TrajectoryRow> output;
  for (int frame = 0; frame < 3; ++frame) {
    truth.push_back(Truth(frame, 0, 10, 10, 5));
    truth.push_back(Truth(frame, 1, 60, 10, 5));
    output.push_back(Out(frame, 7, 10, 10, 5));
    output.push_back(Out(frame, 5, 60.5, 10, 5));
  }
  output.push_back(Out(0, 99, 200, 200, 5));
  output.push_back(Out(1, 99, 200, 200, 5));
  output.push_back(Out(2, 99, 200, 200, 5, MarkerStatus::kPredicted));
  const SequenceMetrics m = Evaluate(truth, output);
  EXPECT_EQ(m.markers[0].output_id, 7);
  EXPECT_EQ(m.markers[1].output_id, 5);
  EXPECT_EQ(m.spurious_outputs, 2);
  EXPECT_DOUBLE_EQ(m.precision_at_1px, 1.0);
  EXPECT_EQ(m.identity_switches, 0);
}

// Sequence figures pool marker-frames: marker 0 has 3 scored frames all within 1 px, marker 1
// one frame at 3 px -> precision@1 = 3/4 (not the marker average 1/2).
TEST(MetricsTest, SequenceFiguresAreFrameWeighted) {
  const std::vector<GroundTruthRow> truth = {Truth(0, 0, 0, 0, 9), Truth(1, 0, 0, 0, 9),
                                             Truth(2, 0, 0, 0, 9), Truth(2, 1, 50, 0, 9)};
  const std::vector<TrajectoryRow> output = {Out(0, 0, 0, 0, 9), Out(1, 0, 0, 0, 9),
                                             Out(2, 0, 0, 0, 9), Out(2, 1, 53, 0, 9)};
  const SequenceMetrics m = Evaluate(truth, output);
  EXPECT_NEAR(m.precision_at_1px, 3.0 / 4.0, kExact);
  EXPECT_NEAR(m.markers[1].precision_at_1px, 0.0, kExact);
}

TEST(MetricsTest, OptionsValidateNamesTheField) {
  EvaluationOptions options;
  options.min_visible = 0.0;
  try {
    options.Validate();
    FAIL() << "no exception";
  } catch (const std::invalid_argument& error) {
    EXPECT_NE(std::string(error.what()).find("min_visible"), std::string::npos);
  }
  options = {};
  options.ghost_visible = 0.7;
  EXPECT_THROW(options.Validate(), std::invalid_argument);
  options = {};
  options.precision_thresholds_px = {1.0, -2.0};
  EXPECT_THROW(Evaluate({}, {}, options), std::invalid_argument);
}

// A strict JSON syntax checker (RFC 8259 grammar), enough to prove ToJson's output parses.
class JsonChecker {
 public:
  explicit JsonChecker(const std::string& text) : text_(text) {}
  bool Valid() {
    SkipSpace();
    if (!ParseValue()) return false;
    SkipSpace();
    return pos_ == text_.size();
  }

 private:
  void SkipSpace() {
    while (pos_ < text_.size() && std::string(" \t\r\n").find(text_[pos_]) != std::string::npos) {
      ++pos_;
    }
  }
  bool Consume(char c) {
    SkipSpace();
    if (pos_ < text_.size() && text_[pos_] == c) {
      ++pos_;
      return true;
    }
    return false;
  }
  bool Literal(const char* word) {
    const std::string w(word);
    if (text_.compare(pos_, w.size(), w) != 0) return false;
    pos_ += w.size();
    return true;
  }
  bool ParseString() {
    if (!Consume('"')) return false;
    while (pos_ < text_.size()) {
      const char c = text_[pos_++];
      if (c == '"') return true;
      if (static_cast<unsigned char>(c) < 0x20) return false;
      if (c == '\\') {
        if (pos_ >= text_.size()) return false;
        const char e = text_[pos_++];
        if (e == 'u') {
          for (int i = 0; i < 4; ++i) {
            if (pos_ >= text_.size() || !std::isxdigit(static_cast<unsigned char>(text_[pos_++]))) {
              return false;
            }
          }
        } else if (std::string("\"\\/bfnrt").find(e) == std::string::npos) {
          return false;
        }
      }
    }
    return false;
  }
  bool ParseNumber() {
    const std::size_t start = pos_;
    if (pos_ < text_.size() && text_[pos_] == '-') ++pos_;
    auto digits = [&] {
      const std::size_t from = pos_;
      while (pos_ < text_.size() && std::isdigit(static_cast<unsigned char>(text_[pos_]))) ++pos_;
      return pos_ > from;
    };
    if (!digits()) return false;
    if (text_[start] == '0' || (text_[start] == '-' && text_[start + 1] == '0')) {
      if (pos_ - start > (text_[start] == '-' ? 2u : 1u)) return false;  // no leading zeros
    }
    if (pos_ < text_.size() && text_[pos_] == '.') {
      ++pos_;
      if (!digits()) return false;
    }
    if (pos_ < text_.size() && (text_[pos_] == 'e' || text_[pos_] == 'E')) {
      ++pos_;
      if (pos_ < text_.size() && (text_[pos_] == '+' || text_[pos_] == '-')) ++pos_;
      if (!digits()) return false;
    }
    return true;
  }
  bool ParseValue() {
    SkipSpace();
    if (pos_ >= text_.size()) return false;
    const char c = text_[pos_];
    if (c == '{') {
      ++pos_;
      if (Consume('}')) return true;
      do {
        SkipSpace();
        if (!ParseString() || !Consume(':') || !ParseValue()) return false;
      } while (Consume(','));
      return Consume('}');
    }
    if (c == '[') {
      ++pos_;
      if (Consume(']')) return true;
      do {
        if (!ParseValue()) return false;
      } while (Consume(','));
      return Consume(']');
    }
    if (c == '"') return ParseString();
    if (c == 't') return Literal("true");
    if (c == 'f') return Literal("false");
    if (c == 'n') return Literal("null");
    return ParseNumber();
  }

  const std::string& text_;
  std::size_t pos_ = 0;
};

TEST(MetricsReportTest, JsonCheckerRejectsInvalidJson) {
  for (const char* bad : {"[1,]", "{\"a\" 1}", "[nan]", "[01]", "[\"x]", "[1] 2", "[1.]"}) {
    const std::string text(bad);
    EXPECT_FALSE(JsonChecker(text).Valid()) << bad;
  }
  const std::string good = "[{\"a\":[1,-0.5e-3,null,true],\"b\":\"\\u0001\"}]";
  EXPECT_TRUE(JsonChecker(good).Valid());
}

TEST(MetricsReportTest, JsonIsValidAndNaNBecomesNull) {
  SequenceMetrics empty = Evaluate({Truth(0, 0, 1, 1, 5)}, {});
  empty.name = "quote\"and\\slash";
  const std::string json = ToJson({empty, Evaluate({Truth(0, 0, 1, 1, 5)}, {Out(0, 0, 1, 1, 5)})});
  EXPECT_NE(json.find("\"median_error_px\":null"), std::string::npos);
  EXPECT_NE(json.find("quote\\\"and\\\\slash"), std::string::npos);
  EXPECT_TRUE(JsonChecker(json).Valid()) << json;
  // OpenCV's JSON reader reads the content back, but it needs a top-level object and knows no
  // null, so it gets the run without NaN.
  const SequenceMetrics tracked = Evaluate({Truth(0, 0, 1, 1, 5)}, {Out(0, 0, 1, 1, 5)});
  const std::string finite_json = ToJson({tracked, tracked});
  cv::FileStorage storage("{\"runs\":" + finite_json + "}", cv::FileStorage::READ |
                                                                cv::FileStorage::MEMORY |
                                                                cv::FileStorage::FORMAT_JSON);
  ASSERT_TRUE(storage.isOpened());
  const cv::FileNode runs = storage["runs"];
  ASSERT_EQ(runs.size(), 2u);
  EXPECT_EQ(static_cast<std::string>(runs[1]["name"]), "run2");
  EXPECT_DOUBLE_EQ(static_cast<double>(runs[1]["precision_at_1px"]), 1.0);
  EXPECT_EQ(runs[1]["precision_curve"].size(), 51u);
  EXPECT_EQ(static_cast<int>(runs[1]["markers"][0]["output_id"]), 0);
}

TEST(MetricsReportTest, TablesHaveOneAlignedRowPerRun) {
  SequenceMetrics a = Evaluate({Truth(0, 0, 1, 1, 5)}, {Out(0, 0, 1, 1, 5)});
  a.name = "ours";
  SequenceMetrics b = Evaluate({Truth(0, 0, 1, 1, 5)}, {});
  b.name = "kcf-longer-name";
  const std::string table = FormatTable({a, b});
  std::vector<std::string> lines;
  std::size_t start = 0;
  for (std::size_t end; (end = table.find('\n', start)) != std::string::npos; start = end + 1) {
    lines.push_back(table.substr(start, end - start));
  }
  ASSERT_EQ(lines.size(), 3u);
  EXPECT_EQ(lines[0].size(), lines[1].size());
  EXPECT_EQ(lines[1].size(), lines[2].size());
  EXPECT_EQ(lines[1].rfind("ours", 0), 0u);
  EXPECT_NE(lines[0].find("P@1px"), std::string::npos);
  const std::string markdown = FormatMarkdownTable({a, b});
  EXPECT_EQ(markdown.rfind("| name | markers |", 0), 0u);
  EXPECT_NE(markdown.find("| kcf-longer-name |"), std::string::npos);
  EXPECT_NE(a.BriefReport().find("precision@1/2/5 px 1.000 / 1.000 / 1.000"), std::string::npos);
}

}  // namespace
}  // namespace sphere
