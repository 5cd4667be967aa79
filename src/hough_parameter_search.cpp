#include "sphere/hough_parameter_search.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include <ceres/ceres.h>

namespace sphere {
namespace {

template <typename T>
std::string Describe(const char* owner, const char* field, T value, const char* rule) {
  std::ostringstream s;
  s << owner << "::" << field << " = " << value << " is invalid: it must be " << rule << ".";
  return s.str();
}

void CheckSizes(const std::vector<cv::Mat>& frames, const std::vector<std::vector<Circle>>& circles,
                const char* who) {
  if (frames.size() != circles.size()) {
    throw std::invalid_argument(std::string(who) + ": " + std::to_string(frames.size()) +
                                " frames but " + std::to_string(circles.size()) +
                                " circle lists; they must be equal.");
  }
}

// Full-frame detection as the engine's acquisition runs it: many candidates, best first.
MarkerDetector::Options FullFrameSearchOptions(MarkerDetector::Options o) {
  o.max_candidates = std::max(o.max_candidates, 32);
  o.max_refined = std::max(o.max_refined, o.max_candidates);
  return o;
}

// The whole frame as roi, in the detector's full-frame mode whatever the frame size.
MarkerDetector::Options WholeFrameMode(MarkerDetector::Options o) {
  o.full_frame_min_pixels = 1;
  return o;
}

// Accumulates the error function of one frame's detections (best first) against its labels.
void ScoreFrame(const std::vector<CircleCandidate>& found, const std::vector<Circle>& truth,
                const DetectionErrorOptions& e, DetectionScore* score, double* error_sum,
                double* error_radii_sum) {
  const std::size_t n = std::min(found.size(), truth.size());
  std::vector<bool> used(n, false);
  for (const Circle& t : truth) {
    double best = std::numeric_limits<double>::infinity();
    std::size_t best_k = n;
    for (std::size_t k = 0; k < n; ++k) {
      if (used[k]) continue;
      const double d = std::hypot(found[k].circle.cx - t.cx, found[k].circle.cy - t.cy) / t.r;
      if (d < best) {
        best = d;
        best_k = k;
      }
    }
    ++score->markers;
    if (best_k < n && best <= e.max_error_radii) {
      used[best_k] = true;
      ++score->detected;
      if (best <= e.located_radii) ++score->located;
      *error_sum += std::min(best, 1.0);
      *error_radii_sum += best;
    } else {
      *error_sum += e.miss_penalty;
    }
  }
  for (std::size_t k = 0; k < n; ++k) {
    if (!used[k]) {
      ++score->false_detections;
      *error_sum += e.false_detection_penalty;
    }
  }
}

// Labelled markers without enough of their disc in the frame are not asked for.
std::vector<Circle> ScoredCircles(const std::vector<Circle>& circles, const cv::Size& size) {
  std::vector<Circle> out;
  for (const Circle& c : circles) {
    if (c.r > 0 && c.cx >= 0 && c.cy >= 0 && c.cx <= size.width - 1 && c.cy <= size.height - 1)
      out.push_back(c);
  }
  return out;
}

struct Evaluator {
  const std::vector<cv::Mat>& frames;
  const std::vector<std::vector<Circle>>& circles;
  const DetectionErrorOptions& error_options;
  int evaluations = 0;

  DetectionScore operator()(const MarkerDetector::Options& options) {
    ++evaluations;
    return ScoreDetection(options, frames, circles, error_options);
  }
};

// Candidate evidence for the score-weight fit: fixed once the Hough parameters are fixed.
struct PooledCandidate {
  double colour = 0, edge = 0, residual_px = 0;
};
struct FramePool {
  std::vector<std::vector<PooledCandidate>> true_candidates;  // per labelled marker
  std::vector<PooledCandidate> false_candidates;
};

constexpr double kScoreSoftness = 0.04;  // logistic width of "score >= min_score"
constexpr double kTrueCandidateRadii = 0.5;

template <typename T>
T SmoothScore(const PooledCandidate& c, const T& log_colour_weight, double edge_weight,
              double residual_scale_px, bool use_colour) {
  using std::exp;
  const double res = c.residual_px / residual_scale_px;
  const double edge = c.edge / (1.0 + res * res);
  if (!use_colour) return T(edge);
  const T cw = exp(log_colour_weight);
  return (cw * c.colour + T(edge_weight * edge)) / (cw + T(edge_weight));
}

template <typename T>
T Accept(const T& score, const T& min_score) {
  using std::exp;
  return T(1.0) / (T(1.0) + exp(-(score - min_score) / kScoreSoftness));
}

struct MissResidual {
  std::vector<PooledCandidate> candidates;
  double weight, edge_weight, residual_scale_px;
  bool use_colour;
  template <typename T>
  bool operator()(const T* params, T* residual) const {
    T all_rejected(1.0);
    for (const PooledCandidate& c : candidates) {
      all_rejected *=
          T(1.0) -
          Accept(SmoothScore(c, params[0], edge_weight, residual_scale_px, use_colour), params[1]);
    }
    residual[0] = T(weight) * all_rejected;
    return true;
  }
};

struct FalseResidual {
  PooledCandidate candidate;
  double weight, edge_weight, residual_scale_px;
  bool use_colour;
  template <typename T>
  bool operator()(const T* params, T* residual) const {
    residual[0] = T(weight) * Accept(SmoothScore(candidate, params[0], edge_weight,
                                                 residual_scale_px, use_colour),
                                     params[1]);
    return true;
  }
};

}  // namespace

void DetectionErrorOptions::Validate() const {
  if (!(max_error_radii > 0))
    throw std::invalid_argument(
        Describe("DetectionErrorOptions", "max_error_radii", max_error_radii, "> 0"));
  if (!(miss_penalty >= 0))
    throw std::invalid_argument(
        Describe("DetectionErrorOptions", "miss_penalty", miss_penalty, ">= 0"));
  if (!(located_radii > 0 && located_radii <= max_error_radii))
    throw std::invalid_argument(Describe("DetectionErrorOptions", "located_radii", located_radii,
                                         "in (0, max_error_radii]"));
  if (!(false_detection_penalty >= 0))
    throw std::invalid_argument(Describe("DetectionErrorOptions", "false_detection_penalty",
                                         false_detection_penalty, ">= 0"));
}

void HoughParameterSearchOptions::Validate() const {
  error.Validate();
  constexpr const char* kOwner = "HoughParameterSearchOptions";
  if (max_pattern_iterations < 0 || max_pattern_iterations > 100)
    throw std::invalid_argument(
        Describe(kOwner, "max_pattern_iterations", max_pattern_iterations, "in 0..100"));
  if (!(initial_log_step > 0))
    throw std::invalid_argument(Describe(kOwner, "initial_log_step", initial_log_step, "> 0"));
  if (!(min_log_step > 0))
    throw std::invalid_argument(Describe(kOwner, "min_log_step", min_log_step, "> 0"));
  if (max_search_frames < 1 || max_search_frames > 10000)
    throw std::invalid_argument(
        Describe(kOwner, "max_search_frames", max_search_frames, "in 1..10000"));
  if (max_ceres_iterations < 1 || max_ceres_iterations > 1000)
    throw std::invalid_argument(
        Describe(kOwner, "max_ceres_iterations", max_ceres_iterations, "in 1..1000"));
  if (!(radius_margin >= 0 && radius_margin <= 2))
    throw std::invalid_argument(Describe(kOwner, "radius_margin", radius_margin, "in 0..2"));
}

std::string DiscreteChoice::ToString() const {
  std::ostringstream s;
  s << "source=" << sphere::ToString(source);
  if (source != DetectorSource::kHsv) s << " method=" << sphere::ToString(method) << " dp=" << dp;
  s << " downscale=" << full_frame_downscale << " error=" << error;
  return s.str();
}

DetectionScore ScoreDetection(const MarkerDetector::Options& options,
                              const std::vector<cv::Mat>& frames,
                              const std::vector<std::vector<Circle>>& circles,
                              const DetectionErrorOptions& error_options) {
  error_options.Validate();
  CheckSizes(frames, circles, "ScoreDetection");
  MarkerDetector detector(WholeFrameMode(FullFrameSearchOptions(options)));
  std::vector<CircleCandidate> found;
  DetectionScore score;
  double error_sum = 0, error_radii_sum = 0;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const std::vector<Circle> truth = ScoredCircles(circles[i], frames[i].size());
    detector.Detect(frames[i], cv::Rect(0, 0, frames[i].cols, frames[i].rows), std::nullopt, 0.0,
                    &found);
    ScoreFrame(found, truth, error_options, &score, &error_sum, &error_radii_sum);
  }
  if (score.markers > 0) {
    score.error = error_sum / score.markers;
    score.recall = static_cast<double>(score.detected) / score.markers;
  }
  if (score.detected > 0) score.mean_error_radii = error_radii_sum / score.detected;
  return score;
}

HoughParameterSearchResult SearchHoughParameters(const MarkerDetector::Options& start,
                                                 const std::vector<cv::Mat>& frames,
                                                 const std::vector<std::vector<Circle>>& circles,
                                                 const HoughParameterSearchOptions& options) {
  options.Validate();
  start.Validate();
  CheckSizes(frames, circles, "SearchHoughParameters");
  double r_min = std::numeric_limits<double>::infinity(), r_max = 0;
  for (const auto& cs : circles) {
    for (const Circle& c : cs) {
      r_min = std::min(r_min, c.r);
      r_max = std::max(r_max, c.r);
    }
  }
  if (!(r_max > 0)) {
    throw std::invalid_argument("SearchHoughParameters: no labelled marker to learn from.");
  }

  HoughParameterSearchResult result;
  Evaluator evaluate_all{frames, circles, options.error};
  result.before = evaluate_all(start);
  // The search proper runs on an evenly spread subset of the frames (each evaluation is a
  // full-frame detector pass per frame); the last steps and the result use every frame.
  std::vector<cv::Mat> search_frames;
  std::vector<std::vector<Circle>> search_circles;
  const std::size_t n_search =
      std::min(frames.size(), static_cast<std::size_t>(options.max_search_frames));
  for (std::size_t k = 0; k < n_search; ++k) {
    const std::size_t i = (2 * k + 1) * frames.size() / (2 * n_search);
    search_frames.push_back(frames[i]);
    search_circles.push_back(circles[i]);
  }
  Evaluator evaluate{search_frames, search_circles, options.error};

  // Radius windows from the labels.
  MarkerDetector::Options best = start;
  const double lo = std::max(2.0, r_min * (1.0 - options.radius_margin));
  const double hi = std::min(1000.0, std::max(lo + 1.0, r_max * (1.0 + options.radius_margin)));
  best.hsv.min_radius_px = best.hough.min_radius_px = lo;
  best.hsv.max_radius_px = best.hough.max_radius_px = hi;
  best.hough.min_dist_px = std::max(1.0, std::min(best.hough.min_dist_px, lo));
  DetectionScore best_score = evaluate(best);
  double best_error = best_score.error;

  // Discrete parameters by enumeration. Downscaling is tried only when the smallest marker keeps
  // a radius of at least 2 px once shrunk.
  if (options.enumerate_discrete) {
    const MarkerDetector::Options base = best;
    std::vector<int> downscales{1};
    if (lo >= 4.0) downscales.push_back(2);
    for (DetectorSource source :
         {DetectorSource::kBoth, DetectorSource::kHsv, DetectorSource::kHough}) {
      for (HoughMethod method : {HoughMethod::kGradient, HoughMethod::kGradientAlt}) {
        if (source == DetectorSource::kHsv && method != HoughMethod::kGradient) continue;
        for (double dp : {1.0, 1.5}) {
          if (source == DetectorSource::kHsv && dp != 1.0) continue;
          for (int downscale : downscales) {
            MarkerDetector::Options o = base;
            o.source = source;
            o.hough.method = method;
            o.hough.dp = dp;
            o.full_frame_downscale = downscale;
            const DetectionScore score = evaluate(o);
            DiscreteChoice choice{source, method, dp, downscale, score.error};
            result.choices.push_back(choice);
            if (choice.error < best_error) {
              best_error = choice.error;
              best_score = score;
              best = o;
            }
          }
        }
      }
    }
  }

  // The full-frame checks that help on one footage and hurt on another are discrete too: the
  // search inside components merged with a surface of the marker's colour, and dropping flat
  // discs when another candidate is shaded (in a dim, noisy clip a gray marker's shading sinks
  // toward the noise: on the lowlight look they cost check-set recall 100 -> 54 %). Tried on
  // the best combination only, so the enumeration stays small.
  if (options.enumerate_discrete) {
    const MarkerDetector::Options base = best;
    // The merged-component search runs only where both detectors run on the mask and the
    // whole-frame Hough does not already cover it; elsewhere the flag changes nothing.
    const bool merged_search_runs = base.source == DetectorSource::kBoth && !base.full_frame_hough;
    for (const bool merged : {false, true}) {
      if (merged != base.merged_blob_hough && !merged_search_runs) continue;
      for (const double shading : {0.0, MarkerDetector::Options::kShadingSnr}) {
        if (merged == base.merged_blob_hough && shading == base.min_shading_snr) continue;
        MarkerDetector::Options o = base;
        o.merged_blob_hough = merged;
        o.min_shading_snr = shading;
        const DetectionScore score = evaluate(o);
        if (score.error < best_error) {
          best_error = score.error;
          best_score = score;
          best = o;
        }
      }
    }
  }

  // Continuous thresholds: compass search in log space (the error is piecewise constant).
  struct Knob {
    double* (*field)(MarkerDetector::Options*);
    double min, max;
    bool for_counts_only = false;  // moves must detect more markers or fewer false circles
  };
  std::vector<Knob> knobs;
  if (best.source != DetectorSource::kHsv) {
    knobs.push_back(
        {[](MarkerDetector::Options* o) { return &o->hough.canny_threshold; }, 5.0, 400.0});
    knobs.push_back({[](MarkerDetector::Options* o) { return &o->hough.min_dist_px; }, 1.0, 200.0});
    knobs.push_back({[](MarkerDetector::Options* o) { return &o->hough.blur_sigma_px; }, 0.3, 5.0});
    if (best.hough.method == HoughMethod::kGradient) {
      knobs.push_back(
          {[](MarkerDetector::Options* o) { return &o->hough.accumulator_threshold; }, 3.0, 200.0});
    } else {
      knobs.push_back(
          {[](MarkerDetector::Options* o) { return &o->hough.alt_perfectness; }, 0.2, 1.0});
    }
  }
  if (best.source != DetectorSource::kHough) {
    knobs.push_back({[](MarkerDetector::Options* o) { return &o->hsv.min_fill_ratio; }, 0.1, 0.95});
  }
  // The widest transition the refinement calls a rim depends on the camera: its blur, and in
  // a dark noisy frame the noise that makes a few samples across a sharp rim look like a wide
  // ramp. Two costs of the bound are invisible to the error function of a few still frames,
  // so it is searched one way and on counts only:
  //   * tightened, it rejects the fit frames' clutter, and the blurred rims of moving markers
  //     with it (measured: no marker left tracked once acquired on the coloured clip);
  //   * widened, it lets the shading's ramp pass as a rim, which pulls a tracked marker's fit
  //     toward its lit side (engine precision@1px 0.993 -> 0.948 on that clip for a 0.001
  //     lower fit error): it is widened only for markers it makes detected or located (a
  //     noisy rim refined at all, instead of the mask blob's centre on the lit part), or
  //     false circles it removes, never for sub-pixel centre changes.
  knobs.push_back({[](MarkerDetector::Options* o) { return &o->refinement.max_edge_sigma_px; },
                   start.refinement.max_edge_sigma_px, 5.0, true});
  if (!knobs.empty() && options.max_pattern_iterations > 0) {
    double step = options.initial_log_step;
    for (int it = 0; it < options.max_pattern_iterations && step >= options.min_log_step; ++it) {
      ++result.pattern_iterations;
      bool improved = false;
      for (const Knob& knob : knobs) {
        for (double direction : {+1.0, -1.0}) {
          MarkerDetector::Options trial = best;
          double* value = knob.field(&trial);
          const double moved = std::clamp(*value * std::exp(direction * step), knob.min, knob.max);
          if (moved == *value) continue;
          *value = moved;
          const DetectionScore score = evaluate(trial);
          const bool counts_better = score.detected > best_score.detected ||
                                     score.located > best_score.located ||
                                     score.false_detections < best_score.false_detections;
          if (score.error < best_error - 1e-12 && (!knob.for_counts_only || counts_better)) {
            best_error = score.error;
            best_score = score;
            best = trial;
            improved = true;
            break;
          }
        }
      }
      if (!improved) step *= 0.5;
    }
  }

  // Score weights and min_score with Ceres on the smoothed error of a fixed candidate pool.
  if (options.fit_score_weights) {
    MarkerDetector::Options pool_options = WholeFrameMode(FullFrameSearchOptions(best));
    pool_options.min_score = 0.0;
    MarkerDetector detector(pool_options);
    std::vector<CircleCandidate> found;
    std::vector<FramePool> pools;
    for (std::size_t i = 0; i < frames.size(); ++i) {
      const std::vector<Circle> truth = ScoredCircles(circles[i], frames[i].size());
      detector.Detect(frames[i], cv::Rect(0, 0, frames[i].cols, frames[i].rows), std::nullopt, 0.0,
                      &found);
      FramePool pool;
      pool.true_candidates.resize(truth.size());
      // The error function keeps a frame's best truth.size() candidates: one ranked below
      // them costs nothing whatever min_score is, and counting it would push min_score above
      // every clutter circle of the fit frames, at the expense of the weaker true markers of
      // other frames.
      for (std::size_t rank = 0; rank < found.size(); ++rank) {
        const CircleCandidate& c = found[rank];
        bool near_marker = false;
        for (std::size_t m = 0; m < truth.size(); ++m) {
          const double d = std::hypot(c.circle.cx - truth[m].cx, c.circle.cy - truth[m].cy);
          if (d <= kTrueCandidateRadii * truth[m].r) {
            pool.true_candidates[m].push_back({c.colour_score, c.edge_support, c.fit_residual_px});
          }
          if (d <= options.error.max_error_radii * truth[m].r) near_marker = true;
        }
        if (!near_marker && rank < truth.size()) {
          pool.false_candidates.push_back({c.colour_score, c.edge_support, c.fit_residual_px});
        }
      }
      pools.push_back(std::move(pool));
    }
    const bool use_colour = best.source != DetectorSource::kHough;
    double params[2] = {std::log(std::max(best.colour_weight, 1e-3)), best.min_score};
    ceres::Problem problem;
    const double miss_w = std::sqrt(options.error.miss_penalty);
    const double false_w = std::sqrt(options.error.false_detection_penalty);
    int blocks = 0;
    for (const FramePool& pool : pools) {
      for (const auto& candidates : pool.true_candidates) {
        if (candidates.empty()) continue;  // no parameter of the score can recover it
        problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<MissResidual, 1, 2>(new MissResidual{
                candidates, miss_w, best.edge_weight, best.residual_scale_px, use_colour}),
            nullptr, params);
        ++blocks;
      }
      for (const PooledCandidate& c : pool.false_candidates) {
        problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<FalseResidual, 1, 2>(new FalseResidual{
                c, false_w, best.edge_weight, best.residual_scale_px, use_colour}),
            nullptr, params);
        ++blocks;
      }
    }
    if (blocks > 0) {
      problem.SetParameterLowerBound(params, 0, std::log(0.05));
      problem.SetParameterUpperBound(params, 0, std::log(20.0));
      problem.SetParameterLowerBound(params, 1, 0.05);
      problem.SetParameterUpperBound(params, 1, 0.95);
      if (!use_colour) problem.SetManifold(params, new ceres::SubsetManifold(2, {0}));
      ceres::Solver::Options solver_options;
      solver_options.max_num_iterations = options.max_ceres_iterations;
      solver_options.linear_solver_type = ceres::DENSE_QR;
      ceres::Solver::Summary summary;
      ceres::Solve(solver_options, &problem, &summary);
      result.ceres_iterations = static_cast<int>(summary.iterations.size());
      MarkerDetector::Options trial = best;
      if (use_colour) trial.colour_weight = std::exp(params[0]);
      trial.min_score = params[1];
      if (evaluate_all(trial).error <= evaluate_all(best).error) best = trial;
    }
  }

  result.options = best;
  result.after = evaluate_all(best);
  // The search starts from radius windows drawn from the labels and works on a subset of the
  // frames, so it can end worse on all of them than where it began (real footage labelled with
  // a nominal radius, as av1 is): the start is kept then, and a calibration never makes the
  // detector worse on the frames it was fitted to.
  if (result.before.error < result.after.error) {
    result.options = start;
    result.after = result.before;
  }
  result.evaluations = evaluate.evaluations + evaluate_all.evaluations;
  return result;
}

}  // namespace sphere
