#include "sphere/marker_detector.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <limits>

#include "sphere/frame_format.hpp"
#include "sphere/internal/detector_checks.hpp"
#include "sphere/internal/lazy_gray.hpp"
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
  if (!(min_shading_snr >= 0)) {
    ThrowOption(f("min_shading_snr").c_str(), min_shading_snr, "must be >= 0");
  }
  if (max_refined < 1 || max_refined > 1000) {
    ThrowOption(f("max_refined").c_str(), max_refined, "must be in 1..1000");
  }
}

namespace {
// Share of the prior disc's area that the window's signature mask must reach for the colour
// term to count (see Detect).
constexpr double kMinColourEvidence = 0.2;
// Share of a prior-seeded fit's rays on its rim below which it is refined again under a wider
// prior (see Detect): half the rim, the refiner's contract for a partly hidden marker.
constexpr double kMinSeededRimShare = 0.5;
// Full frame: a fit from a mask blob smaller than this share of the blob's radius is retried
// from the blob's radius times kWideSeedRadiusRatio (see Detect).
constexpr double kMinFitToMaskRadius = 0.85;
constexpr double kWideSeedRadiusRatio = 1.3;
// Full frame: a smear candidate with a rim-fitted circle closer to its middle than this share
// of its half-width is that circle's blob (see Detect).
constexpr double kSmearExplainedShare = 0.5;
// Share of a disc found by the merged-component search (see Detect) that must match the
// signature: a marker's own disc matches at 0.6..1 (its dark limb and highlight fall out of
// a gray signature), while a ball of another colour there matches nothing.
constexpr double kMinMergedColourScore = 0.5;
// Merged-component search windows (see Detect): above this share of the frame a component
// is background and is not searched; up to this many px a window is searched unshrunk; and
// the windows searched add up to at most this many px (a shrunk window counting a quarter):
// Hough costs about 0.05 ms per 1000 px unshrunk, and the full-frame budget is 5 ms.
constexpr double kMaxMergedWindowShare = 0.25;
constexpr int kMaxFullResolutionWindowPx = 40000;
constexpr int kMergedSearchBudgetPx = 50000;
// Share of the frame's signature mask above which the mask cannot tell a marker from the
// background (see unselective_search in Detect): the share from which a merged component
// counts as background (kMaxMergedWindowShare), for the mask as a whole.
constexpr double kUnselectiveMaskShare = kMaxMergedWindowShare;
// Shading test (see ShadingSnr): the interior measured (inside the rim's blur and the
// limb's darkest band), the fewest pixels worth a verdict, the gray level from which the
// interior counts as clipped, and the noise floor of an 8-bit frame.
constexpr double kShadingRadiusRatio = 0.7;
constexpr int kMinShadingPixels = 12;
constexpr int kClippedGray = 250;
constexpr double kMinNoiseSigmaGray = 0.5;

HsvDetector::Options Shrunk(HsvDetector::Options o, int factor) {
  o.downscale = std::max(o.downscale, factor);
  return o;
}
// In a search window the refinement seeded from the tracker's prior already finds a marker
// merged with its surroundings (an earlier split variant cost the approach preset P@1 there):
// splitting merged components is for the full-frame search, which has no prior.
HsvDetector::Options WithoutSplitting(HsvDetector::Options o) {
  o.split_merged_components = false;
  // Likewise a smear: in a search window the prior-seeded refinement is the tracker's answer.
  o.find_smears = false;
  // And a window's edge cuts the tracked marker only where the window is off: the prior
  // placed it, and the prior-seeded refinement measures it.
  o.place_clipped_discs = false;
  return o;
}
// Every Hough circle is refined here (RefineCandidate), from its own centre, with the shaded
// sphere's edge model: HoughDetector's own rim re-fit would only add its cost.
HoughDetector::Options WithoutRimRefit(HoughDetector::Options o) {
  o.rim_refit = false;
  return o;
}
HoughDetector::Options Shrunk(HoughDetector::Options o, int factor) {
  o.downscale = std::max(o.downscale, factor);
  return WithoutRimRefit(o);
}
// Search windows are searched on every frame for every marker: there the gradient method
// runs on the detector's own scratch (the same circles, no allocation per call).
HoughDetector::Options AllocationFree(HoughDetector::Options o) {
  o.allocation_free = true;
  return WithoutRimRefit(o);
}
// hsv.ColourScore(disc) for a disc over all of the mask of `roi`: the share of matched mask
// pixels, counted whole instead of pixel by pixel against the disc (~2 % of the tracking
// thread's instructions). The same two integers, so the same double, as ColourScore; a disc
// that might leave out a corner pixel is scored by ColourScore itself.
double WholeMaskColourScore(const HsvDetector& hsv, const Circle& disc, const cv::Rect& roi) {
  const cv::Mat& mask = hsv.signature_mask();
  const int s = hsv.options().downscale;
  if (mask.empty() || mask.type() != CV_8UC1 || !(disc.r > 0)) return hsv.ColourScore(disc);
  // ColourScore's own arithmetic at the four corners: rounding is monotonic, so every pixel
  // between them is inside too.
  const double cx = (disc.cx - roi.x - 0.5 * (s - 1)) / s;
  const double cy = (disc.cy - roi.y - 0.5 * (s - 1)) / s;
  const double r = disc.r / s;
  for (const int y : {0, mask.rows - 1}) {
    const double dy2 = (y - cy) * (y - cy);
    for (const int x : {0, mask.cols - 1}) {
      if ((x - cx) * (x - cx) + dy2 > r * r) return hsv.ColourScore(disc);
    }
  }
  const long inside = static_cast<long>(mask.rows) * mask.cols;
  const long hits = cv::countNonZero(mask);
  return inside > 0 ? static_cast<double>(hits) / static_cast<double>(inside) : 0.0;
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
      merged_hough_(AllocationFree(options_.hough)),
      refiner_(options_.refinement) {
  raw_.reserve(256);
  refined_.reserve(256);
  shading_snr_.reserve(256);
  merged_raw_.reserve(256);
  merged_windows_.reserve(HsvDetector::kMaxMergedBoxes);
  merged_ends_.reserve(HsvDetector::kMaxMergedBoxes);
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
  out->edge_sigma_px = fit.edge_sigma_px;
  out->refined = true;
  if (hsv != nullptr) out->colour_score = hsv->ColourScore(out->circle);
  out->score = Score(*out, prior, prior_sigma_px, hsv != nullptr && colour_informative_);
  return true;
}

double MarkerDetector::ShadingSnr(const Circle& circle) const {
  const double cx = circle.cx - gray_region_.x, cy = circle.cy - gray_region_.y;
  const double r = kShadingRadiusRatio * circle.r;
  const int x0 = std::max(1, static_cast<int>(std::ceil(cx - r)));
  const int x1 = std::min(gray_.cols - 2, static_cast<int>(std::floor(cx + r)));
  const int y0 = std::max(0, static_cast<int>(std::ceil(cy - r)));
  const int y1 = std::min(gray_.rows - 1, static_cast<int>(std::floor(cy + r)));
  // Histograms, not sorted copies: no allocation, and 8-bit values need no more.
  std::array<int, 256> levels{};
  std::array<int, 4 * 255 + 1> second{};
  int n = 0;
  for (int y = y0; y <= y1; ++y) {
    const std::uint8_t* row = gray_.ptr<std::uint8_t>(y);
    const double dy2 = (y - cy) * (y - cy);
    for (int x = x0; x <= x1; ++x) {
      if ((x - cx) * (x - cx) + dy2 > r * r) continue;
      ++levels[row[x]];
      // Along the row: a linear shading ramp has none, pixel noise of sigma s gives sqrt(6) s.
      ++second[static_cast<std::size_t>(std::abs(row[x + 1] - 2 * row[x] + row[x - 1]))];
      ++n;
    }
  }
  if (n < kMinShadingPixels) return std::numeric_limits<double>::infinity();
  auto quantile = [n](const auto& hist, double q) {
    const int target = static_cast<int>(q * (n - 1));
    int seen = 0;
    for (std::size_t v = 0; v < hist.size(); ++v) {
      seen += hist[v];
      if (seen > target) return static_cast<int>(v);
    }
    return static_cast<int>(hist.size()) - 1;
  };
  const int p10 = quantile(levels, 0.1), p90 = quantile(levels, 0.9);
  // A clipped interior (glare, overexposure) has lost its shading: no verdict.
  if (p90 >= kClippedGray) return std::numeric_limits<double>::infinity();
  // Robust sigma: median |second difference| / 0.6745 / sqrt(6); floored for 8-bit
  // quantisation of a nearly noiseless frame.
  const double sigma =
      std::max(kMinNoiseSigmaGray, quantile(second, 0.5) / (0.6745 * std::sqrt(6.0)));
  return (p90 - p10) / sigma;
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
    if (gray_regions_ != nullptr) gray_regions_->Ensure(region);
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
                            std::vector<CircleCandidate>* out,
                            internal::GrayRegions* gray_regions) {
  const bool usable =
      !frame_gray.empty() && frame_gray.size() == frame.size() && frame_gray.type() == CV_8UC1;
  frame_gray_ = usable ? &frame_gray : nullptr;
  gray_regions_ = gray_regions;
  struct Forget {
    const cv::Mat** gray;
    internal::GrayRegions** regions;
    ~Forget() {
      *gray = nullptr;
      *regions = nullptr;
    }
  } forget{&frame_gray_, &gray_regions_};
  Detect(frame, roi, prior, prior_sigma_px, out);
}

void MarkerDetector::Detect(const cv::Mat& frame, const cv::Rect& roi,
                            const std::optional<Circle>& prior, double prior_sigma_px,
                            std::vector<CircleCandidate>* out) {
  internal::CheckFrameAndRoi("MarkerDetector::Detect", frame, roi);
  out->clear();
  raw_.clear();
  refined_.clear();
  shading_snr_.clear();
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
  // The radius range a marker may have: the union of both detectors' windows (the engine
  // narrows only Hough's, per radius band, so the union stays the configured range).
  const double min_marker_r = std::min(options_.hsv.min_radius_px, options_.hough.min_radius_px);
  const double max_marker_r = std::max(options_.hsv.max_radius_px, options_.hough.max_radius_px);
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
    const double matched_share = WholeMaskColourScore(
        hsv, Circle{roi.x + 0.5 * (roi.width - 1), roi.y + 0.5 * (roi.height - 1), half_diagonal},
        roi);
    const double matched_px = matched_share * roi.area();
    colour_informative_ = matched_px >= kMinColourEvidence * CV_PI * prior->r * prior->r;
  }
  if (!full && have_prior && options_.seed_from_prior) {
    PrepareGray(frame, roi, prior->r);
    CircleCandidate seed, refined;
    seed.circle = *prior;
    bool seed_ok = RefineCandidate(seed, gray_region_, radius_sigma, prior_sigma_px,
                                   use_hsv ? &hsv : nullptr, prior, prior_sigma_px, &refined);
    // A seeded fit holding less than half of its rim may have followed a prior that was off by
    // more than its sigma (the band it searched then misses the rim on one side, and the fit
    // settles between the rim and the prior). Refined again under twice that sigma (a wider
    // band), the fit with more rim support is kept. Measured: in the brightness sweep a prior
    // 2.2 px off (sigma 1 px) in a frame at gain ~0.2 was fitted 2.6 px off at support 0.35.
    if (seed_ok && refined.edge_support < kMinSeededRimShare) {
      CircleCandidate wider;
      if (RefineCandidate(seed, gray_region_, radius_sigma, 2.0 * prior_sigma_px,
                          use_hsv ? &hsv : nullptr, prior, prior_sigma_px, &wider) &&
          wider.edge_support > refined.edge_support) {
        refined = wider;
      }
    }
    if (seed_ok) {
      if (refined.score >= options_.early_accept_score) {
        out->push_back(refined);
        return;
      }
      if (refined.score >= options_.min_score) {
        refined_.push_back(refined);
        shading_snr_.push_back(std::numeric_limits<double>::infinity());
      }
    }
  }
  // Refines raw_[first..] into refined_; returns the best score reached.
  // min_colour: a refined circle whose disc matches the signature less is dropped.
  // own_budget: raw_[first..] gets max_refined refinements of its own instead of what the
  // earlier candidates left.
  auto refine_from = [&](std::size_t first, bool from_mask, double min_colour, bool own_budget) {
    double best = 0.0;
    const std::size_t limit =
        (own_budget ? first : 0) + static_cast<std::size_t>(options_.max_refined);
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
      // A smeared marker (HsvDetector's find_smears) has no circular rim: a circle fit locks
      // onto one end of the streak. It is reported where it was at mid-exposure, as what it
      // is, a coarse colour detection (below: unrefined, no edge support).
      bool ok = raw.smear_length_px <= 0 &&
                RefineCandidate(seed, gray_region_, rs, 0.0, use_hsv ? &hsv : nullptr, prior,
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
      // Full frame: the refined circle is the detector's best estimate of the size, and the
      // configured radius range is what a marker may measure. A mask or Hough proposal inside
      // it can refine onto a larger round object (a ball, a wheel hub) whose shaded limb the
      // mask cut short, or onto a highlight; such a fit is no marker's, and the proposal is
      // treated as one whose refinement failed.
      if (ok && full && (c.circle.r < min_marker_r || c.circle.r > max_marker_r)) ok = false;
      if (!ok) {
        // A colour blob without a clean rim (motion blur, a partly hidden marker) is still a
        // detection, only a coarse one: kept unrefined, scored without the edge term's help.
        if (!options_.keep_unrefined || raw.fill_ratio <= 0) continue;
        c = raw;
        c.refined = false;
        c.edge_support = 0;
        c.score = Score(c, prior, prior_sigma_px, use_hsv && colour_informative_);
      }
      if (c.score >= options_.min_score && c.colour_score >= min_colour) {
        refined_.push_back(c);
        // Full frame: judged below, once every candidate of the frame is known.
        shading_snr_.push_back(full && options_.min_shading_snr > 0
                                   ? ShadingSnr(c.circle)
                                   : std::numeric_limits<double>::infinity());
        best = std::max(best, c.score);
      }
    }
    return best;
  };
  double best_score = 0.0;
  for (const CircleCandidate& c : refined_) best_score = std::max(best_score, c.score);
  // refine_from reads at most max_refined candidates from the start of raw_.
  const auto max_refined = static_cast<std::size_t>(options_.max_refined);
  if (use_hsv) {
    if (mask_computed) {
      // ColourScore above only read the mask.
      hsv.DetectWithLastMask(frame, roi, &raw_, max_refined);
    } else {
      hsv.Detect(frame, roi, &raw_, max_refined);
    }
    best_score = std::max(best_score, refine_from(0, true, 0.0, false));
  }
  // ROI mode: Hough costs more than the mask and its refinements together; once a mask
  // candidate scores as well as an accepted prior fit, it has nothing left to add.
  const bool settled = !full && have_prior && best_score >= options_.early_accept_score;
  // Full frame without the whole-frame Hough: a marker lying on a surface of its own colour
  // (a gray ball on a light-gray panel, on a wheel's rim) merges with it into one component
  // too large or too ragged to be a disc, so the mask alone never proposes it. In the gray
  // image it is still a circle of edges: Hough searches the boxes of those components, a few
  // windows instead of the whole frame.
  const bool colour_proposes =
      full && use_hsv && !use_hough && options_.source == DetectorSource::kBoth;
  // Full frame: a signature that matches much of the frame (a white or gray marker over a
  // light table or wall) merges its markers with the background into one component, so the
  // mask proposes nothing there and the merged-component search skips that component as
  // background. The frame's gray edges still hold the markers' circles: the whole-frame
  // Hough (shrunk, as full_frame_hough's) proposes them, at its cost, but only on such
  // frames, where the mask is no proposal at all.
  const bool unselective_search = colour_proposes && options_.unselective_mask_hough &&
                                  cv::countNonZero(hsv.signature_mask()) >=
                                      kUnselectiveMaskShare * hsv.signature_mask().total();
  const bool merged_search = colour_proposes && !unselective_search && options_.merged_blob_hough &&
                             !hsv.merged_boxes().empty();
  // With the mask's candidates at max_refined, refine_from drops every Hough circle (the
  // whole-frame Hough shares their budget): the search, most of a full_frame_hough call,
  // would be wasted.
  // The same holds for the unselective-mask search: there the Hough circles get a budget of
  // their own, and on the default gray signature over gray clutter (detector_bench's
  // 848x480 row, every frame at max_refined mask blobs) the search plus those refinements
  // took the row from 6 to ~20 ms CPU while finding no marker; gated, av1 keeps 182 of the
  // 188 balls found ungated, at 0.677 precision instead of 0.667.
  const bool hough_refinable = raw_.size() < max_refined;
  if ((use_hough && !settled && hough_refinable) || merged_search ||
      (unselective_search && hough_refinable)) {
    const std::size_t first = raw_.size();
    if (use_hough || unselective_search) {
      hough.Detect(frame, roi, &raw_);
    } else {
      // The box plus a marker's radius: a marker at the component's edge (or one that
      // touches it only by its rim's blur) is searched whole.
      // A small window unshrunk, unlike the whole-frame search: at half resolution the
      // surface's own edge next to a marker's low-contrast rim blurs into it (the six-marker
      // scene: the marker on the panel's edge was missed in one frame); a large one shrunk,
      // for the time budget.
      const int margin = static_cast<int>(std::ceil(options_.hough.max_radius_px));
      merged_windows_.clear();
      merged_raw_.clear();
      int spent_px = 0;  // searched, in full-resolution px
      merged_ends_.clear();
      for (const cv::Rect& box : hsv.merged_boxes()) {
        const cv::Rect window = cv::Rect(box.x - margin, box.y - margin, box.width + 2 * margin,
                                         box.height + 2 * margin) &
                                roi;
        // A component spanning much of the frame is the background itself, in the colour of
        // a too permissive signature: searching it is the whole-frame Hough that
        // full_frame_hough asks for, at its cost.
        if (window.width <= 0 || window.height <= 0 ||
            window.area() > kMaxMergedWindowShare * roi.area()) {
          continue;
        }
        // Nested components (a wheel's tyre and rim) share one search.
        const bool searched =
            std::any_of(merged_windows_.begin(), merged_windows_.end(),
                        [&](const cv::Rect& w) { return (w & window) == window; });
        if (searched) continue;
        const bool unshrunk = window.area() <= kMaxFullResolutionWindowPx;
        const int cost = unshrunk ? window.area() : window.area() / 4;
        // Largest components first, until the time budget is spent.
        if (spent_px + cost > kMergedSearchBudgetPx) continue;
        spent_px += cost;
        merged_windows_.push_back(window);
        (unshrunk ? merged_hough_ : hough).Detect(frame, window, &merged_raw_);
        merged_ends_.push_back(merged_raw_.size());
      }
      // Best of every window first, then the second best of each, ...: max_refined caps the
      // refinements, and a large cluttered component (a wheel, thick with circles) must not
      // use them all before the panel next to it gets one.
      for (std::size_t rank = 0;; ++rank) {
        bool any = false;
        std::size_t begin = 0;
        for (std::size_t end : merged_ends_) {
          if (begin + rank < end) {
            any = true;
            // Refinement costs more than the search: circles of another colour (see
            // kMinMergedColourScore) are dropped before it.
            const CircleCandidate& h = merged_raw_[begin + rank];
            if (hsv.ColourScore(h.circle) >= kMinMergedColourScore) raw_.push_back(h);
          }
          begin = end;
        }
        if (!any) break;
      }
    }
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
    // A circle found inside a merged component stands for a marker of the signature's colour
    // (that is why its box was searched); a disc of another colour there is something else
    // (on the six-marker scene: the coloured balls beside the gray panel and the wheel).
    // The merged components' circles are the markers the mask could not propose at all:
    // however many blobs the mask found (a cluttered frame, a split that parted a component
    // into many cores), they still get refined.
    refine_from(first, false, use_hough ? 0.0 : kMinMergedColourScore, !use_hough);
  }
  // A full-frame search has no prior to tell a ball from any other round patch of the
  // signature's colour: a wheel hub, a disc printed on a panel. A lit ball is shaded (a lit
  // side, a terminator, a highlight: its interior spans tens of gray levels even in dim
  // light), while a flat disc is uniform to within its noise. Measured on the six-marker
  // scene: markers 30..47 noise sigmas, the hub 2..3, a panel's corner 5; on the real av1
  // clip the matched balls 9..89. One light falls on every ball of a frame, so the verdict
  // is relative: flat candidates are dropped only when another candidate of the same frame
  // is shaded (a frame where nothing shows shading, flat-rendered markers or a shadowless
  // light, gives no evidence against any).
  const bool some_shaded = std::any_of(shading_snr_.begin(), shading_snr_.end(),
                                       [&](double snr) { return snr >= options_.min_shading_snr; });
  if (full && options_.min_shading_snr > 0 && some_shaded) {
    std::size_t kept = 0;
    for (std::size_t i = 0; i < refined_.size(); ++i) {
      if (shading_snr_[i] >= options_.min_shading_snr) refined_[kept++] = refined_[i];
    }
    refined_.resize(kept);
  }
  // A smear where a rim-fitted circle agrees with its middle is that circle's blob (a short
  // smear, or a round marker's shaded mask, also passes as a disc, and the refinement found
  // its rim): the circle is the finer evidence, whatever the scores. Only a smear no fit
  // explains (none, or one locked onto an end of the streak) stays to be ranked.
  auto explained = [&](const CircleCandidate& smear) {
    if (smear.smear_length_px <= 0) return false;
    return std::any_of(refined_.begin(), refined_.end(), [&](const CircleCandidate& c) {
      return c.refined && std::hypot(c.circle.cx - smear.circle.cx, c.circle.cy - smear.circle.cy) <
                              kSmearExplainedShare * smear.circle.r;
    });
  };
  {
    // Compacted by hand, not by std::remove_if: `explained` reads refined_ while it is being
    // compacted. It looks only at non-smear circles, which are all kept, and a kept element
    // is copied forward before its slot is reused, so every one of them is still there.
    std::size_t kept = 0;
    for (std::size_t i = 0; i < refined_.size(); ++i) {
      if (!explained(refined_[i])) refined_[kept++] = refined_[i];
    }
    refined_.resize(kept);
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
