#include "sphere/hough_detector.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>

#include <opencv2/imgproc.hpp>

#include "sphere/frame_format.hpp"
#include "sphere/internal/detector_checks.hpp"
#include "sphere/internal/scratch_mat.hpp"

namespace sphere {

using internal::ThrowOption;

const char* ToString(HoughMethod method) {
  switch (method) {
    case HoughMethod::kGradient:
      return "gradient";
    case HoughMethod::kGradientAlt:
      return "gradient_alt";
  }
  return "gradient";
}

std::optional<HoughMethod> HoughMethodFromString(std::string_view text) {
  if (text == "gradient") return HoughMethod::kGradient;
  if (text == "gradient_alt") return HoughMethod::kGradientAlt;
  return std::nullopt;
}

void HoughDetector::Options::Validate() const {
  const char* p = "HoughDetector::Options.";
  auto name = [&](const char* f) { return std::string(p) + f; };
  if (!(dp >= 1 && dp <= 4)) ThrowOption(name("dp").c_str(), dp, "must be in 1..4");
  if (!(min_dist_px > 0)) ThrowOption(name("min_dist_px").c_str(), min_dist_px, "must be > 0");
  if (!(canny_threshold >= 1 && canny_threshold <= 1000)) {
    ThrowOption(name("canny_threshold").c_str(), canny_threshold, "must be in 1..1000");
  }
  if (!(accumulator_threshold >= 1 && accumulator_threshold <= 1000)) {
    ThrowOption(name("accumulator_threshold").c_str(), accumulator_threshold, "must be in 1..1000");
  }
  if (!(alt_perfectness > 0 && alt_perfectness <= 1)) {
    ThrowOption(name("alt_perfectness").c_str(), alt_perfectness, "must be in (0, 1]");
  }
  if (!(min_radius_px > 0)) {
    ThrowOption(name("min_radius_px").c_str(), min_radius_px, "must be > 0");
  }
  if (!(max_radius_px >= min_radius_px && max_radius_px <= 1000)) {
    ThrowOption(name("max_radius_px").c_str(), max_radius_px,
                "must be >= min_radius_px and <= 1000");
  }
  if (!(blur_sigma_px >= 0 && blur_sigma_px <= 10)) {
    ThrowOption(name("blur_sigma_px").c_str(), blur_sigma_px, "must be in 0..10");
  }
  if (downscale < 1 || downscale > 8) {
    ThrowOption(name("downscale").c_str(), downscale, "must be in 1..8");
  }
  if (max_candidates < 1 || max_candidates > 10000) {
    ThrowOption(name("max_candidates").c_str(), max_candidates, "must be in 1..10000");
  }
}

namespace {
// Rim re-fit (HoughDetector::RefitToRim). Why: the gradient Hough votes with every edge
// point, and on a shaded sphere lit from one side three contours are about round: the lit
// rim (a sharp step, the inside brighter than the background), the terminator inside the
// disc (a smooth ramp), and on the dark side the shadow's outer edge (darker inside), where
// the dark limb itself meets its shadow with almost no contrast. The vote peak then falls
// between them (2..7 px off for r 9..15, measured in hough_detector_test), or on the shadow.
// The rim is the one contour whose step is both sharp and of one polarity all along its
// visible arc, so the re-fit keeps, on rays around the Hough circle, the sharp edges of the
// dominant polarity and fits a circle to the largest consistent arc of them.
constexpr int kRimRays = 48;
constexpr double kRimFirstBandRatio = 0.45;   // first pass: r (1 +- this)
constexpr double kRimSecondBandRatio = 0.15;  // second pass, around the first fit
constexpr double kRimMinBandPx = 2.0;
constexpr double kRimStepPx = 0.5;  // px between samples along a ray
// An edge's contrast is measured this many samples (3 px) to either side; an edge wider than
// kRimMaxEdgeSigmaPx (the Gaussian sigma of a blurred step) is shading or a soft shadow, not
// a rim (a rim blurred by optics, codec and this derivative's own span measures ~1..1.3 px).
constexpr int kRimContrastSamples = 6;
constexpr double kRimMaxEdgeSigmaPx = 1.8;
// A ray's edge is a rim candidate when it reaches this share of the polarity's reference
// strength (its kRimReferenceRank-th strongest ray: a rim visible over an eighth of the circle
// sets the scale). The terminator's ramp is ~0.2 of a rim's step.
constexpr double kRimMinStrengthShare = 0.25;
constexpr int kRimReferenceRank = kRimRays / 8;
constexpr double kRimMinStrength = 3.0;     // gray levels per px, weaker is noise
constexpr int kRimMinEdges = kRimRays / 6;  // inlier rays: an arc of 60 degrees or more
// Edges within this distance of a circle support it, the nearer the more: a sharp rim's
// edges lie within ~0.3 px of it, and on an arc of 120..180 degrees a looser tolerance lets
// a smaller circle tangent to the lit rim collect the weaker edges at the arc's ends too.
constexpr double kRimTolerancePx = 0.75;
constexpr int kRimIterations = 8;          // IRLS iterations of the geometric fit
constexpr double kRimTukeyScale = 2.0;     // Tukey's biweight cut-off, in tolerances
constexpr double kRimMaxShiftRatio = 0.5;  // the re-fit may move the centre this share of r

float Bilinear(const cv::Mat& gray, double x, double y) {
  x = std::clamp(x, 0.0, gray.cols - 1.0);
  y = std::clamp(y, 0.0, gray.rows - 1.0);
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const int x1 = std::min(x0 + 1, gray.cols - 1), y1 = std::min(y0 + 1, gray.rows - 1);
  const double fx = x - x0, fy = y - y0;
  const std::uint8_t* r0 = gray.ptr<std::uint8_t>(y0);
  const std::uint8_t* r1 = gray.ptr<std::uint8_t>(y1);
  return static_cast<float>((1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x1]) +
                            fy * ((1 - fx) * r1[x0] + fx * r1[x1]));
}

// Solves the symmetric 3x3 system a x = b by Cramer's rule; false when singular.
bool Solve3(const double a[3][3], const double b[3], double x[3]) {
  const double det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) -
                     a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0]) +
                     a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
  if (!(std::abs(det) > 1e-12)) return false;
  for (int k = 0; k < 3; ++k) {
    double m[3][3];
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) m[i][j] = j == k ? b[i] : a[i][j];
    }
    x[k] = (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
            m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
            m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])) /
           det;
  }
  return true;
}

GradientCircleFinder::Options FinderOptions(const HoughDetector::Options& o) {
  GradientCircleFinder::Options f;
  f.dp = o.dp;
  f.min_dist_px = o.min_dist_px;
  f.canny_threshold = o.canny_threshold;
  f.accumulator_threshold = o.accumulator_threshold;
  f.min_radius_px = o.min_radius_px;
  f.max_radius_px = o.max_radius_px;
  f.blur_sigma_px = o.blur_sigma_px;
  f.downscale = o.downscale;
  f.max_circles = o.max_candidates;
  return f;
}
}  // namespace

HoughDetector::HoughDetector(const Options& options) : options_(options) {
  options_.Validate();
  if (options_.allocation_free && options_.method == HoughMethod::kGradient) {
    finder_.emplace(FinderOptions(options_));
    found_.reserve(static_cast<std::size_t>(options_.max_candidates));
  }
  rim_rays_.resize(kRimRays);
  for (std::vector<double>* v : {&rim_x_, &rim_y_, &rim_w_, &rim_strengths_}) {
    v->reserve(kRimRays);
  }
  rim_point_of_ray_.resize(kRimRays);
  rim_order_.reserve(static_cast<std::size_t>(options_.max_candidates));
  // A shrunk search rounds radii up to a multiple of the factor: its circles may exceed
  // max_radius_px by up to downscale px before they are filtered.
  const double widest_band_px =
      std::max(kRimMinBandPx, kRimFirstBandRatio * (options_.max_radius_px + options_.downscale));
  rim_profile_.reserve(static_cast<std::size_t>(2 * widest_band_px / kRimStepPx) + 2 +
                       2 * kRimContrastSamples);
}

void HoughDetector::SampleRim(const Circle& around, double band_px) {
  const double rho0 = std::max(1.0, around.r - band_px);
  const int n = static_cast<int>((around.r + band_px - rho0) / kRimStepPx) + 1;
  // The profile runs kRimContrastSpan beyond the band on both sides, for the contrast of an
  // edge at the band's ends; sample i of the band is profile sample i + m.
  const int m = kRimContrastSamples;
  rim_profile_.resize(static_cast<std::size_t>(n + 2 * m));
  const float* p = rim_profile_.data() + m;
  // Derivative along the ray, d gray / d rho, averaged over spans of 1 and 2 px (noise).
  auto derivative = [&](int i) {
    return (p[i + 1] + p[i + 2] - p[i - 1] - p[i - 2]) / (6.0 * kRimStepPx);
  };
  for (int k = 0; k < kRimRays; ++k) {
    const double a = 2.0 * CV_PI * k / kRimRays;
    const double dx = std::cos(a), dy = std::sin(a);
    for (int i = -m; i < n + m; ++i) {
      const double rho = rho0 + i * kRimStepPx;
      rim_profile_[static_cast<std::size_t>(i + m)] =
          Bilinear(gray_, around.cx + rho * dx, around.cy + rho * dy);
    }
    RayEdges& ray = rim_rays_[static_cast<std::size_t>(k)];
    ray = RayEdges{};
    // The strongest sharp edge of each polarity: a local extremum of the derivative whose
    // step, measured kRimContrastSpan px to either side, is no wider than a blurred rim's
    // (a Gaussian-blurred step of contrast C and width sigma peaks at C / (sqrt(2 pi) sigma)).
    // The terminator's ramp and a shadow's penumbra are wider.
    double prev = derivative(1), here = derivative(2);
    for (int i = 2; i + 2 < n; ++i) {
      const double next = derivative(i + 1);
      const bool is_max = here > 0 && here >= prev && here > next;
      const bool is_min = here < 0 && here <= prev && here < next;
      if ((is_max && here > ray.rising) || (is_min && -here > ray.falling)) {
        const double contrast = std::abs(p[i + m] - p[i - m]);
        const double width_px = contrast / (std::sqrt(2.0 * CV_PI) * std::abs(here));
        if (width_px <= kRimMaxEdgeSigmaPx) {
          const double den = prev - 2 * here + next;
          const double offset =
              std::abs(den) > 1e-9 ? std::clamp(0.5 * (prev - next) / den, -0.5, 0.5) : 0.0;
          const double rho = rho0 + (i + offset) * kRimStepPx;
          if (is_max) {
            ray.rho_rising = rho, ray.rising = here;
          } else {
            ray.rho_falling = rho, ray.falling = -here;
          }
        }
      }
      prev = here;
      here = next;
    }
  }
}

bool HoughDetector::RefitToRim(Circle* circle, double* evidence) {
  const Circle start = *circle;
  Circle c = start;
  bool falling = true;  // the polarity of the rim, chosen in the first pass
  double inlier_weight = 0;
  for (int pass = 0; pass < 2; ++pass) {
    const double band =
        std::max(kRimMinBandPx, (pass == 0 ? kRimFirstBandRatio : kRimSecondBandRatio) * c.r);
    SampleRim(c, band);
    // The reference strength of a polarity: its kRimReferenceRank-th strongest ray.
    auto reference = [&](bool of_falling) {
      rim_strengths_.clear();
      for (const RayEdges& ray : rim_rays_) {
        rim_strengths_.push_back(of_falling ? ray.falling : ray.rising);
      }
      std::nth_element(rim_strengths_.begin(), rim_strengths_.begin() + (kRimReferenceRank - 1),
                       rim_strengths_.end(), std::greater<double>());
      return rim_strengths_[kRimReferenceRank - 1];
    };
    double ref = reference(falling);
    if (pass == 0) {
      const double ref_rising = reference(false);
      if (ref_rising > ref) {
        falling = false;
        ref = ref_rising;
      }
    }
    const double threshold = std::max(kRimMinStrength, kRimMinStrengthShare * ref);
    rim_x_.clear();
    rim_y_.clear();
    rim_w_.clear();
    std::fill(rim_point_of_ray_.begin(), rim_point_of_ray_.end(), -1);
    for (int k = 0; k < kRimRays; ++k) {
      const RayEdges& ray = rim_rays_[static_cast<std::size_t>(k)];
      const double strength = falling ? ray.falling : ray.rising;
      if (strength < threshold) continue;
      const double rho = falling ? ray.rho_falling : ray.rho_rising;
      const double a = 2.0 * CV_PI * k / kRimRays;
      rim_point_of_ray_[static_cast<std::size_t>(k)] = static_cast<int>(rim_x_.size());
      rim_x_.push_back(c.cx + rho * std::cos(a) - start.cx);  // centred on the start
      rim_y_.push_back(c.cy + rho * std::sin(a) - start.cy);
      rim_w_.push_back(strength);
    }
    const std::size_t n = rim_x_.size();
    if (n < static_cast<std::size_t>(kRimMinEdges)) return false;
    const double tol = kRimTolerancePx;
    // Weight of the points within tol of a circle (start-centred coordinates).
    auto support = [&](double cx, double cy, double r) {
      const double lo = (r - tol) * (r - tol), hi = (r + tol) * (r + tol);
      double sum = 0;
      for (std::size_t i = 0; i < n; ++i) {
        const double dx = rim_x_[i] - cx, dy = rim_y_[i] - cy, d2 = dx * dx + dy * dy;
        if (d2 > lo && d2 < hi) {
          const double e = (std::sqrt(d2) - r) / tol;
          sum += rim_w_[i] * (1 - e * e);
        }
      }
      return sum;
    };
    double cx = c.cx - start.cx, cy = c.cy - start.cy, r = c.r;
    if (pass == 0) {
      // Consensus start (RANSAC in spirit, Fischler and Bolles 1981, with deterministic
      // samples): circles through the edges of three rays spread over 60..180 degrees, the
      // one supported by the most edge strength wins. A least-squares start would average
      // the rim with clutter edges on the rays where the rim is dark.
      double best = -1;
      for (int d = kRimRays / 12; d <= kRimRays / 4; d += kRimRays / 24) {
        for (int k = 0; k < kRimRays; ++k) {
          const int i0 = rim_point_of_ray_[static_cast<std::size_t>(k)];
          const int i1 = rim_point_of_ray_[static_cast<std::size_t>((k + d) % kRimRays)];
          const int i2 = rim_point_of_ray_[static_cast<std::size_t>((k + 2 * d) % kRimRays)];
          if (i0 < 0 || i1 < 0 || i2 < 0) continue;
          const double ax = rim_x_[static_cast<std::size_t>(i0)];
          const double ay = rim_y_[static_cast<std::size_t>(i0)];
          const double bx = rim_x_[static_cast<std::size_t>(i1)];
          const double by = rim_y_[static_cast<std::size_t>(i1)];
          const double qx = rim_x_[static_cast<std::size_t>(i2)];
          const double qy = rim_y_[static_cast<std::size_t>(i2)];
          const double den = 2 * (ax * (by - qy) + bx * (qy - ay) + qx * (ay - by));
          if (std::abs(den) < 1e-9) continue;
          const double a2 = ax * ax + ay * ay, b2 = bx * bx + by * by, q2 = qx * qx + qy * qy;
          const double hx = (a2 * (by - qy) + b2 * (qy - ay) + q2 * (ay - by)) / den;
          const double hy = (a2 * (qx - bx) + b2 * (ax - qx) + q2 * (bx - ax)) / den;
          const double hr = std::hypot(ax - hx, ay - hy);
          if (std::hypot(hx, hy) > kRimMaxShiftRatio * start.r ||
              std::abs(hr - start.r) > kRimFirstBandRatio * start.r) {
            continue;
          }
          const double w = support(hx, hy, hr);
          if (w > best) best = w, cx = hx, cy = hy, r = hr;
        }
      }
      if (best < 0) return false;
    }
    // Geometric fit, Gauss-Newton with Tukey's biweight (IRLS): a clutter edge or a bit of
    // the terminator that passed the strength test is an outlier, not a pull.
    const double cut = kRimTukeyScale * tol;
    int inliers = 0;
    for (int it = 0; it < kRimIterations; ++it) {
      double h[3][3] = {}, g[3] = {}, step[3];
      inliers = 0;
      inlier_weight = 0;
      for (std::size_t i = 0; i < n; ++i) {
        const double ex = rim_x_[i] - cx, ey = rim_y_[i] - cy;
        const double d = std::hypot(ex, ey);
        if (d < 1e-9) continue;
        const double e = d - r;
        if (std::abs(e) >= cut) continue;
        const double t = 1 - (e / cut) * (e / cut);
        const double w = rim_w_[i] * t * t;
        const double j[3] = {-ex / d, -ey / d, -1.0};
        for (int p = 0; p < 3; ++p) {
          for (int q = 0; q < 3; ++q) h[p][q] += w * j[p] * j[q];
          g[p] -= w * j[p] * e;
        }
        ++inliers;
        inlier_weight += w;
      }
      if (inliers < kRimMinEdges || !Solve3(h, g, step)) return false;
      cx += step[0];
      cy += step[1];
      r += step[2];
      if (std::abs(step[0]) + std::abs(step[1]) + std::abs(step[2]) < 1e-3) break;
    }
    c = Circle{start.cx + cx, start.cy + cy, r};
    if (!(std::hypot(cx, cy) <= kRimMaxShiftRatio * start.r) ||
        !(std::abs(r - start.r) <= kRimFirstBandRatio * start.r + kRimMinBandPx)) {
      return false;
    }
  }
  *circle = c;
  *evidence = inlier_weight;
  return true;
}

void HoughDetector::Reserve(const cv::Size& largest_roi) {
  internal::ScratchMat(&gray_storage_, largest_roi, CV_8U);
  if (finder_) finder_->Reserve(largest_roi);
}

void HoughDetector::Detect(const cv::Mat& frame, const cv::Rect& roi,
                           std::vector<CircleCandidate>* out) {
  internal::CheckFrameAndRoi("HoughDetector::Detect", frame, roi);
  const std::size_t first = out->size();
  FindCircles(frame, roi, out);
  if (!options_.rim_refit) return;
  // Re-fit at full resolution (the search may have run shrunk). Re-fitted circles come first,
  // most rim evidence first (a sphere's sharp lit rim before its own soft-edged shadow, which
  // Hough finds as a circle too); circles whose re-fit fails follow as Hough found them.
  rim_order_.clear();
  for (std::size_t i = first; i < out->size(); ++i) {
    CircleCandidate c = (*out)[i];
    Circle local{c.circle.cx - roi.x, c.circle.cy - roi.y, c.circle.r};
    double evidence = 0;
    if (RefitToRim(&local, &evidence)) {
      c.circle = Circle{roi.x + local.cx, roi.y + local.cy, local.r};
    }
    if (c.circle.r < options_.min_radius_px || c.circle.r > options_.max_radius_px) continue;
    rim_order_.push_back(RankedCircle{evidence, i, c});
  }
  std::sort(rim_order_.begin(), rim_order_.end(), [](const RankedCircle& a, const RankedCircle& b) {
    return a.evidence != b.evidence ? a.evidence > b.evidence : a.index < b.index;
  });
  out->resize(first);
  for (const RankedCircle& ranked : rim_order_) {
    // Several Hough circles of one sphere often settle on the same rim.
    const bool duplicate = std::any_of(
        out->begin() + static_cast<std::ptrdiff_t>(first), out->end(),
        [&](const CircleCandidate& o) {
          return std::hypot(o.circle.cx - ranked.candidate.circle.cx,
                            o.circle.cy - ranked.candidate.circle.cy) < options_.min_dist_px;
        });
    if (!duplicate) out->push_back(ranked.candidate);
  }
}

void HoughDetector::FindCircles(const cv::Mat& frame, const cv::Rect& roi,
                                std::vector<CircleCandidate>* out) {
  const int s = options_.downscale;
  gray_ = internal::ScratchMat(&gray_storage_, roi.size(), CV_8U);
  ToGray8(frame(roi), &gray_);
  if (finder_) {
    // Downscale and blur included; circles come back in roi coordinates, strongest first.
    finder_->Find(gray_, &found_);
    for (const GradientCircleFinder::Found& f : found_) {
      CircleCandidate c;
      c.circle = Circle{roi.x + f.circle.cx, roi.y + f.circle.cy, f.circle.r};
      if (c.circle.r < options_.min_radius_px || c.circle.r > options_.max_radius_px) continue;
      out->push_back(c);
    }
    return;
  }
  const cv::Mat* src = &gray_;
  if (s > 1) {
    small_ = internal::ScratchMat(
        &small_storage_, cv::Size(std::max(1, roi.width / s), std::max(1, roi.height / s)), CV_8U);
    cv::resize(gray_, small_, small_.size(), 0, 0, cv::INTER_AREA);
    src = &small_;
  }
  if (options_.blur_sigma_px > 0) {
    const double sigma = std::max(0.3, options_.blur_sigma_px / s);
    blurred_ = internal::ScratchMat(&blurred_storage_, src->size(), CV_8U);
    cv::GaussianBlur(*src, blurred_, cv::Size(), sigma, sigma, cv::BORDER_REPLICATE);
    src = &blurred_;
  }
  const int min_r = std::max(1, static_cast<int>(std::floor(options_.min_radius_px / s)));
  const int max_r = std::max(min_r, static_cast<int>(std::ceil(options_.max_radius_px / s)));
  const bool alt = options_.method == HoughMethod::kGradientAlt;
  circles_.clear();
  cv::HoughCircles(*src, circles_, alt ? cv::HOUGH_GRADIENT_ALT : cv::HOUGH_GRADIENT, options_.dp,
                   std::max(1.0, options_.min_dist_px / s), options_.canny_threshold,
                   alt ? options_.alt_perfectness : options_.accumulator_threshold, min_r, max_r);
  const std::size_t n =
      std::min(circles_.size(), static_cast<std::size_t>(options_.max_candidates));
  for (std::size_t i = 0; i < n; ++i) {
    CircleCandidate c;
    c.circle.cx = roi.x + s * circles_[i][0] + 0.5 * (s - 1);
    c.circle.cy = roi.y + s * circles_[i][1] + 0.5 * (s - 1);
    c.circle.r = s * circles_[i][2];
    if (c.circle.r < options_.min_radius_px || c.circle.r > options_.max_radius_px) continue;
    out->push_back(c);
  }
}

}  // namespace sphere
