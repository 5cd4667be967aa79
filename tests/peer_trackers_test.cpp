#include "sphere/peer_trackers.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <vector>

#include "sphere/metrics.hpp"
#include "sphere/trajectory_io.hpp"

namespace sphere {
namespace {

// "Follows to within a few px" (brief): every frame of a 30-frame translation within a quarter
// of the radius, and the median within 2 px. The integer-box API of KCF, CSRT and MIL alone
// costs up to 0.7 px, and MIL's classifier on integer sample positions jitters by 4-5 px here.
constexpr double kMaxCentreErrorPx = 5.0;
constexpr double kMaxMedianCentreErrorPx = 2.0;
constexpr int kFrames = 30;
// All six handle this size. Smaller discs expose the trackers themselves, not the wrapper:
// measured with this scene, MOSSE's PSR gate rejects every frame of a 24 px box (r = 12), and
// MIL jitters by up to 12 px at r <= 16, while r = 20 keeps every kind within 2.5 px.
constexpr double kRadiusPx = 20.0;
constexpr double kFps = 240.0;
const cv::Size kFrameSize(160, 120);
const cv::Point2d kStart(45.0, 40.0);
const cv::Point2d kVelocityPxPerFrame(1.6, 0.9);

// A textured disc (random blobs, anti-aliased edge) translating at a sub-pixel speed over a
// low-contrast noisy background, drawn by warping one sprite, so that every frame shows the
// same texture at the exact true centre.
class TranslatingDisc {
 public:
  TranslatingDisc() {
    cv::RNG rng(20261212);
    background_.create(kFrameSize, CV_8UC1);
    rng.fill(background_, cv::RNG::UNIFORM, 95, 125);
    cv::GaussianBlur(background_, background_, {0, 0}, 1.5);

    sprite_.create(kSpriteSide, kSpriteSide, CV_8UC1);
    rng.fill(sprite_, cv::RNG::UNIFORM, 0, 256);
    cv::GaussianBlur(sprite_, sprite_, {0, 0}, 2.0);
    cv::normalize(sprite_, sprite_, 30, 230, cv::NORM_MINMAX);
    const cv::Point centre(kSpriteSide / 2, kSpriteSide / 2);
    cv::line(sprite_, centre - cv::Point(8, 0), centre + cv::Point(8, 0), 20, 2, cv::LINE_AA);
    cv::line(sprite_, centre - cv::Point(0, 8), centre + cv::Point(0, 8), 240, 2, cv::LINE_AA);
    mask_ = cv::Mat::zeros(kSpriteSide, kSpriteSide, CV_32FC1);
    // Anti-aliased disc by 8x supersampling: low-resolution pixel i covers high-resolution
    // pixels 8i .. 8i + 7, so its centre is at 8i + 3.5 (drawn with one fractional bit).
    cv::Mat big = cv::Mat::zeros(kSpriteSide * 8, kSpriteSide * 8, CV_32FC1);
    const int centre_half_px = 2 * (8 * (kSpriteSide / 2)) + 7;
    cv::circle(big, {centre_half_px, centre_half_px}, static_cast<int>(2 * 8 * kRadiusPx), 1.0,
               cv::FILLED, cv::LINE_8, 1);
    cv::resize(big, mask_, mask_.size(), 0, 0, cv::INTER_AREA);
  }

  Circle TruthAt(int frame) const {
    return {kStart.x + kVelocityPxPerFrame.x * frame, kStart.y + kVelocityPxPerFrame.y * frame,
            kRadiusPx};
  }

  void Render(int frame, cv::Mat* bgr) const {
    const Circle truth = TruthAt(frame);
    const double half = kSpriteSide / 2;
    const cv::Matx23d shift(1, 0, truth.cx - half, 0, 1, truth.cy - half);
    cv::Mat sprite, mask, background;
    cv::warpAffine(sprite_, sprite, shift, kFrameSize, cv::INTER_LINEAR);
    cv::warpAffine(mask_, mask, shift, kFrameSize, cv::INTER_LINEAR);
    sprite.convertTo(sprite, CV_32F);
    background_.convertTo(background, CV_32F);
    cv::Mat gray = background.mul(1.0 - mask) + sprite.mul(mask);
    gray.convertTo(gray, CV_8U);
    cv::cvtColor(gray, *bgr, cv::COLOR_GRAY2BGR);
  }

 private:
  static constexpr int kSpriteSide = 64;
  cv::Mat background_, sprite_, mask_;
};

TEST(PeerKindTest, SpellingRoundTrips) {
  ASSERT_EQ(AllPeerKinds().size(), 6u);
  for (PeerKind kind : AllPeerKinds()) EXPECT_EQ(PeerKindFromString(ToString(kind)), kind);
  EXPECT_EQ(PeerKindFromString("KCF"), std::nullopt);
  EXPECT_EQ(PeerKindFromString(""), std::nullopt);
}

TEST(PeerTrackerTest, RejectsADegenerateCircleAndThenReportsNoOutput) {
  auto tracker = PeerTracker::Create(PeerKind::kKcf);
  cv::Mat frame(kFrameSize, CV_8UC3, cv::Scalar(100, 100, 100));
  EXPECT_FALSE(tracker->Init(frame, {50, 50, 0.0}));
  EXPECT_FALSE(tracker->Init(frame, {-500, -500, 10.0}));
  EXPECT_EQ(tracker->Update(frame), std::nullopt);
}

class PeerFollowsTest : public ::testing::TestWithParam<PeerKind> {};

TEST_P(PeerFollowsTest, TranslatingTexturedDisc) {
  const TranslatingDisc disc;
  const FrameSource frames = [&](int index, cv::Mat* bgr) {
    if (index >= kFrames) return false;
    disc.Render(index, bgr);
    return true;
  };
  const std::vector<GroundTruthRow> start = {{0, 4, disc.TruthAt(0), 1.0}};
  const std::vector<TrajectoryRow> rows = RunPeer(GetParam(), frames, kFps, start);
  ASSERT_EQ(rows.size(), static_cast<std::size_t>(kFrames));

  double worst_px = 0.0;
  std::vector<GroundTruthRow> truth;
  for (const TrajectoryRow& row : rows) {
    EXPECT_EQ(row.id, 4);
    EXPECT_DOUBLE_EQ(row.time_s, row.frame / kFps);
    ASSERT_EQ(row.status, MarkerStatus::kMeasured) << "frame " << row.frame;
    const Circle truth_circle = disc.TruthAt(static_cast<int>(row.frame));
    truth.push_back({row.frame, 4, truth_circle, 1.0});
    worst_px = std::max(
        worst_px, std::hypot(row.circle.cx - truth_circle.cx, row.circle.cy - truth_circle.cy));
  }
  EXPECT_LE(worst_px, kMaxCentreErrorPx);
  const SequenceMetrics metrics = Evaluate(truth, rows);
  EXPECT_LE(metrics.median_error_px, kMaxMedianCentreErrorPx);
  EXPECT_EQ(metrics.failure_events, 0);
  RecordProperty("worst_centre_error_px", std::to_string(worst_px));
  RecordProperty("median_centre_error_px", std::to_string(metrics.median_error_px));
  std::printf("%-10s worst %.3f px, median %.3f px, median radius error %.3f px\n",
              ToString(GetParam()), worst_px, metrics.median_error_px,
              metrics.median_radius_error_px);
}

INSTANTIATE_TEST_SUITE_P(AllKinds, PeerFollowsTest, ::testing::ValuesIn(AllPeerKinds()),
                         [](const ::testing::TestParamInfo<PeerKind>& info) {
                           return std::string(ToString(info.param));
                         });

// Real footage (10 balls, 63 frames, large inter-frame motion): every labelled ball gets a peer
// from its first labelled row, one row per frame from there on, and the run is scored. The
// numbers are printed for the comparison, not asserted: this clip is about detection.
TEST(PeerRealFootageTest, KcfRunsOnAv1WhenPresent) {
  const std::string dir = std::string(SPHERE_REAL_DATA_DIR) + "/av1";
  if (!std::filesystem::exists(dir + "/gt.csv")) GTEST_SKIP() << dir << " absent";
  const std::vector<GroundTruthRow> truth = ReadGroundTruthCsv(dir + "/gt.csv");
  constexpr double kNominalFps = 30.0;  // not given by the set; only time_s depends on it
  const std::vector<TrajectoryRow> rows =
      RunPeer(PeerKind::kKcf, OpenVideoFrameSource(dir + "/frames/%06d.jpg"), kNominalFps, truth);

  constexpr int kFramesInClip = 63;
  std::map<int, std::int64_t> first_frame;
  for (const GroundTruthRow& row : truth) {
    auto [it, inserted] = first_frame.try_emplace(row.id, row.frame);
    if (!inserted) it->second = std::min(it->second, row.frame);
  }
  std::size_t expected_rows = 0;
  for (const auto& [id, frame] : first_frame) expected_rows += kFramesInClip - frame;
  EXPECT_EQ(rows.size(), expected_rows);
  for (const TrajectoryRow& row : rows) {
    if (row.frame == first_frame[row.id]) {
      EXPECT_EQ(row.status, MarkerStatus::kMeasured);
    }
  }
  SequenceMetrics metrics = Evaluate(truth, rows);
  metrics.name = "kcf-av1";
  EXPECT_EQ(metrics.frames_scored, static_cast<int>(truth.size()));
  std::printf("%s", metrics.BriefReport().c_str());
}

}  // namespace
}  // namespace sphere
