#include "sphere/marker_detector.hpp"

#include <algorithm>
#include <cmath>

#include "sphere/frame_format.hpp"
#include "sphere/internal/detector_checks.hpp"
#include "sphere/internal/scratch_mat.hpp"

namespace sphere {

using internal::ThrowOption;

const char* ToString(DetectorSource source) {
  switch (source) {
    case DetectorSource::kHsv:
      return "hsv";
    case DetectorSource::kHough:
      return "hough";
    case DetectorSource::kBoth:
      return "both";
  }
  return "both";
}

std::optional<DetectorSource> DetectorSourceFromString(std::string_view text) {
  if (text == "hsv") return DetectorSource::kHsv;
  if (text == "hough") return DetectorSource::kHough;
  if (text == "both") return DetectorSource::kBoth;
  return std::nullopt;
}

void MarkerDetector::Options::Validate() const {
  hsv.Validate();
  hough.Validate();
  refinement.Validate();
  const std::string p = "MarkerDetector::Options.";
  auto f = [&](const char* n) { return p + n; };
  if (max_candidates < 1 || max_candidates > 1000) {
    ThrowOption(f("max_candidates").c_str(), max_candidates, "must be in 1..1000");
  }
  if (!(min_score >= 0 && min_score <= 1)) {
    ThrowOption(f("min_score").c_str(), min_score, "must be in 0..1");
  }
  for (auto [name, w] : {std::pair{"colour_weight", colour_weight},
                         {"edge_weight", edge_weight},
                         {"size_weight", size_weight},
                         {"distance_weight", distance_weight}}) {
    if (!(w >= 0)) ThrowOption(f(name).c_str(), w, "must be >= 0");
  }
  if (!(colour_weight + edge_weight > 0)) {
    ThrowOption(f("edge_weight").c_str(), edge_weight,
                "must be > 0 when colour_weight is 0 (a score needs a term)");
  }
  if (!(size_sigma_ratio > 0)) {
    ThrowOption(f("size_sigma_ratio").c_str(), size_sigma_ratio, "must be > 0");
  }
  if (!(residual_scale_px > 0)) {
    ThrowOption(f("residual_scale_px").c_str(), residual_scale_px, "must be > 0");
  }
  if (!(early_accept_score >= 0 && early_accept_score <= 1)) {
    ThrowOption(f("early_accept_score").c_str(), early_accept_score, "must be in 0..1");
  }
  if (!(prior_radius_sigma_ratio > 0)) {
    ThrowOption(f("prior_radius_sigma_ratio").c_str(), prior_radius_sigma_ratio, "must be > 0");
  }
  if (full_frame_downscale < 1 || full_frame_downscale > 8) {
    ThrowOption(f("full_frame_downscale").c_str(), full_frame_downscale, "must be in 1..8");
  }
  if (full_frame_min_pixels < 1) {
    ThrowOption(f("full_frame_min_pixels").c_str(), full_frame_min_pixels, "must be >= 1");
  }
  if (max_refined < 1 || max_refined > 1000) {
    ThrowOption(f("max_refined").c_str(), max_refined, "must be in 1..1000");
  }
}

namespace {
// Share of the prior disc's area that the window's signature mask must reach for the colour
// term to count (see Detect).
constexpr double kMinColourEvidence = 0.2;
// Full frame: a fit from a mask blob smaller than this share of the blob's radius is retried
// from the blob's radius times kWideSeedRadiusRatio (see Detect).
constexpr double kMinFitToMaskRadius = 0.85;
constexpr double kWideSeedRadiusRatio = 1.3;

HsvDetector::Options Shrunk(HsvDetector::Options o, int factor) {
  o.downscale = std::max(o.downscale, factor);
  return o;
}
// In a search window the refinement seeded from the tracker's prior already finds a marker
// merged with its surroundings (an earlier split variant cost the approach preset P@1 there):
// splitting merged components is for the full-frame search, which has no prior.
HsvDetector::Options WithoutSplitting(HsvDetector::Options o) {
  o.split_merged_components = false;
  return o;
}
HoughDetector::Options Shrunk(HoughDetector::Options o, int factor) {
  o.downscale = std::max(o.downscale, factor);
  return o;
}
// Search windows are searched on every frame for every marker: there the gradient method
// runs on the detector's own scratch (the same circles, no allocation per call).
HoughDetector::Options AllocationFree(HoughDetector::Options o) {
  o.allocation_free = true;
  return o;
}
const MarkerDetector::Options& Validated(const MarkerDetector::Options& o) {
  o.Validate();
  return o;
}
}  // namespace

MarkerDetector::MarkerDetector(const Options& options)
    : options_(Validated(options)),
      roi_hsv_(WithoutSplitting(options_.hsv)),
      full_hsv_(Shrunk(options_.hsv, options_.full_frame_downscale)),
      roi_hough_(AllocationFree(options_.hough)),
      full_hough_(Shrunk(options_.hough, options_.full_frame_downscale)),
      refiner_(options_.refinement) {
  raw_.reserve(256);
  refined_.reserve(256);
}

double MarkerDetector::Score(const CircleCandidate& c, const std::optional<Circle>& prior,
                             double prior_sigma_px, bool have_colour) const {
  double sum = 0, weights = 0;
  if (have_colour) {
    sum += options_.colour_weight * c.colour_score;
    weights += options_.colour_weight;
  }
  const double res = c.fit_residual_px / options_.residual_scale_px;
  sum += options_.edge_weight * c.edge_support / (1.0 + res * res);
  weights += options_.edge_weight;
  if (prior && prior->r > 0) {
    const double dr = (c.circle.r - prior->r) / (options_.size_sigma_ratio * prior->r);
    sum += options_.size_weight * std::exp(-0.5 * dr * dr);
    weights += options_.size_weight;
    if (prior_sigma_px > 0) {
      const double d =
          std::hypot(c.circle.cx - prior->cx, c.circle.cy - prior->cy) / prior_sigma_px;
      sum += options_.distance_weight * std::exp(-0.5 * d * d);
      weights += options_.distance_weight;
    }
  }
  return weights > 0 ? sum / weights : 0.0;
}

bool MarkerDetector::RefineCandidate(const CircleCandidate& raw, const cv::Rect& region,
                                     double radius_sigma_px, double centre_sigma_px,
                                     HsvDetector* hsv, const std::optional<Circle>& prior,
                                     double prior_sigma_px, CircleCandidate* out) {
  Circle local = raw.circle;
  local.cx -= region.x;
  local.cy -= region.y;
  RefinedCircle fit;
  if (!refiner_.Refine(gray_, local, radius_sigma_px, centre_sigma_px, &fit)) return false;
  *out = raw;
  out->circle = fit.circle;
  out->circle.cx += region.x;
  out->circle.cy += region.y;
  out->edge_support = fit.edge_support;
  out->fit_residual_px = fit.fit_residual_px;
  out->refined = true;
  if (hsv != nullptr) out->colour_score = hsv->ColourScore(out->circle);
  out->score = Score(*out, prior, prior_sigma_px, hsv != nullptr && colour_informative_);
  return true;
}

void MarkerDetector::Reserve(const cv::Size& largest_roi, double max_radius_px) {
  roi_hsv_.Reserve(largest_roi);
  roi_hough_.Reserve(largest_roi);
  // PrepareGray's region: the roi plus its margin on each side.
  const int margin = static_cast<int>(std::ceil(1.5 * max_radius_px)) + 4;
  internal::ScratchMat(&gray_storage_,
                       cv::Size(largest_roi.width + 2 * margin, largest_roi.height + 2 * margin),
                       CV_8U);
}

void MarkerDetector::PrepareGray(const cv::Mat& frame, const cv::Rect& roi, double max_radius_px) {
  // Gray copy of the roi plus a margin: a disc found near the roi border is refined whole.
  const int margin = static_cast<int>(std::ceil(1.5 * max_radius_px)) + 4;
  const cv::Rect region =
      cv::Rect(roi.x - margin, roi.y - margin, roi.width + 2 * margin, roi.height + 2 * margin) &
      cv::Rect(0, 0, frame.cols, frame.rows);
  if (region == gray_region_ && !gray_.empty() && gray_source_ == frame.data) return;
  if (frame_gray_ != nullptr) {
    // ToGray8 converts pixel by pixel, so the region of the whole frame's gray is the same
    // image; the refinement only samples inside it, so a view serves as well as a copy.
    gray_ = (*frame_gray_)(region);
  } else {
    gray_ = internal::ScratchMat(&gray_storage_, region.size(), CV_8U);
    ToGray8(frame(region), &gray_);
  }
  gray_region_ = region;
  gray_source_ = frame.data;
}

void MarkerDetector::Detect(const cv::Mat& frame, const cv::Mat& frame_gray, const cv::Rect& roi,
                            const std::optional<Circle>& prior, double prior_sigma_px,
                            std::vector<CircleCandidate>* out) {
  const bool usable =
      !frame_gray.empty() && frame_gray.size() == frame.size() && frame_gray.type() == CV_8UC1;
  frame_gray_ = usable ? &frame_gray : nullptr;
  struct Forget {
    const cv::Mat** gray;
    ~Forget() { *gray = nullptr; }
  } forget{&frame_gray_};
  Detect(frame, roi, prior, prior_sigma_px, out);
}

void MarkerDetector::Detect(const cv::Mat& frame, const cv::Rect& roi,
                            const std::optional<Circle>& prior, double prior_sigma_px,
                            std::vector<CircleCandidate>* out) {
  internal::CheckFrameAndRoi("MarkerDetector::Detect", frame, roi);
  out->clear();
  raw_.clear();
  refined_.clear();
  gray_source_ = nullptr;  // a new frame may reuse the old one's buffer
  const bool full = roi.area() >= options_.full_frame_min_pixels;
  HsvDetector& hsv = full ? full_hsv_ : roi_hsv_;
  HoughDetector& hough = full ? full_hough_ : roi_hough_;
  const bool use_hsv = options_.source != DetectorSource::kHough;
  // Full frame: Hough over 848x480 costs several ms on our 2 cores, so with kBoth the mask
  // alone proposes candidates unless full_frame_hough asks for both.
  const bool use_hough =
      options_.source == DetectorSource::kHough ||
      (options_.source == DetectorSource::kBoth && (!full || options_.full_frame_hough));
  const bool have_prior = prior && prior->r > 0;
  const double radius_sigma = have_prior ? options_.prior_radius_sigma_ratio * prior->r : 0.0;

  // ROI mode, fast path: the tracker's prediction is usually right, and one refinement from
  // it costs a fraction of running both detectors. Accept it alone when it scores well.
  colour_informative_ = true;
  bool mask_computed = false;  // hsv holds this frame's mask of roi
  if (!full && have_prior && use_hsv) {
    hsv.ComputeMask(frame, roi);
    mask_computed = true;
    // A window where almost nothing matches the signature says that the light has changed
    // (a dark frame pushes a gray marker below the signature's V range, glare above it), not
    // that the marker is absent: colour then scores nothing and drops out of the score
    // instead of voting every candidate down. Measured as matched pixels against the
    // expected disc area (a disc covering the whole window gives the window's matched share).
    const double half_diagonal = 0.5 * std::hypot(roi.width, roi.height) + 1.0;
    const double matched_share = hsv.ColourScore(
        Circle{roi.x + 0.5 * (roi.width - 1), roi.y + 0.5 * (roi.height - 1), half_diagonal});
    const double matched_px = matched_share * roi.area();
    colour_informative_ = matched_px >= kMinColourEvidence * CV_PI * prior->r * prior->r;
  }
  if (!full && have_prior && options_.seed_from_prior) {
    PrepareGray(frame, roi, prior->r);
    CircleCandidate seed, refined;
    seed.circle = *prior;
    const bool seed_ok = RefineCandidate(seed, gray_region_, radius_sigma, prior_sigma_px,
                                         use_hsv ? &hsv : nullptr, prior, prior_sigma_px, &refined);
    if (seed_ok) {
      if (refined.score >= options_.early_accept_score) {
        out->push_back(refined);
        return;
      }
      if (refined.score >= options_.min_score) refined_.push_back(refined);
    }
  }
  // Refines raw_[first..] into refined_; returns the best score reached.
  auto refine_from = [&](std::size_t first, bool from_mask) {
    double best = 0.0;
    const std::size_t limit = static_cast<std::size_t>(options_.max_refined);
    if (raw_.size() > limit) raw_.resize(limit);
    if (first >= raw_.size()) return best;
    double max_r = have_prior ? prior->r : 0.0;
    for (const CircleCandidate& c : raw_) max_r = std::max(max_r, c.circle.r);
    PrepareGray(frame, roi, max_r);
    for (std::size_t i = first; i < raw_.size(); ++i) {
      const CircleCandidate& raw = raw_[i];
      CircleCandidate c;
      // ROI mode looks for the tracked marker, whose size the tracker knows: every candidate
      // is refined from its own centre with the prior radius and under the radius prior. Why:
      // the mask of a gray sphere in a dark frame, or Hough on its lit arc, proposes a disc
      // shrunk toward the lit side; refined from its own small radius it settles on the lit
      // arc (r -10..-25 %), the colour term prefers it, and it outranks the true disc.
      // Full frame (no prior): a size prior only where the candidate agrees with it.
      CircleCandidate seed = raw;
      double rs = 0.0;
      if (have_prior && !full) {
        seed.circle.r = prior->r;
        rs = radius_sigma;
      } else if (have_prior && std::abs(raw.circle.r - prior->r) < 0.3 * prior->r) {
        rs = radius_sigma;
      }
      bool ok = RefineCandidate(seed, gray_region_, rs, 0.0, use_hsv ? &hsv : nullptr, prior,
                                prior_sigma_px, &c);
      // Full frame, no size prior: the mask of a shaded sphere lies inside its outline (the
      // dark limb falls outside the signature), so a fit well inside the mask's disc has
      // locked onto a rim inside the marker (the terminator, the highlight). Measured in the
      // six-marker scene: fits at 0.7..0.8 of the mask's radius, 3..6 px off. It is refined
      // again from outside the true rim.
      const Circle& blob = raw.circle;
      const bool blob_inside = blob.cx - blob.r >= 0 && blob.cy - blob.r >= 0 &&
                               blob.cx + blob.r <= frame.cols - 1 &&
                               blob.cy + blob.r <= frame.rows - 1;
      // (A blob whose fit failed is not retried: in clutter most are not markers, and a
      // second refinement of each doubled the full-frame time in detector_bench.)
      if (from_mask && full && rs <= 0 && blob_inside && ok &&
          c.circle.r < kMinFitToMaskRadius * blob.r) {
        CircleCandidate wide_seed = seed, wide;
        wide_seed.circle.r *= kWideSeedRadiusRatio;
        ok = RefineCandidate(wide_seed, gray_region_, 0.0, 0.0, use_hsv ? &hsv : nullptr, prior,
                             prior_sigma_px, &wide) &&
             wide.circle.r >= kMinFitToMaskRadius * blob.r;
        // Without a fit that agrees with the mask, the blob is kept as it is (below).
        if (ok) c = wide;
      }
      if (!ok) {
        // A colour blob without a clean rim (motion blur, a partly hidden marker) is still a
        // detection, only a coarse one: kept unrefined, scored without the edge term's help.
        if (!options_.keep_unrefined || raw.fill_ratio <= 0) continue;
        c = raw;
        c.refined = false;
        c.edge_support = 0;
        c.score = Score(c, prior, prior_sigma_px, use_hsv && colour_informative_);
      }
      if (c.score >= options_.min_score) {
        refined_.push_back(c);
        best = std::max(best, c.score);
      }
    }
    return best;
  };
  double best_score = 0.0;
  for (const CircleCandidate& c : refined_) best_score = std::max(best_score, c.score);
  if (use_hsv) {
    if (mask_computed) {
      hsv.DetectWithLastMask(frame, roi, &raw_);  // ColourScore above only read the mask
    } else {
      hsv.Detect(frame, roi, &raw_);
    }
    best_score = std::max(best_score, refine_from(0, true));
  }
  // ROI mode: Hough costs more than the mask and its refinements together; once a mask
  // candidate scores as well as an accepted prior fit, it has nothing left to add.
  const bool settled = !full && have_prior && best_score >= options_.early_accept_score;
  if (use_hough && !settled) {
    const std::size_t first = raw_.size();
    hough.Detect(frame, roi, &raw_);
    // A Hough circle on a marker the mask already found would be refined twice.
    auto duplicate = [&](const CircleCandidate& h) {
      for (std::size_t i = 0; i < first; ++i) {
        const Circle& o = raw_[i].circle;
        if (std::hypot(h.circle.cx - o.cx, h.circle.cy - o.cy) < 0.3 * o.r &&
            std::abs(h.circle.r - o.r) < 0.3 * o.r) {
          return true;
        }
      }
      return false;
    };
    raw_.erase(
        std::remove_if(raw_.begin() + static_cast<std::ptrdiff_t>(first), raw_.end(), duplicate),
        raw_.end());
    refine_from(first, false);
  }
  std::sort(refined_.begin(), refined_.end(),
            [](const CircleCandidate& a, const CircleCandidate& b) { return a.score > b.score; });
  // Several seeds often converge on one marker: keep the best of each cluster.
  for (const CircleCandidate& c : refined_) {
    bool taken = false;
    for (const CircleCandidate& kept : *out) {
      if (std::hypot(c.circle.cx - kept.circle.cx, c.circle.cy - kept.circle.cy) <
          0.5 * std::max(c.circle.r, kept.circle.r)) {
        taken = true;
        break;
      }
    }
    if (taken) continue;
    out->push_back(c);
    if (out->size() >= static_cast<std::size_t>(options_.max_candidates)) break;
  }
}

}  // namespace sphere
