// Scoring a trajectory against ground truth (design.md "Metrics"), the same for our engine and
// for OpenCV's trackers.
//
// Definitions, per ground-truth marker and frame:
//   scored frame   GT visible >= min_visible (at least half of the marker in view);
//   centre error   e = distance between output and true centre, px (outputs with status
//                  `measured` or `predicted` count; `lost` or a missing row is "no output");
//   precision@k    share of scored frames with an output and e <= k (no output = a miss);
//   lost           no output, or e > true r; failure event = tracked -> lost between two
//                  consecutive scored frames of that marker;
//   radius error   |r_hat - r| over scored frames with an output (median reported);
//   success (OTB)  the box of a circle is the square of side 2r centred on it; success at t =
//                  share of scored frames whose box IoU > t; AUC = mean over the 21 thresholds
//                  0, 0.05, ..., 1 (Wu et al. 2013). Because IoU > 1 never holds, a perfect
//                  tracker scores 20/21 = 0.952, as in the OTB toolkit;
//   ghost          a `measured` output while the marker is less than ghost_visible in view
//                  (coasting as `predicted` is allowed). ghost_rate = ghosts / frames on which
//                  the marker is less than ghost_visible in view (so it is comparable between
//                  trackers that emit `lost` rows and those that emit nothing);
//   identity switch CLEAR-MOT style (Bernardin & Stiefelhagen 2008): per frame, scored GT
//                  markers are matched to outputs, keeping last frame's pairs still within the
//                  gate and assigning the rest by Hungarian on centre distance gated at the
//                  true radius; a switch is a GT marker matched to another output id than the
//                  last time it was matched.
// Which output id scores which GT id: a global one-to-one mapping that maximises the number of
// scored frames on which the output is within the true radius (Hungarian on co-occurrence
// counts), so automatic acquisition with other ids is scored fairly; when ids coincide and the
// tracker is right, this is the identity.
//
// Frames: a frame is annotated when the GT holds at least one row for it; only annotated frames
// are scored. On an annotated frame a marker without a GT row counts as fully invisible
// (visible = 0), as in annotation files that list only visible markers.
//
// Sequence figures are frame-weighted over markers: they pool every scored (marker, frame).
// Statistics of an empty set (medians without any output) are NaN; JSON writes them as null.
#pragma once

#include <limits>
#include <string>
#include <vector>

#include "sphere/types.hpp"

namespace sphere {

struct EvaluationOptions {
  // px, each finite and >= 0: extra precision thresholds reported in `precision_at_thresholds`
  // (precision at 1, 2 and 5 px is always reported in named fields).
  std::vector<double> precision_thresholds_px{1, 2, 5};
  double min_visible = 0.5;    // share of the disc in view, (0, 1]: a frame is scored above it
  double ghost_visible = 0.1;  // share of the disc in view, [0, min_visible]: ghost below it

  // Throws std::invalid_argument naming the field, its value and the rule.
  void Validate() const;
};

// Centre-error thresholds of the precision curve: 0, 1, ..., 50 px.
std::vector<double> PrecisionCurveThresholdsPx();
// IoU thresholds of the success curve: 0, 0.05, ..., 1 (21 values).
std::vector<double> SuccessCurveThresholds();

// The figures shared by one marker and a whole sequence.
struct TrackingScores {
  int frames_scored = 0;          // (marker, frame) pairs with GT visible >= min_visible
  int frames_output = 0;          // scored pairs with an output (measured or predicted)
  double precision_at_1px = 0.0;  // 0..1
  double precision_at_2px = 0.0;  // 0..1
  double precision_at_5px = 0.0;  // 0..1
  std::vector<double> precision_at_thresholds;  // 0..1, one per options.precision_thresholds_px
  double lost_share = 0.0;                      // 0..1, share of scored frames that are lost
  int failure_events = 0;                       // tracked -> lost transitions
  // px, over scored frames with an output (p95 by linear interpolation); NaN when there is none.
  double median_error_px = std::numeric_limits<double>::quiet_NaN();
  double p95_error_px = std::numeric_limits<double>::quiet_NaN();
  double median_radius_error_px = std::numeric_limits<double>::quiet_NaN();  // px, |r_hat - r|
  double success_auc = 0.0;             // 0..1 (a perfect tracker: 20/21)
  int identity_switches = 0;            // CLEAR-MOT switches (of this GT marker / summed)
  int ghosts = 0;                       // measured outputs while GT visible < ghost_visible
  int frames_invisible = 0;             // (marker, frame) pairs with GT visible < ghost_visible
  double ghost_rate = 0.0;              // ghosts / frames_invisible, 0 when no frame is invisible
  std::vector<double> precision_curve;  // share with e <= t, t in PrecisionCurveThresholdsPx()
  std::vector<double> success_curve;    // share with IoU > t, t in SuccessCurveThresholds()
};

struct MarkerMetrics : TrackingScores {
  int gt_id = 0;
  int output_id = -1;  // output id mapped to this marker, -1 if none
};

struct SequenceMetrics : TrackingScores {
  std::string name;          // label in tables, JSON and plot legends (set by the caller)
  int frames_annotated = 0;  // frames with at least one GT row
  int spurious_outputs = 0;  // measured rows of output ids mapped to no GT marker
  std::vector<double> precision_thresholds_px;  // px, of precision_at_thresholds (the options')
  std::vector<MarkerMetrics> markers;           // ordered by gt_id

  // A few lines a human reads after a run (ceres Summary::BriefReport() style).
  std::string BriefReport() const;
};

// Scores `output` against `truth`. Rows may come in any order; a duplicate (frame, id) keeps the
// last row. Throws std::invalid_argument only for invalid options.
SequenceMetrics Evaluate(const std::vector<GroundTruthRow>& truth,
                         const std::vector<TrajectoryRow>& output,
                         const EvaluationOptions& options = {});

// Valid JSON: an array with one object per sequence (figures, curves and per-marker figures).
std::string ToJson(const std::vector<SequenceMetrics>& runs);
// Fixed-width text table, one row per sequence.
std::string FormatTable(const std::vector<SequenceMetrics>& runs);
// The same table in GitHub Markdown.
std::string FormatMarkdownTable(const std::vector<SequenceMetrics>& runs);

}  // namespace sphere
