// The comparison suite behind `sphere_bench` (issue 9): our engine against OpenCV's trackers and
// a per-frame Hough baseline on the synthetic presets, plus the thesis's brightness study, all
// scored by the same Evaluate() (metrics.hpp) in one process on one thread.
//
// Protocol, per scenario (one synthetic preset):
//   - the clip is rendered, sent through H.264 and decoded (RoundTripThroughCodec) before any
//     tracker runs, so trackers see compression artefacts like real footage and the measured
//     speed is tracking only (no rendering, no decoding);
//   - every tracker starts from the frame-0 ground truth of the markers at least half visible
//     (OTB one-pass evaluation, Wu et al. 2013): the engine through Engine::Init, each OpenCV
//     tracker through RunPeer (one instance per marker), the Hough baseline from those circles;
//   - the Hough baseline runs HoughDetector on the full frame every frame and gives each marker
//     the detection nearest to its last position (within a gate), else `lost`;
//   - trackers that are not deterministic (OpenCV's KCF differs from run to run even on one
//     thread, opencv_contrib #3893) are repeated; tables give the mean and the range.
// "pooled" pools every scenario's scored (marker, frame) pairs into one evaluation.
//
// Brightness study (the thesis varied V from 0 to 255): the athlete clip rendered with a global
// gain sweep; accuracy = precision@2px and median centre error over scored frames, per gain.
// The marker's mean V (HSV value = max of B, G, R, 0..255) on frame 0 is reported beside each
// gain so the figures can be read against the thesis's axis.
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "sphere/metrics.hpp"
#include "sphere/peer_trackers.hpp"

namespace sphere {

struct ComparisonOptions {
  // Synthetic presets to run (synth::PresetNames()); may be empty to run the brightness study
  // only.
  std::vector<std::string> presets{"athlete",    "approach",    "occlusion", "fast",
                                   "brightness", "distractors", "exits",     "lowlight"};
  // Frames per scenario, 2..100000. 60 (0.25 s at 240 fps, 360 scored marker-frames on the
  // 6-marker presets) keeps the whole suite within 15 minutes on 2 shared cores: OpenCV's MIL
  // and CSRT track at 5-10 frames/s with 6 markers. Use 480 for a 2 s clip on a free machine.
  int frames = 60;
  std::uint64_t seed = 2019;                     // renderer seed, any value
  bool through_h264 = true;                      // false: trackers see the lossless rendering
  bool engine = true;                            // run our engine
  std::vector<PeerKind> peers = AllPeerKinds();  // OpenCV trackers to run, each at most once
  bool hough_baseline = true;                    // run the per-frame Hough baseline
  int engine_repeats = 1;                        // runs of our engine per clip, 1..20
  int peer_repeats = 3;  // runs of each repeated OpenCV tracker per scenario, 1..20
  // OpenCV trackers run peer_repeats times. KCF's output varies from run to run on the same
  // clip (opencv_contrib #3893) and is repeated by default. Boosting and MIL sample with
  // cv::theRNG(), which is seeded before every run (seed + repeat index), so they are
  // reproducible and run once unless listed here; CSRT, MedianFlow and MOSSE are deterministic.
  std::vector<PeerKind> repeated_peers{PeerKind::kKcf};

  bool brightness_study = true;
  std::string brightness_preset = "athlete";  // preset whose gain is swept
  // Global gains (SceneOptions::gain, 0.05..4, clipping above 255), each applied to a whole clip.
  std::vector<double> brightness_gains{0.15, 0.25, 0.4, 0.6, 0.8, 1.0, 1.3, 1.7, 2.0, 2.3};
  int brightness_frames = 24;  // frames per gain, 2..100000 (0.1 s at 240 fps, 144 marker-frames)
  // OpenCV trackers of the brightness study, each at most once. MIL is left out by default: at
  // 5 frames/s with 6 markers it would be half of the suite's time, and it loses the markers
  // at every brightness (precision@2px ~0.1 in every scenario).
  std::vector<PeerKind> brightness_peers{PeerKind::kKcf, PeerKind::kCsrt, PeerKind::kMedianFlow,
                                         PeerKind::kBoosting, PeerKind::kMosse};
  // Runs of each repeated OpenCV tracker per gain, 1..20: neighbouring gains already show
  // their spread, and the sweep has ten clips.
  int brightness_peer_repeats = 1;

  // Worker threads, 1..16: clips (scenarios, gains) run concurrently, each tracker run stays on
  // one thread and is timed in that thread's CPU time, so figures do not depend on it.
  int jobs = 1;

  int plot_width_px = 640;   // px, 240..4000, size of every PNG
  int plot_height_px = 448;  // px, 180..4000

  // Throws std::invalid_argument naming the field, its value and the rule.
  void Validate() const;
};

// One figure over the repeated runs of a tracker: mean and range of the finite values.
struct FigureStats {
  double mean = std::numeric_limits<double>::quiet_NaN();
  double min = std::numeric_limits<double>::quiet_NaN();
  double max = std::numeric_limits<double>::quiet_NaN();
  int count = 0;  // finite values
  static FigureStats Of(const std::vector<double>& values);
};

// Every repeat of one tracker on one scenario (or pooled, or one brightness gain).
struct TrackerResult {
  std::string scenario;               // preset name, "pooled", or "gain 0.40"
  std::string tracker;                // "sphere engine", "OpenCV kcf", ..., "Hough per frame"
  int markers = 0;                    // markers initialised on frame 0
  int frames = 0;                     // frames tracked per run
  std::vector<SequenceMetrics> runs;  // one per repeat, named `tracker`
  std::vector<double> fps;            // tracking-only frames/s, one per repeat

  FigureStats precision_at_1px() const;
  FigureStats precision_at_2px() const;
  FigureStats median_error_px() const;
  FigureStats failure_events() const;
  FigureStats success_auc() const;
  FigureStats fps_stats() const;
  // The run whose precision@2px is the median of the repeats (lower median for an even count):
  // the one drawn in plots. Requires runs to be non-empty.
  const SequenceMetrics& Representative() const;
};

struct BrightnessPoint {
  double gain = 1.0;
  double marker_value_mean = 0.0;  // 0..255, mean HSV V inside the markers on frame 0
  std::vector<TrackerResult> trackers;
};

struct ComparisonReport {
  ComparisonOptions options;
  std::vector<std::string> scenarios;  // run order; "pooled" is not listed
  std::vector<TrackerResult> results;  // per scenario then "pooled", trackers in a fixed order
  std::vector<BrightnessPoint> brightness;
  std::string machine;     // DescribeMachine() at run time
  double elapsed_s = 0.0;  // wall time of RunComparison

  // Results of one scenario ("pooled" included), in tracker order.
  std::vector<const TrackerResult*> Scenario(const std::string& scenario) const;
};

// Progress lines ("athlete: rendering 480 frames", ...); may be empty.
using ProgressSink = std::function<void(const std::string& line)>;

// Runs everything `options` asks for. Sets OpenCV to one thread (cv::setNumThreads(1)) for the
// duration and restores it. Throws std::invalid_argument for invalid options and
// std::runtime_error when H.264 is unavailable.
ComparisonReport RunComparison(const ComparisonOptions& options, const ProgressSink& progress = {});

// CPU model and core count (from /proc/cpuinfo), OpenCV version, compiler: one line.
std::string DescribeMachine();

// Console table: one row per scenario and tracker.
std::string FormatComparisonText(const ComparisonReport& report);
// results.md: tables per scenario and pooled, the brightness table, where the engine loses,
// and links to the plots written by WriteComparisonOutputs (relative to the same folder).
std::string FormatComparisonMarkdown(const ComparisonReport& report,
                                     const std::string& command_line = "");
// Valid JSON with every figure of every run, the brightness study and the machine.
std::string ComparisonToJson(const ComparisonReport& report);

// Writes into `directory` (created if needed): results.md, results.json, precision_<s>.png and
// success_<s>.png per scenario and for "pooled", brightness_precision.png and
// brightness_error.png. Returns the paths written. Throws std::runtime_error naming a path that
// cannot be written.
std::vector<std::string> WriteComparisonOutputs(const ComparisonReport& report,
                                                const std::string& directory,
                                                const std::string& command_line = "");

}  // namespace sphere
