#include "sphere/hsv_detector.hpp"

#include <algorithm>
#include <cmath>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "detector_test_scenes.hpp"

namespace sphere {
namespace {

// A flat-coloured disc (BGR) on a flat background.
cv::Mat DiscImage(cv::Size size, const Circle& c, cv::Scalar disc_bgr, cv::Scalar background) {
  cv::Mat img(size, CV_8UC3, background);
  cv::circle(img, cv::Point(static_cast<int>(c.cx * 16), static_cast<int>(c.cy * 16)),
             static_cast<int>(c.r * 16), disc_bgr, cv::FILLED, cv::LINE_AA, 4);
  return img;
}

TEST(HsvSignatureTest, RejectsOutOfRangeChannels) {
  HsvSignature s;
  s.hue_max = 180;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = {};
  s.sat_min = -1;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = {};
  s.val_max = 256;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = {};
  s.val_min = 200;
  s.val_max = 100;
  EXPECT_THROW(s.Validate(), std::invalid_argument);
  s = {};
  s.hue_min = 170;
  s.hue_max = 10;  // wraps: valid
  EXPECT_NO_THROW(s.Validate());
  EXPECT_TRUE(s.Contains(175, 30, 100));
  EXPECT_TRUE(s.Contains(5, 30, 100));
  EXPECT_FALSE(s.Contains(90, 30, 100));
}

TEST(HsvDetectorTest, RejectsBadOptionsAtConstruction) {
  HsvDetector::Options o;
  o.min_radius_px = 30;
  o.max_radius_px = 10;
  EXPECT_THROW(HsvDetector{o}, std::invalid_argument);
  o = {};
  o.signature.hue_min = 200;
  EXPECT_THROW(HsvDetector{o}, std::invalid_argument);
  o = {};
  o.morphology_kernel_px = 4;
  EXPECT_THROW(HsvDetector{o}, std::invalid_argument);
  try {
    o = {};
    o.min_fill_ratio = 2;
    HsvDetector d(o);
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("min_fill_ratio"), std::string::npos) << e.what();
  }
}

TEST(HsvDetectorTest, RejectsBadSplitOptionsNamingTheField) {
  for (auto [field, set] :
       {std::pair<const char*, void (*)(HsvDetector::Options*)>{
            "split_erosion_share", [](HsvDetector::Options* o) { o->split_erosion_share = 1.5; }},
        {"split_max_ring_share",
         [](HsvDetector::Options* o) { o->split_max_ring_share = -0.1; }}}) {
    HsvDetector::Options o;
    set(&o);
    try {
      HsvDetector d(o);
      ADD_FAILURE() << field << ": no throw";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  }
}

// A marker touching a thin surface of its own colour (a rim, a strap) merges with it into one
// ragged component; the erosion split finds the disc again. A marker on a wide surface of its
// colour is not separable by colour: nothing is proposed there.
TEST(HsvDetectorTest, SplitFindsADiscMergedWithAThinStripOnly) {
  constexpr double kMaxCentreErrorPx = 1.5;
  constexpr double kMaxRadiusErrorPx = 2.0;
  const Circle truth{150.4, 80.3, 12.0};
  const cv::Scalar orange(40, 120, 230), gray(90, 90, 90);
  cv::Mat img = DiscImage({260, 160}, truth, orange, gray);
  cv::line(img, cv::Point(10, 60), cv::Point(250, 100), orange, 5);  // 5 px strip through it
  HsvDetector::Options o;
  o.signature = HsvSignature{5, 25, 120, 255, 120, 255};
  o.min_radius_px = 8;
  o.max_radius_px = 30;
  std::vector<CircleCandidate> out;
  auto near_truth = [&](const std::vector<CircleCandidate>& found) {
    int n = 0;
    for (const CircleCandidate& c : found) {
      if (std::hypot(c.circle.cx - truth.cx, c.circle.cy - truth.cy) <= kMaxCentreErrorPx &&
          std::abs(c.circle.r - truth.r) <= kMaxRadiusErrorPx) {
        ++n;
      }
    }
    return n;
  };
  HsvDetector splitting(o);
  splitting.Detect(img, cv::Rect(0, 0, img.cols, img.rows), &out);
  EXPECT_EQ(near_truth(out), 1);
  EXPECT_EQ(out.size(), 1u);  // the strip itself gives nothing
  o.split_merged_components = false;
  HsvDetector whole_only(o);
  out.clear();
  whole_only.Detect(img, cv::Rect(0, 0, img.cols, img.rows), &out);
  EXPECT_EQ(near_truth(out), 0);

  // The same disc at the edge of a wide orange surface.
  cv::Mat wide = DiscImage({260, 160}, truth, orange, gray);
  cv::rectangle(wide, cv::Rect(20, 10, 200, 75), orange, cv::FILLED);
  out.clear();
  splitting.Detect(wide, cv::Rect(0, 0, wide.cols, wide.rows), &out);
  EXPECT_TRUE(out.empty());
}

// A disc merged with a surface of its colour leaves no disc candidate, but the component's box
// (where MarkerDetector then searches the gray image) is reported; a whole disc is not.
TEST(HsvDetectorTest, ReportsTheBoxesOfMergedComponents) {
  constexpr int kMaxBoxErrorPx = 2;
  const Circle alone{60.2, 120.4, 10.0};
  const cv::Scalar orange(40, 120, 230), gray(90, 90, 90);
  cv::Mat img = DiscImage({280, 170}, alone, orange, gray);
  cv::circle(img, cv::Point(200, 60), 12, orange, cv::FILLED, cv::LINE_AA);  // r 12 at x 188..212
  const cv::Rect panel(120, 30, 70, 90);  // the disc overlaps its right edge
  cv::rectangle(img, panel, orange, cv::FILLED);
  HsvDetector::Options o;
  o.signature = HsvSignature{5, 25, 120, 255, 120, 255};
  o.min_radius_px = 6;
  o.max_radius_px = 30;
  HsvDetector detector(o);
  std::vector<CircleCandidate> out;
  detector.Detect(img, cv::Rect(0, 0, img.cols, img.rows), &out);
  ASSERT_EQ(detector.merged_boxes().size(), 1u);
  const cv::Rect expected(panel.x, panel.y, 212 - panel.x + 1, panel.height);
  const cv::Rect& box = detector.merged_boxes()[0];
  EXPECT_NEAR(box.x, expected.x, kMaxBoxErrorPx);
  EXPECT_NEAR(box.y, expected.y, kMaxBoxErrorPx);
  EXPECT_NEAR(box.br().x, expected.br().x, kMaxBoxErrorPx);
  EXPECT_NEAR(box.br().y, expected.br().y, kMaxBoxErrorPx);
  // A frame without merged components reports none (the list is per call).
  const cv::Mat single = DiscImage({280, 170}, alone, orange, gray);
  detector.Detect(single, cv::Rect(0, 0, single.cols, single.rows), &out);
  EXPECT_TRUE(detector.merged_boxes().empty());
}

TEST(HsvDetectorTest, RejectsEmptyFrameAndRoiOutside) {
  HsvDetector d{HsvDetector::Options{}};
  std::vector<CircleCandidate> out;
  EXPECT_THROW(d.Detect(cv::Mat(), cv::Rect(0, 0, 1, 1), &out), std::invalid_argument);
  const cv::Mat frame(100, 100, CV_8UC3, cv::Scalar::all(0));
  EXPECT_THROW(d.Detect(frame, cv::Rect(90, 90, 20, 20), &out), std::invalid_argument);
  EXPECT_THROW(d.Detect(frame, cv::Rect(-1, 0, 20, 20), &out), std::invalid_argument);
  EXPECT_THROW(d.Detect(frame, cv::Rect(0, 0, 0, 20), &out), std::invalid_argument);
}

TEST(HsvDetectorTest, FindsAColouredDiscInGrayBgrAndBgraFrames) {
  constexpr double kMaxCentreErrorPx = 1.0;
  constexpr double kMaxRadiusErrorPx = 1.0;
  const Circle truth{61.3, 47.8, 14.0};
  const cv::Mat bgr = DiscImage({128, 96}, truth, cv::Scalar(40, 120, 230), cv::Scalar(90, 90, 90));
  HsvDetector::Options o;
  o.signature = HsvSignature{5, 25, 120, 255, 120, 255};  // orange
  HsvDetector d(o);
  cv::Mat bgra;
  cv::cvtColor(bgr, bgra, cv::COLOR_BGR2BGRA);
  for (const cv::Mat* frame :
       {static_cast<const cv::Mat*>(&bgr), static_cast<const cv::Mat*>(&bgra)}) {
    std::vector<CircleCandidate> out;
    d.Detect(*frame, cv::Rect(0, 0, frame->cols, frame->rows), &out);
    ASSERT_EQ(out.size(), 1u);
    EXPECT_LT(std::hypot(out[0].circle.cx - truth.cx, out[0].circle.cy - truth.cy),
              kMaxCentreErrorPx);
    EXPECT_LT(std::abs(out[0].circle.r - truth.r), kMaxRadiusErrorPx);
    EXPECT_GT(out[0].fill_ratio, 0.7);
    EXPECT_GT(out[0].colour_score, 0.9);
  }
  // Gray frame: only V is observable, so a brightness window finds a bright disc.
  cv::Mat gray;
  cv::cvtColor(DiscImage({128, 96}, truth, cv::Scalar::all(200), cv::Scalar::all(60)), gray,
               cv::COLOR_BGR2GRAY);
  HsvDetector::Options g;
  g.signature = HsvSignature{0, 179, 0, 40, 150, 255};
  HsvDetector dg(g);
  std::vector<CircleCandidate> out;
  dg.Detect(gray, cv::Rect(0, 0, gray.cols, gray.rows), &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_LT(std::hypot(out[0].circle.cx - truth.cx, out[0].circle.cy - truth.cy),
            kMaxCentreErrorPx);
}

// A ball partly outside the frame: its mask is cut by the frame's edge, and the middle of the
// component's box sits inward of the ball's centre (3.6-5.4 px for these four discs, one per
// edge). Placed from its uncut extent, it is found where it is (0.3-0.4 px), as large as it is.
// The tolerances are those of a whole disc (FindsAColouredDiscInGrayBgrAndBgraFrames): the
// mask's pixel quantisation. The option off is the control: the box's middle misses by more.
TEST(HsvDetectorTest, DiscCutByTheFrameEdgeIsPlacedFromItsUncutExtent) {
  constexpr double kMaxCentreErrorPx = 1.0;
  constexpr double kMaxRadiusErrorPx = 1.0;
  const cv::Size size(128, 96);
  for (const Circle& truth : {Circle{61.3, 5.2, 14.0}, Circle{3.6, 47.8, 14.0},
                              Circle{70.4, 90.1, 12.0}, Circle{123.2, 40.6, 12.0}}) {
    SCOPED_TRACE(::testing::Message() << "disc at (" << truth.cx << ", " << truth.cy << ")");
    const cv::Mat bgr = DiscImage(size, truth, cv::Scalar(40, 120, 230), cv::Scalar(90, 90, 90));
    HsvDetector::Options o;
    o.signature = HsvSignature{5, 25, 120, 255, 120, 255};  // orange
    for (const bool place : {true, false}) {
      o.place_clipped_discs = place;
      HsvDetector d(o);
      std::vector<CircleCandidate> out;
      d.Detect(bgr, cv::Rect(0, 0, size.width, size.height), &out);
      ASSERT_EQ(out.size(), 1u);
      const double error = std::hypot(out[0].circle.cx - truth.cx, out[0].circle.cy - truth.cy);
      if (place) {
        EXPECT_LT(error, kMaxCentreErrorPx);
        EXPECT_LT(std::abs(out[0].circle.r - truth.r), kMaxRadiusErrorPx);
      } else {
        EXPECT_GT(error, kMaxCentreErrorPx);
      }
    }
  }
}

// A ball moving during the exposure leaves a capsule: a disc swept along its path. It is
// proposed at the capsule's middle (the ball at mid-exposure), as wide as the ball, with the
// streak's length; a round disc is no smear.
TEST(HsvDetectorTest, CapsuleIsReportedAsASmearAtItsMiddle) {
  constexpr double kMaxCentreErrorPx = 1.0;
  constexpr double kMaxRadiusErrorPx = 1.5;
  constexpr double kMaxLengthErrorPx = 3.0;
  constexpr double kRadiusPx = 10.0;
  const cv::Point2d middle(100.4, 70.7);
  HsvDetector::Options o;
  o.signature = HsvSignature{5, 25, 120, 255, 120, 255};  // orange
  o.max_radius_px = 30;
  for (const double length_px : {15.0, 24.0, 40.0}) {
    for (const double angle_rad : {0.0, 0.6, 1.9}) {
      for (const int downscale : {1, 2}) {
        o.downscale = downscale;
        HsvDetector d(o);
        cv::Mat img(cv::Size(200, 140), CV_8UC3, cv::Scalar(90, 90, 90));
        const cv::Point2d half(0.5 * length_px * std::cos(angle_rad),
                               0.5 * length_px * std::sin(angle_rad));
        constexpr int kShift = 4;  // sub-pixel end points, 1/16 px
        auto fixed = [](cv::Point2d p) { return cv::Point(cvRound(p.x * 16), cvRound(p.y * 16)); };
        cv::line(img, fixed(middle - half), fixed(middle + half), cv::Scalar(40, 120, 230),
                 static_cast<int>(2 * kRadiusPx), cv::LINE_AA, kShift);
        std::vector<CircleCandidate> out;
        d.Detect(img, cv::Rect(0, 0, img.cols, img.rows), &out);
        const auto smear = std::find_if(
            out.begin(), out.end(), [](const CircleCandidate& c) { return c.smear_length_px > 0; });
        ASSERT_NE(smear, out.end()) << "length " << length_px << " angle " << angle_rad;
        EXPECT_LT(std::hypot(smear->circle.cx - middle.x, smear->circle.cy - middle.y),
                  kMaxCentreErrorPx)
            << "length " << length_px << " angle " << angle_rad << " downscale " << downscale;
        EXPECT_LT(std::abs(smear->circle.r - kRadiusPx), kMaxRadiusErrorPx);
        EXPECT_LT(std::abs(smear->smear_length_px - length_px), kMaxLengthErrorPx);
        EXPECT_GT(smear->colour_score, 0.9);
      }
    }
  }
  // A round disc: no smear.
  o.downscale = 1;
  HsvDetector d(o);
  const cv::Mat disc = DiscImage({200, 140}, Circle{middle.x, middle.y, kRadiusPx},
                                 cv::Scalar(40, 120, 230), cv::Scalar(90, 90, 90));
  std::vector<CircleCandidate> out;
  d.Detect(disc, cv::Rect(0, 0, disc.cols, disc.rows), &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].smear_length_px, 0.0);
  // Off: no smear either.
  o.find_smears = false;
  o.downscale = 1;
  HsvDetector off(o);
  cv::Mat img(cv::Size(200, 140), CV_8UC3, cv::Scalar(90, 90, 90));
  cv::line(img, cv::Point(80, 70), cv::Point(120, 70), cv::Scalar(40, 120, 230), 20, cv::LINE_AA);
  off.Detect(img, cv::Rect(0, 0, img.cols, img.rows), &out);
  EXPECT_TRUE(std::none_of(out.begin(), out.end(),
                           [](const CircleCandidate& c) { return c.smear_length_px > 0; }));
}

// A rectangle fills the capsule its extents span as well as a smear does, but its square ends
// reach outside it: a panel's strip or a cuff of the marker's colour is not a moving marker.
TEST(HsvDetectorTest, RectangularStripIsNotASmear) {
  HsvDetector::Options o;
  o.signature = HsvSignature{5, 25, 120, 255, 120, 255};  // orange
  o.max_radius_px = 30;
  for (const double length_px : {26.0, 40.0}) {
    for (const double angle_deg : {0.0, 35.0}) {
      HsvDetector d(o);
      cv::Mat img(cv::Size(200, 140), CV_8UC3, cv::Scalar(90, 90, 90));
      const cv::RotatedRect strip(cv::Point2f(100.4f, 70.7f),
                                  cv::Size2f(static_cast<float>(length_px), 20.0f),
                                  static_cast<float>(angle_deg));
      cv::Point2f corners[4];
      strip.points(corners);
      std::vector<cv::Point> polygon;
      for (const cv::Point2f& p : corners) polygon.emplace_back(cvRound(p.x), cvRound(p.y));
      cv::fillConvexPoly(img, polygon, cv::Scalar(40, 120, 230), cv::LINE_AA);
      std::vector<CircleCandidate> out;
      d.Detect(img, cv::Rect(0, 0, img.cols, img.rows), &out);
      EXPECT_TRUE(std::none_of(out.begin(), out.end(),
                               [](const CircleCandidate& c) { return c.smear_length_px > 0; }))
          << "length " << length_px << " angle " << angle_deg;
    }
  }
}

TEST(HsvDetectorTest, HueWrapAroundFindsRed) {
  const Circle truth{40, 40, 10};
  // Two reds on either side of hue 0.
  cv::Mat img = DiscImage({160, 80}, truth, cv::Scalar(30, 10, 220), cv::Scalar(90, 90, 90));
  cv::circle(img, cv::Point(120, 40), 10, cv::Scalar(60, 20, 220), cv::FILLED);
  HsvDetector::Options o;
  o.signature = HsvSignature{170, 8, 100, 255, 100, 255};
  HsvDetector d(o);
  std::vector<CircleCandidate> out;
  d.Detect(img, cv::Rect(0, 0, img.cols, img.rows), &out);
  EXPECT_EQ(out.size(), 2u);
}

// Each of the 2^24 BGR colours once, in a 4096 x 4096 image.
cv::Mat EveryColourImage() {
  cv::Mat all(4096, 4096, CV_8UC3);
  for (int i = 0; i < 1 << 24; ++i) {
    all.at<cv::Vec3b>(i >> 12, i & 4095) =
        cv::Vec3b(static_cast<std::uint8_t>(i & 255), static_cast<std::uint8_t>((i >> 8) & 255),
                  static_cast<std::uint8_t>(i >> 16));
  }
  return all;
}

// OpenCV's own HSV conversion of `bgr`: what the masks are checked against.
cv::Mat HsvOf(const cv::Mat& bgr) {
  cv::Mat hsv;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  return hsv;
}

// A signature passing every hue is tested on the max and min channel alone (no HSV
// conversion, see MaxMinMask in the .cpp): its mask must be cv::cvtColor's, pixel for pixel,
// for every one of the 2^24 colours. Zero mismatches: the engine's CSVs must not move.
TEST(HsvDetectorTest, EveryHueSignatureMaskEqualsTheHsvConversionsOverAllColours) {
  const cv::Mat all = EveryColourImage();
  const cv::Mat hsv = HsvOf(all);
  const HsvSignature signatures[] = {
      HsvSignature{},                          // the default gray marker's
      HsvSignature{0, 179, 30, 200, 0, 255},   // a saturation band
      HsvSignature{0, 179, 0, 255, 1, 254},    // every saturation, V without its ends
      HsvSignature{0, 179, 100, 100, 50, 50},  // single values
      HsvSignature{90, 89, 0, 40, 70, 255},    // a wrapping window covering every hue
  };
  constexpr long kMaxMismatches = 0;
  for (const HsvSignature& sig : signatures) {
    HsvDetector::Options o;
    o.signature = sig;
    HsvDetector d(o);
    d.ComputeMask(all, cv::Rect(0, 0, all.cols, all.rows));
    const cv::Mat& mask = d.signature_mask();
    ASSERT_EQ(mask.size(), all.size());
    long mismatches = 0;
    for (int y = 0; y < hsv.rows; ++y) {
      const cv::Vec3b* p = hsv.ptr<cv::Vec3b>(y);
      const std::uint8_t* m = mask.ptr<std::uint8_t>(y);
      for (int x = 0; x < hsv.cols; ++x) {
        const bool expected = sig.Contains(p[x][0], p[x][1], p[x][2]);
        mismatches += expected != (m[x] != 0);
      }
    }
    EXPECT_LE(mismatches, kMaxMismatches) << "sat " << sig.sat_min << ".." << sig.sat_max
                                          << ", val " << sig.val_min << ".." << sig.val_max;
  }
}

// The same over all 2^24 colours, asked of search-window-sized regions (under the 2^16 pixels
// up to which the verdict table is read straight from BGR, eight pixels at a time where AVX2
// runs): every band of rows whole, and again without its first and last three columns so the
// rows end on each remainder of the eight-pixel loop. Zero mismatches: the engine's CSVs must
// not move.
TEST(HsvDetectorTest, WindowMasksEqualTheHsvConversionsOverAllColours) {
  const cv::Mat all = EveryColourImage();
  const cv::Mat hsv = HsvOf(all);
  const HsvSignature signatures[] = {
      HsvSignature{},                         // the default gray marker's
      HsvSignature{0, 179, 30, 200, 0, 255},  // a saturation band
      HsvSignature{0, 179, 0, 255, 1, 254},   // every saturation, V without its ends
  };
  constexpr int kBandRows = 15;  // 15 x 4096 = 61440 pixels, under the table's 65536
  constexpr long kMaxMismatches = 0;
  for (const HsvSignature& sig : signatures) {
    HsvDetector::Options o;
    o.signature = sig;
    HsvDetector d(o);
    long mismatches = 0;
    for (int inset = 0; inset <= 3; inset += 3) {
      for (int y0 = 0; y0 < all.rows; y0 += kBandRows) {
        const cv::Rect band(inset, y0, all.cols - 2 * inset, std::min(kBandRows, all.rows - y0));
        d.ComputeMask(all, band);
        const cv::Mat& mask = d.signature_mask();
        ASSERT_EQ(mask.size(), band.size());
        for (int y = 0; y < band.height; ++y) {
          const cv::Vec3b* p = hsv.ptr<cv::Vec3b>(band.y + y) + band.x;
          const std::uint8_t* m = mask.ptr<std::uint8_t>(y);
          for (int x = 0; x < band.width; ++x) {
            mismatches += sig.Contains(p[x][0], p[x][1], p[x][2]) != (m[x] != 0);
          }
        }
      }
    }
    EXPECT_LE(mismatches, kMaxMismatches) << "sat " << sig.sat_min << ".." << sig.sat_max
                                          << ", val " << sig.val_min << ".." << sig.val_max;
  }
}

// Detectors share one verdict table per signature (SharedMaxMinMatch in the .cpp). Detectors
// of two signatures alive at once, one built while another of its signature lives, and one
// built after the last of its signature is gone must each keep their own signature's
// verdict on every (max, min) channel pair: zero mismatches against cv::cvtColor, as above.
TEST(HsvDetectorTest, DetectorsOfDifferentSignaturesKeepTheirOwnSharedVerdicts) {
  cv::Mat pairs(256, 256, CV_8UC3);  // row: max channel, column: min channel (<= max)
  for (int hi = 0; hi < 256; ++hi) {
    for (int lo = 0; lo < 256; ++lo) {
      const auto top = static_cast<std::uint8_t>(hi);
      const auto bottom = static_cast<std::uint8_t>(std::min(lo, hi));
      pairs.at<cv::Vec3b>(hi, lo) = cv::Vec3b(bottom, top, bottom);
    }
  }
  cv::Mat hsv;
  cv::cvtColor(pairs, hsv, cv::COLOR_BGR2HSV);
  const auto mismatches = [&](HsvDetector& d, const HsvSignature& sig) {
    d.ComputeMask(pairs, cv::Rect(0, 0, pairs.cols, pairs.rows));
    const cv::Mat& mask = d.signature_mask();
    long count = 0;
    for (int y = 0; y < hsv.rows; ++y) {
      for (int x = 0; x < hsv.cols; ++x) {
        const cv::Vec3b p = hsv.at<cv::Vec3b>(y, x);
        count += sig.Contains(p[0], p[1], p[2]) != (mask.at<std::uint8_t>(y, x) != 0);
      }
    }
    return count;
  };
  const HsvSignature gray{0, 179, 0, 60, 60, 255};
  const HsvSignature saturated{0, 179, 100, 255, 30, 255};
  const auto detector = [](const HsvSignature& sig) {
    HsvDetector::Options o;
    o.signature = sig;
    return std::make_unique<HsvDetector>(o);
  };
  constexpr long kMaxMismatches = 0;
  auto first_gray = detector(gray);
  auto first_saturated = detector(saturated);
  auto second_gray = detector(gray);
  EXPECT_LE(mismatches(*first_gray, gray), kMaxMismatches);
  EXPECT_LE(mismatches(*first_saturated, saturated), kMaxMismatches);
  EXPECT_LE(mismatches(*second_gray, gray), kMaxMismatches);
  first_gray.reset();
  second_gray.reset();
  auto third_gray = detector(gray);
  EXPECT_LE(mismatches(*third_gray, gray), kMaxMismatches);
  EXPECT_LE(mismatches(*first_saturated, saturated), kMaxMismatches);
}

TEST(HsvDetectorTest, DownscaledMaskKeepsCoordinates) {
  // Half a shrunk pixel of quantisation: the refinement recovers the rest.
  constexpr double kDownscale = 4;
  constexpr double kMaxCentreErrorPx = 0.5 * kDownscale;
  const Circle truth{201.6, 133.2, 18.0};
  const cv::Mat bgr =
      DiscImage({400, 300}, truth, cv::Scalar(200, 80, 40), cv::Scalar(70, 70, 70));  // blue
  HsvDetector::Options o;
  o.signature = HsvSignature{100, 130, 100, 255, 100, 255};
  o.downscale = static_cast<int>(kDownscale);
  HsvDetector d(o);
  std::vector<CircleCandidate> out;
  d.Detect(bgr, cv::Rect(8, 4, 380, 290), &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_LT(std::hypot(out[0].circle.cx - truth.cx, out[0].circle.cy - truth.cy),
            kMaxCentreErrorPx);
  EXPECT_GT(d.ColourScore(truth), 0.9);
}

TEST(EstimateSignatureTest, LearnsColouredAndGraySignatures) {
  const Circle c{50, 50, 15};
  const cv::Mat orange = DiscImage({100, 100}, c, cv::Scalar(40, 120, 230), cv::Scalar(90, 90, 90));
  const HsvSignature s = EstimateSignature({orange}, {{c}}, 0.95);
  cv::Mat hsv;
  cv::cvtColor(orange, hsv, cv::COLOR_BGR2HSV);
  const cv::Vec3b inside = hsv.at<cv::Vec3b>(50, 50);
  EXPECT_TRUE(s.Contains(inside[0], inside[1], inside[2]));
  EXPECT_LT((s.hue_max - s.hue_min + 180) % 180, 20);  // a narrow hue window
  EXPECT_FALSE(s.Contains(90, 0, 90));                 // the gray background is out

  test_scenes::DrawnSphere gray_sphere;
  gray_sphere.circle = c;
  cv::Mat img(100, 100, CV_8UC3, cv::Scalar(30, 60, 30));
  test_scenes::DrawShadedSphere(&img, gray_sphere);
  const HsvSignature g = EstimateSignature({img}, {{c}}, 0.95);
  EXPECT_EQ(g.hue_min, 0);
  EXPECT_EQ(g.hue_max, 179);
  EXPECT_EQ(g.sat_min, 0);
  EXPECT_LT(g.sat_max, 80);

  EXPECT_THROW(EstimateSignature({img}, {}, 0.95), std::invalid_argument);
  EXPECT_THROW(EstimateSignature({img}, {{c}}, 0.2), std::invalid_argument);
  EXPECT_THROW(EstimateSignature({img}, {{Circle{500, 500, 5}}}, 0.9), std::invalid_argument);
}

}  // namespace
}  // namespace sphere
