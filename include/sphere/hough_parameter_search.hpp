// Learning the Hough and detection parameters from labelled frames (issue 8, part 2).
//
// The error function is the thesis's: on each labelled frame the detector runs over the whole
// frame (as the engine's acquisition does) and keeps its best N candidates, N = markers labelled
// on that frame; each labelled marker costs min(|detected - true| / r, 1) when a candidate lies
// within max_error_radii * r of it, miss_penalty otherwise, and each candidate left over costs
// false_detection_penalty. The figure is normalised by the number of labelled markers.
//
// How it is minimised, and why (measured on the synthetic presets, see calibration_test.cpp):
//   * The radius windows of the HSV and Hough detectors come straight from the labelled radii
//     (a margin around their range): no search needed.
//   * Discrete parameters (DetectorSource, HoughMethod, dp, full-frame downscale) are enumerated:
//     every combination is scored and the best kept (a handful of combinations; no relaxation
//     of a category is meaningful).
//   * The Hough thresholds (Canny, accumulator or perfectness, blur sigma, min_dist) change the
//     error only where a circle appears or disappears: the function is piecewise constant, so
//     any finite-difference gradient is zero or a spike. They go through a derivative-free
//     pattern search in log space (compass search, Kolda, Lewis & Torczon 2003), whose step
//     halves when no move helps.
//   * The score weights and min_score act on candidates whose evidence (colour share, edge
//     support, fit residual) no longer depends on them: with the candidate pool fixed, the
//     error is smoothed by replacing "score >= min_score" by a logistic of the margin, which
//     Ceres minimises with automatic differentiation. The smoothed optimum is kept only when
//     the true (hard) error function does not get worse.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "sphere/marker_detector.hpp"
#include "sphere/types.hpp"

namespace sphere {

struct DetectionErrorOptions {
  double max_error_radii = 1.0;          // > 0: match gate and cap of |detected - true| / r
  double miss_penalty = 2.0;             // >= 0, cost of a labelled marker without a detection
  double false_detection_penalty = 0.5;  // >= 0, cost of a detection matching no marker
  // (0, max_error_radii]: a detection within this many radii of its marker counts as located
  // (its centre on the marker, not on a lit part or a neighbour); reported, not penalised.
  double located_radii = 0.25;
  void Validate() const;
};

// The error function and what it is made of, over a set of labelled frames.
struct DetectionScore {
  double error = 0.0;             // normalised error function (0 = perfect)
  double recall = 0.0;            // 0..1, share of labelled markers detected within the gate
  double mean_error_radii = 0.0;  // mean |detected - true| / r of the detected ones
  int markers = 0;                // labelled markers scored
  int detected = 0;
  int located = 0;  // detected within located_radii
  int false_detections = 0;
};

// Scores `options` on `frames[i]` with labelled `circles[i]` (markers with at least half of their
// disc in the frame). Throws std::invalid_argument for invalid options or mismatched sizes.
DetectionScore ScoreDetection(const MarkerDetector::Options& options,
                              const std::vector<cv::Mat>& frames,
                              const std::vector<std::vector<Circle>>& circles,
                              const DetectionErrorOptions& error_options = {});

struct HoughParameterSearchOptions {
  DetectionErrorOptions error;
  bool enumerate_discrete = true;  // false: keep source, method, dp and downscale as given
  int max_search_frames = 12;      // 1..10000, frames the enumeration and pattern search use
  int max_pattern_iterations = 6;  // 0..100, polls of the pattern search
  double initial_log_step = 0.4;   // > 0, first step in ln(parameter)
  double min_log_step = 0.05;      // > 0, the search stops below this step
  bool fit_score_weights = true;   // Ceres fit of colour_weight and min_score
  int max_ceres_iterations = 50;   // 1..1000
  double radius_margin = 0.35;     // 0..2, radius windows = [rmin (1 - m), rmax (1 + m)]
  void Validate() const;
};

// One enumerated combination of the discrete parameters and its error.
struct DiscreteChoice {
  DetectorSource source = DetectorSource::kBoth;
  HoughMethod method = HoughMethod::kGradient;
  double dp = 1.0;
  int full_frame_downscale = 1;
  double error = 0.0;
  std::string ToString() const;
};

struct HoughParameterSearchResult {
  MarkerDetector::Options options;      // the best found
  DetectionScore before;                // of the given options, on the given frames
  DetectionScore after;                 // of `options`
  std::vector<DiscreteChoice> choices;  // every enumerated combination, in evaluation order
  int evaluations = 0;                  // error-function evaluations (detector passes)
  int pattern_iterations = 0;
  int ceres_iterations = 0;
};

// Minimises the error function over `frames` starting from `start` (whose HSV signature is kept
// as given: fit it first). Throws std::invalid_argument for invalid options, mismatched sizes or
// no labelled marker.
HoughParameterSearchResult SearchHoughParameters(const MarkerDetector::Options& start,
                                                 const std::vector<cv::Mat>& frames,
                                                 const std::vector<std::vector<Circle>>& circles,
                                                 const HoughParameterSearchOptions& options = {});

}  // namespace sphere
