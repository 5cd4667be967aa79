// Pyramidal-LK point tracker (Bouguet 2000) with forward-backward check (Kalal et al. 2010):
// translation and scale of a moving, growing ball; loss on a featureless frame; bad input.
#include <cmath>
#include <stdexcept>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "sphere/point_tracker.hpp"
#include "tracking_test_scene.hpp"

namespace sphere {
namespace {

constexpr double kMaxCentreErrorPx = 0.3;
constexpr double kMaxScaleError = 0.02;  // relative radius error after the whole sequence
constexpr int kFrames = 60;

TEST(PointTracker, FollowsTranslationAndScaleOfAGrowingBall) {
  const cv::Mat background = testing::MakeBackground({320, 240}, 21);
  PointTracker tracker;
  Circle truth{100.4, 120.2, 10.0};
  tracker.Init(testing::DrawBall(background, truth), truth);
  double worst_centre = 0.0, worst_scale = 0.0;
  for (int i = 1; i <= kFrames; ++i) {
    truth.cx += 1.3;
    truth.cy -= 0.4;
    truth.r *= 1.008;  // 10 -> 16 px over the sequence
    const PointTrackResult r = tracker.Update(testing::DrawBall(background, truth));
    ASSERT_FALSE(r.lost) << "frame " << i;
    worst_centre =
        std::max(worst_centre, std::hypot(r.circle.cx - truth.cx, r.circle.cy - truth.cy));
    worst_scale = std::max(worst_scale, std::abs(r.circle.r / truth.r - 1.0));
  }
  std::printf("LK alone: worst centre error %.3f px, worst radius error %.2f %%\n", worst_centre,
              100.0 * worst_scale);
  EXPECT_LE(worst_centre, kMaxCentreErrorPx);
  EXPECT_LE(worst_scale, kMaxScaleError);
}

TEST(PointTracker, ExpectedCentreLetsItFollowLargeMotion) {
  // 12 px per frame is more than the LK window: the hint (e.g. from KCF) centres the patch.
  const cv::Mat background = testing::MakeBackground({400, 240}, 4);
  PointTracker tracker;
  Circle truth{60.0, 120.0, 12.0};
  tracker.Init(testing::DrawBall(background, truth), truth);
  for (int i = 1; i <= 20; ++i) {
    truth.cx += 12.0;
    const PointTrackResult r =
        tracker.Update(testing::DrawBall(background, truth), {truth.cx + 1.5, truth.cy - 1.0});
    ASSERT_FALSE(r.lost) << "frame " << i;
    EXPECT_NEAR(r.circle.cx, truth.cx, kMaxCentreErrorPx);
    EXPECT_NEAR(r.translation.x, 12.0, 2.0 * kMaxCentreErrorPx);
  }
}

TEST(PointTracker, LosesTheMarkerOnAFeaturelessFrame) {
  const cv::Mat background = testing::MakeBackground({200, 200}, 8);
  PointTracker tracker;
  const Circle truth{100.0, 100.0, 12.0};
  tracker.Init(testing::DrawBall(background, truth), truth);
  const cv::Mat flat(200, 200, CV_8UC1, cv::Scalar(90));
  const PointTrackResult r = tracker.Update(flat);
  EXPECT_TRUE(r.lost);
  EXPECT_LT(r.points_tracked, tracker.options().min_points);
}

TEST(PointTracker, ReseedRenewsEveryPoint) {
  const cv::Mat background = testing::MakeBackground({200, 200}, 10);
  PointTracker tracker;
  const Circle a{80.0, 90.0, 10.0}, b{120.0, 110.0, 14.0};
  tracker.Init(testing::DrawBall(background, a), a);
  tracker.Reseed(testing::DrawBall(background, b), b);
  EXPECT_EQ(tracker.points_seeded(), tracker.options().rim_points + tracker.options().inner_points);
  const PointTrackResult r = tracker.Update(testing::DrawBall(background, b));
  ASSERT_FALSE(r.lost);
  EXPECT_NEAR(r.circle.cx, b.cx, kMaxCentreErrorPx);
  EXPECT_NEAR(r.circle.r, b.r, kMaxScaleError * b.r);
}

TEST(PointTracker, InitRejectsAnEmptyBoxOrOneOutsideTheFrame) {
  const cv::Mat frame = testing::MakeBackground({100, 80}, 1);
  PointTracker tracker;
  EXPECT_THROW(tracker.Init(frame, Circle{50, 40, 0.0}), std::invalid_argument);
  EXPECT_THROW(tracker.Init(frame, Circle{50, 40, -3.0}), std::invalid_argument);
  EXPECT_THROW(tracker.Init(frame, Circle{150, 40, 5.0}), std::invalid_argument);
  EXPECT_THROW(tracker.Init(cv::Mat(), Circle{50, 40, 5.0}), std::invalid_argument);
  EXPECT_FALSE(tracker.initialized());
  EXPECT_TRUE(tracker.Update(frame).lost);
}

TEST(PointTracker, OptionsNameTheBadField) {
  PointTracker::Options o;
  o.window_size = 8;
  try {
    PointTracker tracker(o);
    FAIL() << "even window accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("window_size"));
  }
  o = {};
  o.max_fb_error_px = 0.0;
  EXPECT_THROW(PointTracker{o}, std::invalid_argument);
  o = {};
  o.patch_size = 20;  // smaller than the marker plus the window
  EXPECT_THROW(PointTracker{o}, std::invalid_argument);
}

}  // namespace
}  // namespace sphere
