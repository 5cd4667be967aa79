#include "sphere/marker_detector.hpp"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include <opencv2/imgcodecs.hpp>  // cv::imread of the real frames

#include "detector_renderer_trials.hpp"
#include "detector_test_scenes.hpp"
#include "sphere/synthetic_scene.hpp"
#include "support/full_frame_scene.hpp"

namespace sphere {
namespace {

TEST(MarkerDetectorTest, SourceSpellingRoundTrips) {
  for (DetectorSource s : {DetectorSource::kHsv, DetectorSource::kHough, DetectorSource::kBoth}) {
    EXPECT_EQ(DetectorSourceFromString(ToString(s)), s);
  }
  EXPECT_EQ(DetectorSourceFromString("all"), std::nullopt);
}

TEST(MarkerDetectorTest, RejectsBadOptionsAndInput) {
  MarkerDetector::Options o;
  o.hsv.min_radius_px = 50;
  o.hsv.max_radius_px = 10;
  EXPECT_THROW(MarkerDetector{o}, std::invalid_argument);
  o = {};
  o.hough.max_radius_px = 1;
  EXPECT_THROW(MarkerDetector{o}, std::invalid_argument);
  o = {};
  o.hsv.signature.val_max = 300;
  EXPECT_THROW(MarkerDetector{o}, std::invalid_argument);
  o = {};
  o.max_candidates = 0;
  EXPECT_THROW(MarkerDetector{o}, std::invalid_argument);
  o = {};
  o.min_shading_snr = -1;
  EXPECT_THROW(MarkerDetector{o}, std::invalid_argument);
  MarkerDetector d{MarkerDetector::Options{}};
  std::vector<CircleCandidate> out;
  EXPECT_THROW(d.Detect(cv::Mat(), cv::Rect(0, 0, 4, 4), std::nullopt, 0, &out),
               std::invalid_argument);
  const cv::Mat frame(60, 60, CV_8UC3, cv::Scalar::all(0));
  EXPECT_THROW(d.Detect(frame, cv::Rect(50, 0, 20, 20), std::nullopt, 0, &out),
               std::invalid_argument);
}

TEST(MarkerDetectorTest, RoiModeWithPriorOnDrawnSphere) {
  constexpr double kMaxCentreErrorPx = 0.3;
  cv::RNG rng(9);
  cv::Mat bgr;
  test_scenes::DrawClutter(&bgr, 200, 160, 70, false, &rng);
  test_scenes::DrawnSphere s;
  s.circle = {101.3, 77.8, 16};
  test_scenes::DrawShadedSphere(&bgr, s);
  test_scenes::Degrade(&bgr, 0.6, 2.0, &rng);
  MarkerDetector d{MarkerDetector::Options{}};
  std::vector<CircleCandidate> out;
  const Circle prior{103, 76, 15};
  d.Detect(bgr, cv::Rect(70, 45, 64, 64), prior, 3.0, &out);
  ASSERT_FALSE(out.empty());
  EXPECT_TRUE(out[0].refined);
  EXPECT_LT(std::hypot(out[0].circle.cx - s.circle.cx, out[0].circle.cy - s.circle.cy),
            kMaxCentreErrorPx);
  EXPECT_GT(out[0].score, 0.5);
}

// Full frame, signature given: a flat disc of the marker's gray (a wheel hub, a printed
// dot) is not a ball, while the shaded sphere beside it is; and a sphere lying on a panel of
// its own gray, which the mask merges into the panel, is still found by its edges.
TEST(MarkerDetectorTest, FullFrameKeepsShadedSpheresNotFlatDiscs) {
  constexpr double kMaxCentreErrorPx = 1.0;
  cv::RNG rng(31);
  cv::Mat bgr;
  test_scenes::DrawClutter(&bgr, 640, 400, 30, false, &rng);
  test_scenes::DrawnSphere free_sphere, panel_sphere;
  free_sphere.circle = {150.3, 120.6, 15};
  panel_sphere.circle = {452.7, 250.2, 14};
  free_sphere.ambient = panel_sphere.ambient = 0.35;
  const Circle flat{300.4, 300.3, 15};
  // The panel has the spheres' mid-tone and holds the left part of one of them.
  cv::rectangle(bgr, cv::Rect(360, 180, 95, 150), cv::Scalar::all(150), cv::FILLED);
  test_scenes::DrawShadedSphere(&bgr, free_sphere);
  test_scenes::DrawShadedSphere(&bgr, panel_sphere);
  cv::rectangle(bgr, cv::Rect(255, 255, 90, 90), cv::Scalar::all(30), cv::FILLED);
  cv::circle(bgr, cv::Point(300 * 16 + 6, 300 * 16 + 5), 15 * 16, cv::Scalar::all(150), cv::FILLED,
             cv::LINE_AA, 4);
  test_scenes::Degrade(&bgr, 0.6, 2.0, &rng);
  MarkerDetector::Options options;
  options.max_candidates = 10;
  options.hsv.signature = EstimateSignature({bgr}, {{free_sphere.circle}}, 0.6);
  options.hsv.min_radius_px = 6;
  options.hsv.max_radius_px = 30;
  options.hough.min_radius_px = 6;
  options.hough.max_radius_px = 30;
  options.merged_blob_hough = true;  // both off by default (see their Options comment)
  options.min_shading_snr = MarkerDetector::Options::kShadingSnr;
  MarkerDetector detector(options);
  std::vector<CircleCandidate> out;
  detector.Detect(bgr, cv::Rect(0, 0, bgr.cols, bgr.rows), std::nullopt, 0, &out);
  auto nearest = [&](const Circle& c) {
    double best = 1e9;
    for (const CircleCandidate& k : out) {
      best = std::min(best, std::hypot(k.circle.cx - c.cx, k.circle.cy - c.cy));
    }
    return best;
  };
  EXPECT_LE(nearest(free_sphere.circle), kMaxCentreErrorPx);
  EXPECT_LE(nearest(panel_sphere.circle), kMaxCentreErrorPx);
  EXPECT_GT(nearest(flat), flat.r);

  // Without the shading test the flat disc is a candidate (measured: the best-scoring one, its
  // clean rim fits better than a shaded sphere's): it is the test that drops it.
  options.min_shading_snr = 0;
  MarkerDetector without_shading(options);
  without_shading.Detect(bgr, cv::Rect(0, 0, bgr.cols, bgr.rows), std::nullopt, 0, &out);
  EXPECT_LE(nearest(flat), 0.5 * flat.r);
}

double Quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1) + 0.5)];
}

// A tracker's prediction: the true circle plus Gaussian position noise and a few % of radius.
Circle Prior(const Circle& truth, double sigma_px, cv::RNG* rng) {
  return Circle{truth.cx + rng->gaussian(sigma_px), truth.cy + rng->gaussian(sigma_px),
                truth.r * (1.0 + rng->gaussian(0.03))};
}

cv::Rect SearchWindow(const Circle& prior, double sigma_px, cv::Size frame) {
  const int half = static_cast<int>(std::ceil(1.3 * prior.r + 3 * sigma_px)) + 2;
  return cv::Rect(static_cast<int>(prior.cx) - half, static_cast<int>(prior.cy) - half, 2 * half,
                  2 * half) &
         cv::Rect(0, 0, frame.width, frame.height);
}

// Issue 4, "single gray marker": r 6..45 on clutter, light from one side with the marker's
// shadow, noise and H.264; ROI mode with a tracker-like prior.
TEST(MarkerDetectorAcceptance, SingleGrayMarkerH264RoiMode) {
  constexpr double kMaxMedianCentreErrorPx = 0.25;
  constexpr double kMaxP95CentreErrorPx = 0.75;
  constexpr double kMaxMedianRadiusErrorPx = 0.3;
  constexpr double kPriorSigmaPx = 1.0;
  const std::vector<test_scenes::RenderedTrial> trials = test_scenes::RenderTrials(16, 8, true, 21);
  MarkerDetector detector{MarkerDetector::Options{}};
  cv::RNG rng(5);
  std::vector<double> centre, radius;
  std::vector<CircleCandidate> out;
  for (const test_scenes::RenderedTrial& t : trials) {
    const Circle prior = Prior(t.truth, kPriorSigmaPx, &rng);
    detector.Detect(t.gray, SearchWindow(prior, kPriorSigmaPx, t.gray.size()), prior, kPriorSigmaPx,
                    &out);
    if (out.empty()) {
      centre.push_back(1e3);
      radius.push_back(1e3);
      continue;
    }
    centre.push_back(std::hypot(out[0].circle.cx - t.truth.cx, out[0].circle.cy - t.truth.cy));
    radius.push_back(std::abs(out[0].circle.r - t.truth.r));
  }
  const double median = Quantile(centre, 0.5), p95 = Quantile(centre, 0.95);
  const double median_r = Quantile(radius, 0.5);
  std::printf(
      "single gray marker, H.264, %zu frames: centre median %.3f p95 %.3f px, radius "
      "median %.3f px\n",
      trials.size(), median, p95, median_r);
  EXPECT_LE(median, kMaxMedianCentreErrorPx);
  EXPECT_LE(p95, kMaxP95CentreErrorPx);
  EXPECT_LE(median_r, kMaxMedianRadiusErrorPx);
}

// Issue 4, "brightness": gain swept 0.15 -> 2.3 over a clip; ROI-mode detection rate.
TEST(MarkerDetectorAcceptance, BrightnessSweepRoiDetectionRate) {
  constexpr double kMinDetectionRate = 0.99;
  constexpr double kMaxDetectionErrorPx = 1.5;  // a detection is a circle this close to truth
  constexpr double kPriorSigmaPx = 1.0;
  constexpr int kFrames = 120;
  synth::SceneOptions scene;
  scene.frame_size = cv::Size(424, 240);
  scene.frame_count = kFrames;
  scene.seed = 77;
  scene.gain = 0.15;
  scene.gain_end = 2.3;
  scene.markers.push_back(synth::MarkerSpec::Linear(0, {80, 120, 12}, {600, 40}));
  scene.markers.push_back(synth::MarkerSpec::Linear(1, {340, 60, 20}, {-500, 150}));
  synth::SceneRenderer renderer(scene);
  MarkerDetector detector{MarkerDetector::Options{}};
  cv::RNG rng(8);
  int detected = 0, total = 0;
  cv::Mat bgr;
  std::vector<GroundTruthRow> truth;
  std::vector<CircleCandidate> out;
  for (int f = 0; f < kFrames; ++f) {
    renderer.Render(f, &bgr, &truth);
    for (const GroundTruthRow& row : truth) {
      if (row.visible < 0.99) continue;
      const Circle prior = Prior(row.circle, kPriorSigmaPx, &rng);
      detector.Detect(bgr, SearchWindow(prior, kPriorSigmaPx, bgr.size()), prior, kPriorSigmaPx,
                      &out);
      ++total;
      if (!out.empty() && std::hypot(out[0].circle.cx - row.circle.cx,
                                     out[0].circle.cy - row.circle.cy) <= kMaxDetectionErrorPx) {
        ++detected;
      }
    }
  }
  const double rate = static_cast<double>(detected) / std::max(1, total);
  std::printf("brightness 0.15..2.3: ROI detection rate %.4f (%d / %d)\n", rate, detected, total);
  EXPECT_GE(rate, kMinDetectionRate);
}

// Issue 4, "half-occluded marker": a bar covers half of the disc.
TEST(MarkerDetectorAcceptance, HalfOccludedMarker) {
  constexpr double kMaxCentreErrorPx = 1.0;
  constexpr double kPriorSigmaPx = 1.0;
  MarkerDetector detector{MarkerDetector::Options{}};
  cv::RNG rng(12);
  int frames = 0;
  std::vector<double> errors;
  for (int trial = 0; trial < 12; ++trial) {
    synth::SceneOptions scene;
    scene.frame_size = cv::Size(240, 200);
    scene.frame_count = 1;
    scene.seed = 300 + static_cast<std::uint64_t>(trial);
    const double r = rng.uniform(8.0, 30.0);
    const Circle c{120.4 + rng.uniform(-3.0, 3.0), 100.2 + rng.uniform(-3.0, 3.0), r};
    scene.markers.push_back(synth::MarkerSpec::Static(0, c));
    // A bar whose edge passes through the centre, at a random angle.
    const double angle = rng.uniform(0.0, 180.0);
    const double a = angle * CV_PI / 180.0;
    synth::OccluderSpec bar;
    bar.size_px = cv::Size2d(200, 400);
    bar.angle_deg = angle;
    bar.start_px = cv::Point2d(c.cx + 100 * std::cos(a), c.cy + 100 * std::sin(a));
    scene.occluders.push_back(bar);
    synth::SceneRenderer renderer(scene);
    cv::Mat bgr;
    std::vector<GroundTruthRow> truth;
    renderer.Render(0, &bgr, &truth);
    const Circle prior = Prior(truth[0].circle, kPriorSigmaPx, &rng);
    std::vector<CircleCandidate> out;
    detector.Detect(bgr, SearchWindow(prior, kPriorSigmaPx, bgr.size()), prior, kPriorSigmaPx,
                    &out);
    ++frames;
    const double e = out.empty() ? 1e3
                                 : std::hypot(out[0].circle.cx - truth[0].circle.cx,
                                              out[0].circle.cy - truth[0].circle.cy);
    errors.push_back(e);
    EXPECT_LE(e, kMaxCentreErrorPx)
        << "trial " << trial << " r=" << r << " visible " << truth[0].visible;
  }
  std::printf("half occluded: %d frames, median %.3f max %.3f px\n", frames, Quantile(errors, 0.5),
              Quantile(errors, 1.0));
}

// Issue 4, "full frame": 6 gray markers and 10 coloured distractor balls; gray signature given.
TEST(MarkerDetectorAcceptance, FullFrameSixMarkersTenDistractors) {
  constexpr double kMaxMatchPx = 3.0;
  constexpr double kMaxFalsePositivesPerFrame = 1.0;
  constexpr int kFrames = 8;
  synth::SceneRenderer renderer(testing::SixMarkersTenDistractorsScene(kFrames));
  MarkerDetector detector(testing::SixMarkersTenDistractorsOptions(&renderer));
  int found = 0, expected = 0, false_positives = 0;
  cv::Mat bgr;
  std::vector<GroundTruthRow> truth;
  std::vector<CircleCandidate> out;
  for (int f = 0; f < kFrames; ++f) {
    renderer.Render(f, &bgr, &truth);
    detector.Detect(bgr, cv::Rect(0, 0, bgr.cols, bgr.rows), std::nullopt, 0, &out);
    for (const GroundTruthRow& row : truth) expected += row.visible >= 0.5;
    found += testing::CountFoundMarkers(truth, out, kMaxMatchPx);
    false_positives += testing::CountFalsePositives(truth, out, kMaxMatchPx);
  }
  const double fp_rate = static_cast<double>(false_positives) / kFrames;
  std::printf("full frame: found %d / %d markers, %.2f false positives per frame\n", found,
              expected, fp_rate);
  EXPECT_EQ(found, expected);
  EXPECT_LE(fp_rate, kMaxFalsePositivesPerFrame);
}

// A ball moving 1 to 2 diameters during a long exposure (60 fps, shutter open all frame)
// smears into a capsule; the full-frame search reports it at mid-exposure, where the
// renderer's truth is, as an unrefined detection. Main before smears: 3, 0 and 1 of 12
// found at 1, 1.5 and 2 diameters (a circle fit on one end of the streak, or none at all).
TEST(MarkerDetectorAcceptance, FullFrameSmearedMarkerAtMidExposure) {
  constexpr double kMaxCentreErrorRadii = 0.3;  // measured max 0.24
  constexpr int kTrials = 6;
  for (const double smear_diameters : {1.0, 1.5, 2.0}) {
    for (int trial = 0; trial < kTrials; ++trial) {
      synth::SceneOptions scene;
      scene.fps = 60;
      scene.frame_count = 2;
      scene.seed = 100 + static_cast<std::uint64_t>(trial);
      scene.camera.exposure_s = 1.0 / scene.fps;
      const double r = 10 + 3 * (trial % 4);
      const double speed = smear_diameters * 2 * r / scene.camera.exposure_s;
      const double angle = 0.5 * trial;
      synth::MarkerSpec marker = synth::MarkerSpec::Linear(
          0, Circle{300.0 + 20 * (trial % 3), 200.0 + 10 * (trial % 5), r},
          cv::Point2d(speed * std::cos(angle), speed * std::sin(angle)));
      marker.albedo_bgr = cv::Vec3d(0.10, 0.40, 0.90);  // orange
      scene.markers = {marker};
      // The signature from the same ball at rest.
      synth::SceneOptions still = scene;
      still.markers[0].velocity_px_per_s = {0, 0};
      cv::Mat bgr;
      std::vector<GroundTruthRow> truth;
      synth::SceneRenderer(still).Render(1, &bgr, &truth);
      MarkerDetector::Options options;
      options.max_candidates = 10;
      const Circle disc = truth[0].circle;
      options.hsv.signature =
          EstimateSignature({bgr}, {{Circle{disc.cx, disc.cy, 0.75 * disc.r}}}, 0.9);
      MarkerDetector detector(options);
      synth::SceneRenderer(scene).Render(1, &bgr, &truth);
      std::vector<CircleCandidate> out;
      detector.Detect(bgr, cv::Rect(0, 0, bgr.cols, bgr.rows), std::nullopt, 0, &out);
      double best = 1e9;
      for (const CircleCandidate& c : out) {
        best = std::min(
            best, std::hypot(c.circle.cx - truth[0].circle.cx, c.circle.cy - truth[0].circle.cy));
      }
      EXPECT_LE(best, kMaxCentreErrorRadii * r)
          << "smear " << smear_diameters << " diameters, trial " << trial << ", r " << r;
    }
  }
}

// Issue 4, "real balls": ../shared/data/real/av1, signatures learned from labelled discs of
// the first frames (one per ball colour), full-frame detection on every frame.
// Full frame, a light gray signature over a light table of that gray (issue 4: the white
// balls of av1 over their white table, the lab's gray markers): the mask matches most of the
// frame and merges every ball with the table, so the colour mask proposes none of them; the
// whole-frame Hough that the detector runs on such an unselective mask must.
TEST(MarkerDetectorTest, FullFrameFindsLightSpheresOnTableOfTheirGray) {
  // Share of the spheres found within kMatchPx: four of five. The mask alone finds none
  // (measured 0.0), the Hough proposals all five; the fit of the sphere at (430, 301) is
  // pulled ~5 px onto its own shadow by the refiner (measured 4.9 px), which is the
  // refinement's limit, not the proposal's.
  constexpr double kMinRecall = 0.8;
  // px: the refiner places a drawn sphere well inside 1 px (RoiModeWithPriorOnDrawnSphere:
  // 0.3 px); 1.5 px leaves room for the unguided full-frame fit, not for a neighbour's arc.
  constexpr double kMatchPx = 1.5;
  // Outputs off every sphere: at most the one false positive per frame.
  constexpr int kMaxFalsePositives = 1;
  cv::RNG rng(47);
  cv::Mat bgr;
  constexpr double kTableGray = 185;
  // A plain table lit unevenly (a gray ramp of 30 levels across it), as av1's white table.
  bgr.create(400, 640, CV_8UC3);
  for (int y = 0; y < bgr.rows; ++y) {
    for (int x = 0; x < bgr.cols; ++x) {
      bgr.at<cv::Vec3b>(y, x) = cv::Vec3b::all(cv::saturate_cast<std::uint8_t>(
          kTableGray - 15.0 + 30.0 * (x + y) / (bgr.cols + bgr.rows)));
    }
  }
  std::vector<test_scenes::DrawnSphere> spheres(5);
  const std::vector<Circle> circles{{110.4, 95.7, 14},
                                    {300.2, 140.3, 15},
                                    {505.6, 110.1, 13},
                                    {200.8, 290.5, 16},
                                    {430.3, 300.6, 14}};
  for (std::size_t i = 0; i < spheres.size(); ++i) {
    spheres[i].circle = circles[i];
    spheres[i].albedo_bgr = {215, 215, 215};  // lit side a little brighter than the table
    spheres[i].ambient = 0.6;                 // unlit side at the table's gray
    test_scenes::DrawShadedSphere(&bgr, spheres[i]);
  }
  test_scenes::Degrade(&bgr, 0.6, 2.0, &rng);
  MarkerDetector::Options options;
  options.max_candidates = 10;
  options.hsv.signature =
      EstimateSignature({bgr}, {{Circle{circles[0].cx, circles[0].cy, 10}}}, 0.9);
  options.hsv.min_radius_px = 6;
  options.hsv.max_radius_px = 30;
  options.hough.min_radius_px = 6;
  options.hough.max_radius_px = 30;
  auto found = [&](const MarkerDetector::Options& o, int* false_positives) {
    MarkerDetector detector(o);
    std::vector<CircleCandidate> out;
    detector.Detect(bgr, cv::Rect(0, 0, bgr.cols, bgr.rows), std::nullopt, 0, &out);
    int hits = 0;
    for (const Circle& c : circles) {
      hits += std::any_of(out.begin(), out.end(), [&](const CircleCandidate& k) {
        return std::hypot(k.circle.cx - c.cx, k.circle.cy - c.cy) <= kMatchPx;
      });
    }
    *false_positives = 0;
    for (const CircleCandidate& k : out) {
      *false_positives += std::none_of(circles.begin(), circles.end(), [&](const Circle& c) {
        return std::hypot(k.circle.cx - c.cx, k.circle.cy - c.cy) <= kMatchPx;
      });
    }
    return static_cast<double>(hits) / static_cast<double>(circles.size());
  };
  int false_positives = 0;
  MarkerDetector::Options mask_only = options;
  mask_only.unselective_mask_hough = false;
  const double mask_only_recall = found(mask_only, &false_positives);
  const double recall = found(options, &false_positives);
  std::printf("light spheres on their gray: recall %.2f (mask only %.2f), %d false positives\n",
              recall, mask_only_recall, false_positives);
  EXPECT_GE(recall, kMinRecall);
  EXPECT_LE(false_positives, kMaxFalsePositives);
}

TEST(MarkerDetectorAcceptance, RealBallsAv1) {
  constexpr double kMinRecall = 0.85;
  constexpr double kMatchPx = 3.0;
  constexpr int kLearnFrames = 10;
  constexpr double kSignatureCoverage = 0.9;
  const std::filesystem::path dir = std::filesystem::path(SPHERE_REAL_DATA_DIR) / "av1";
  if (!std::filesystem::exists(dir / "gt.csv")) GTEST_SKIP() << "no real data at " << dir;
  std::map<int, std::vector<Circle>> by_frame;
  std::map<int, std::vector<std::pair<int, Circle>>> by_id;  // id -> (frame, circle)
  {
    std::ifstream csv(dir / "gt.csv");
    std::string line;
    std::getline(csv, line);
    while (std::getline(csv, line)) {
      std::stringstream ss(line);
      std::string field;
      std::vector<double> v;
      while (std::getline(ss, field, ',')) v.push_back(std::stod(field));
      if (v.size() < 5) continue;
      const Circle c{v[2], v[3], v[4]};
      by_frame[static_cast<int>(v[0])].push_back(c);
      by_id[static_cast<int>(v[1])].push_back({static_cast<int>(v[0]), c});
    }
  }
  auto load = [&](int f) {
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.jpg", f);
    return cv::imread((dir / "frames" / name).string(), cv::IMREAD_COLOR);
  };
  // One signature per labelled ball, from its discs in the first frames (shrunk to 0.6 r: the
  // nominal r = 12 is not measured).
  MarkerDetector::Options options;
  options.max_candidates = 30;
  options.hsv.min_radius_px = 5;
  options.hsv.max_radius_px = 30;
  options.hough.min_radius_px = 6;
  options.hough.max_radius_px = 25;
  options.source = DetectorSource::kBoth;
  bool first = true;
  for (const auto& [id, labels] : by_id) {
    std::vector<cv::Mat> frames;
    std::vector<std::vector<Circle>> circles;
    for (const auto& [f, c] : labels) {
      if (f >= kLearnFrames) continue;
      frames.push_back(load(f));
      circles.push_back({Circle{c.cx, c.cy, 0.75 * c.r}});
    }
    if (frames.empty()) continue;
    const HsvSignature sig = EstimateSignature(frames, circles, kSignatureCoverage);
    if (first) {
      options.hsv.signature = sig;
      first = false;
    } else {
      options.hsv.extra_signatures.push_back(sig);
    }
  }
  MarkerDetector detector(options);
  int labelled = 0, recalled = 0, outputs = 0, correct = 0;
  std::vector<CircleCandidate> out;
  for (const auto& [f, circles] : by_frame) {
    const cv::Mat frame = load(f);
    ASSERT_FALSE(frame.empty());
    detector.Detect(frame, cv::Rect(0, 0, frame.cols, frame.rows), std::nullopt, 0, &out);
    for (const Circle& c : circles) {
      ++labelled;
      for (const CircleCandidate& k : out) {
        if (std::hypot(k.circle.cx - c.cx, k.circle.cy - c.cy) <= kMatchPx) {
          ++recalled;
          break;
        }
      }
    }
    for (const CircleCandidate& k : out) {
      ++outputs;
      for (const Circle& c : circles) {
        if (std::hypot(k.circle.cx - c.cx, k.circle.cy - c.cy) <= kMatchPx) {
          ++correct;
          break;
        }
      }
    }
  }
  const double recall = static_cast<double>(recalled) / std::max(1, labelled);
  const double precision = static_cast<double>(correct) / std::max(1, outputs);
  std::printf("real av1: recall %.3f (%d / %d) at <= %.0f px, precision %.3f (%d / %d)\n", recall,
              recalled, labelled, kMatchPx, precision, correct, outputs);
  EXPECT_GE(recall, kMinRecall);
}

}  // namespace
}  // namespace sphere
