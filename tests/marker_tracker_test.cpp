// Combined tracker (KCF translation + LK scale): tracking alone on the synthetic `approach`
// preset against OpenCV's cv::TrackerKCF on the same frames, and bad input.
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/tracking.hpp>

#include "sphere/marker_tracker.hpp"
#include "sphere/synthetic_scene.hpp"
#include "tracking_test_scene.hpp"

namespace sphere {
namespace {

// Issue 5: no failure event (lost = centre error > true radius) and scale error <= 10 %.
constexpr double kMaxScaleError = 0.10;
constexpr int kMaxFailureEvents = 0;
constexpr int kApproachFrames = 240;  // 1 s at 240 fps: radius 7 -> 42 px

struct RunSummary {
  int failure_events = 0;
  int lost_frames = 0;
  double max_scale_error = 0.0;
  double mean_centre_error_px = 0.0;
};

// Counts switches from tracked to lost, the metric of ../shared/docs/design.md.
class FailureCounter {
 public:
  void Add(bool lost, RunSummary* s) {
    if (lost && !was_lost_) ++s->failure_events;
    if (lost) ++s->lost_frames;
    was_lost_ = lost;
  }

 private:
  bool was_lost_ = false;
};

TEST(MarkerTracker, ApproachWithoutDetectionBeatsOpenCvKcf) {
  const synth::SceneRenderer renderer(synth::PresetOptions("approach", kApproachFrames, 1));
  cv::Mat frame;
  std::vector<GroundTruthRow> truth;
  renderer.Render(0, &frame, &truth);
  ASSERT_EQ(truth.size(), 1u);
  const Circle first = truth[0].circle;

  MarkerTracker ours;
  ours.Init(frame, first);
  cv::Ptr<cv::TrackerKCF> opencv_kcf = cv::TrackerKCF::create();
  // Frame-0 truth as a box, as in OTB's one-pass evaluation.
  opencv_kcf->init(frame, cv::Rect(cvRound(first.cx - first.r), cvRound(first.cy - first.r),
                                   cvRound(2 * first.r), cvRound(2 * first.r)));

  RunSummary ours_summary, opencv_summary;
  FailureCounter ours_failures, opencv_failures;
  double ours_error_sum = 0.0, opencv_error_sum = 0.0;
  for (int i = 1; i < kApproachFrames; ++i) {
    renderer.Render(i, &frame, &truth);
    const Circle& t = truth[0].circle;

    const TrackResult r = ours.Update(frame);
    const double e = std::hypot(r.estimate.cx - t.cx, r.estimate.cy - t.cy);
    ours_failures.Add(r.status != TrackStatus::kTracking || e > t.r, &ours_summary);
    ours_summary.max_scale_error =
        std::max(ours_summary.max_scale_error, std::abs(r.estimate.r / t.r - 1.0));
    ours_error_sum += e;

    cv::Rect box;
    const bool ok = opencv_kcf->update(frame, box);
    // Box centre in the pixel-centre convention of types.hpp.
    const double bx = box.x + 0.5 * box.width - 0.5, by = box.y + 0.5 * box.height - 0.5;
    const double ec = std::hypot(bx - t.cx, by - t.cy);
    opencv_failures.Add(!ok || ec > t.r, &opencv_summary);
    opencv_summary.max_scale_error =
        std::max(opencv_summary.max_scale_error, std::abs(0.5 * box.width / t.r - 1.0));
    opencv_error_sum += ec;
  }
  ours_summary.mean_centre_error_px = ours_error_sum / (kApproachFrames - 1);
  opencv_summary.mean_centre_error_px = opencv_error_sum / (kApproachFrames - 1);
  std::printf("approach, %d frames, tracking alone (no detection):\n", kApproachFrames);
  std::printf(
      "  %-16s failure events %d, lost frames %3d, max scale error %5.1f %%, "
      "mean centre error %7.2f px\n",
      "MarkerTracker", ours_summary.failure_events, ours_summary.lost_frames,
      100.0 * ours_summary.max_scale_error, ours_summary.mean_centre_error_px);
  std::printf(
      "  %-16s failure events %d, lost frames %3d, max scale error %5.1f %%, "
      "mean centre error %7.2f px\n",
      "cv::TrackerKCF", opencv_summary.failure_events, opencv_summary.lost_frames,
      100.0 * opencv_summary.max_scale_error, opencv_summary.mean_centre_error_px);
  EXPECT_LE(ours_summary.failure_events, kMaxFailureEvents);
  EXPECT_LE(ours_summary.max_scale_error, kMaxScaleError);
  EXPECT_GT(opencv_summary.failure_events, kMaxFailureEvents)
      << "cv::TrackerKCF was expected to lose the growing marker";
}

TEST(MarkerTracker, InitRejectsAnEmptyBoxOrOneOutsideTheFrame) {
  const cv::Mat frame = testing::MakeBackground({120, 90}, 2);
  MarkerTracker tracker;
  auto message_for = [&](const Circle& c) -> std::string {
    try {
      tracker.Init(frame, c);
    } catch (const std::invalid_argument& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_THAT(message_for(Circle{60, 45, 0.0}), ::testing::HasSubstr("empty box"));
  EXPECT_THAT(message_for(Circle{60, 45, std::nan("")}), ::testing::HasSubstr("empty box"));
  EXPECT_THAT(message_for(Circle{-30, 45, 10.0}), ::testing::HasSubstr("outside the 120x90 frame"));
  EXPECT_THAT(message_for(Circle{60, 200, 10.0}), ::testing::HasSubstr("outside"));
  EXPECT_THROW(tracker.Init(cv::Mat(), Circle{60, 45, 10.0}), std::invalid_argument);
  EXPECT_FALSE(tracker.initialized());
  // A box partly inside the frame is accepted: markers enter from the edges.
  EXPECT_EQ(message_for(Circle{-5, 45, 10.0}), "");
}

TEST(MarkerTracker, FrameOfAnotherSizeIsAMismatchNotACrash) {
  const cv::Mat background = testing::MakeBackground({160, 120}, 6);
  const Circle c{80, 60, 10};
  MarkerTracker tracker;
  tracker.Init(testing::DrawBall(background, c), c);
  const cv::Mat other = testing::MakeBackground({161, 120}, 6);
  const TrackResult r = tracker.Update(other);
  EXPECT_EQ(r.status, TrackStatus::kFrameMismatch);
  EXPECT_THAT(r.reason, ::testing::HasSubstr("161x120"));
  EXPECT_THAT(r.reason, ::testing::HasSubstr("160x120"));
  const TrackResult empty = tracker.Update(cv::Mat());
  EXPECT_EQ(empty.status, TrackStatus::kFrameMismatch);
  EXPECT_FALSE(empty.reason.empty());
  // The tracker is unharmed and goes on with good frames.
  const TrackResult good = tracker.Update(testing::DrawBall(background, c));
  EXPECT_EQ(good.status, TrackStatus::kTracking);
  EXPECT_TRUE(good.reason.empty());
  EXPECT_NEAR(good.estimate.cx, c.cx, 0.5);
}

TEST(MarkerTracker, ReportsLostWithAReasonWhenTheMarkerVanishes) {
  const cv::Mat background = testing::MakeBackground({160, 120}, 6);
  const Circle c{80, 60, 10};
  MarkerTracker tracker;
  tracker.Init(testing::DrawBall(background, c), c);
  const cv::Mat flat(120, 160, CV_8UC1, cv::Scalar(90));
  const TrackResult r = tracker.Update(flat, cv::Point2d(82, 61));
  EXPECT_EQ(r.status, TrackStatus::kLost);
  EXPECT_FALSE(r.reason.empty());
  EXPECT_NEAR(r.estimate.cx, 82.0, 1e-9);  // the search centre
}

TEST(MarkerTracker, PredictedCentreCentresTheSearch) {
  // 20 px per frame is more than KCF's window around the last position can see at r = 8;
  // the prediction (as from the Kalman filter) brings it back within reach.
  const cv::Mat background = testing::MakeBackground({400, 160}, 12);
  Circle c{40, 80, 8};
  MarkerTracker tracker;
  tracker.Init(testing::DrawBall(background, c), c);
  for (int i = 1; i <= 12; ++i) {
    c.cx += 20.0;
    const TrackResult r =
        tracker.Update(testing::DrawBall(background, c), cv::Point2d(c.cx - 1.0, c.cy + 0.5));
    ASSERT_EQ(r.status, TrackStatus::kTracking) << "frame " << i << ": " << r.reason;
    EXPECT_NEAR(r.estimate.cx, c.cx, 0.5);
    EXPECT_GT(r.confidence, 0.5);
  }
}

TEST(MarkerTracker, TrackStatusSpellingRoundTrips) {
  for (TrackStatus s : {TrackStatus::kTracking, TrackStatus::kLost, TrackStatus::kFrameMismatch}) {
    EXPECT_EQ(TrackStatusFromString(ToString(s)), s);
  }
  EXPECT_EQ(TrackStatusFromString("Tracking"), std::nullopt);
}

TEST(MarkerTracker, OptionsNameTheBadField) {
  MarkerTracker::Options o;
  o.kcf_centre_weight = 1.5;
  try {
    MarkerTracker tracker(o);
    FAIL() << "kcf_centre_weight 1.5 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("kcf_centre_weight"));
  }
  o = {};
  o.points.min_points = 1;
  EXPECT_THROW(MarkerTracker{o}, std::invalid_argument);
}

}  // namespace
}  // namespace sphere
