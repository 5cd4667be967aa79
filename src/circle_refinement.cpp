#include "sphere/circle_refinement.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include <Eigen/Dense>

#include "sphere/internal/detector_checks.hpp"

namespace sphere {

using internal::ThrowOption;

const char* ToString(EdgeLocator locator) {
  switch (locator) {
    case EdgeLocator::kGradientPeak:
      return "gradient_peak";
    case EdgeLocator::kShadedProfile:
      return "shaded_profile";
  }
  return "shaded_profile";
}

std::optional<EdgeLocator> EdgeLocatorFromString(std::string_view text) {
  if (text == "gradient_peak") return EdgeLocator::kGradientPeak;
  if (text == "shaded_profile") return EdgeLocator::kShadedProfile;
  return std::nullopt;
}

void CircleRefiner::Options::Validate() const {
  const std::string p = "CircleRefiner::Options.";
  auto f = [&](const char* n) { return p + n; };
  if (radial_samples < 8 || radial_samples > 720) {
    ThrowOption(f("radial_samples").c_str(), radial_samples, "must be in 8..720");
  }
  if (!(search_band > 0 && search_band <= 1)) {
    ThrowOption(f("search_band").c_str(), search_band, "must be in (0, 1]");
  }
  if (!(sample_step_px >= 0.1 && sample_step_px <= 2)) {
    ThrowOption(f("sample_step_px").c_str(), sample_step_px, "must be in 0.1..2");
  }
  if (!(profile_half_width_px >= 2 && profile_half_width_px <= 20)) {
    ThrowOption(f("profile_half_width_px").c_str(), profile_half_width_px, "must be in 2..20");
  }
  if (!(psf_sigma_px >= 0 && psf_sigma_px <= 5)) {
    ThrowOption(f("psf_sigma_px").c_str(), psf_sigma_px, "must be in 0..5");
  }
  if (!(max_edge_sigma_px > 0 && max_edge_sigma_px <= 10)) {
    ThrowOption(f("max_edge_sigma_px").c_str(), max_edge_sigma_px, "must be in (0, 10]");
  }
  if (!(min_edge_contrast >= 0)) {
    ThrowOption(f("min_edge_contrast").c_str(), min_edge_contrast, "must be >= 0");
  }
  if (passes < 2 || passes > 6) ThrowOption(f("passes").c_str(), passes, "must be in 2..6");
  if (max_iterations < 1 || max_iterations > 100) {
    ThrowOption(f("max_iterations").c_str(), max_iterations, "must be in 1..100");
  }
  if (!(min_inlier_px > 0)) {
    ThrowOption(f("min_inlier_px").c_str(), min_inlier_px, "must be > 0");
  }
  if (!(min_edge_support >= 0 && min_edge_support <= 1)) {
    ThrowOption(f("min_edge_support").c_str(), min_edge_support, "must be in 0..1");
  }
}

CircleRefiner::CircleRefiner(const Options& options) : options_(options) {
  options_.Validate();
  rays_.resize(static_cast<std::size_t>(options_.radial_samples));
  scratch_.reserve(rays_.size() * kMaxEdges);
  profile_.reserve(256);
}

namespace {
// Bilinear sample of an 8-bit gray image; false outside [0, cols-1] x [0, rows-1].
inline bool Sample(const cv::Mat& gray, double x, double y, double* value) {
  if (!(x >= 0 && y >= 0 && x <= gray.cols - 1 && y <= gray.rows - 1)) return false;
  const int x0 = std::min(static_cast<int>(x), gray.cols - 2 < 0 ? 0 : gray.cols - 2);
  const int y0 = std::min(static_cast<int>(y), gray.rows - 2 < 0 ? 0 : gray.rows - 2);
  const double fx = x - x0, fy = y - y0;
  const std::uint8_t* r0 = gray.ptr<std::uint8_t>(y0);
  const std::uint8_t* r1 = gray.rows > 1 ? gray.ptr<std::uint8_t>(y0 + 1) : r0;
  const int x1 = gray.cols > 1 ? x0 + 1 : x0;
  const double top = r0[x0] + fx * (r0[x1] - r0[x0]);
  const double bottom = r1[x0] + fx * (r1[x1] - r1[x0]);
  *value = top + fy * (bottom - top);
  return true;
}

// Least-squares line v = a + b t over samples k in [k0, k1] of `profile` (t_k = t0 + k step).
bool FitLine(const std::vector<double>& profile, int k0, int k1, double t0, double step, double* a,
             double* b) {
  if (k1 - k0 + 1 < 3) return false;
  double s = 0, st = 0, stt = 0, sv = 0, stv = 0;
  for (int k = k0; k <= k1; ++k) {
    const double t = t0 + k * step;
    const double v = profile[static_cast<std::size_t>(k)];
    s += 1;
    st += t;
    stt += t * t;
    sv += v;
    stv += t * v;
  }
  const double det = s * stt - st * st;
  if (std::abs(det) < 1e-12) return false;
  *b = (s * stv - st * sv) / det;
  *a = (sv - *b * st) / s;
  return true;
}
}  // namespace

bool CircleRefiner::SampleRay(const cv::Mat& gray, double cx, double cy, double dx, double dy,
                              double rho0, double rho1) {
  profile_.clear();
  const double step = options_.sample_step_px;
  for (double rho = rho0; rho <= rho1 + 1e-9; rho += step) {
    double v = 0;
    if (!Sample(gray, cx + rho * dx, cy + rho * dy, &v)) break;
    profile_.push_back(v);
  }
  return profile_.size() >= 7;
}

void CircleRefiner::GradientPeaks(double cx, double cy, double dx, double dy, double rho0,
                                  int max_edges, Ray* ray) const {
  ray->count = 0;
  ray->active = -1;
  // Derivative over +-1 px (two samples at the default step): noise of a 1-sample difference
  // would dominate on H.264 frames.
  const double step = options_.sample_step_px;
  const int half = std::max(1, static_cast<int>(std::lround(1.0 / step)));
  const int n = static_cast<int>(profile_.size());
  auto deriv = [&](int k) {
    return (profile_[static_cast<std::size_t>(k + half)] -
            profile_[static_cast<std::size_t>(k - half)]) /
           (2.0 * half * step);
  };
  // A blurred step of height C has a peak slope C / (sigma sqrt(2 pi)).
  const double slope_to_step = std::sqrt(2.0 * CV_PI) * std::max(0.5, options_.psf_sigma_px);
  const double min_slope = options_.min_edge_contrast / slope_to_step;
  double strongest = 0;
  for (int k = half + 1; k < n - half - 1; ++k) {
    const double d = deriv(k), a = std::abs(deriv(k - 1)), c = std::abs(deriv(k + 1));
    const double b = std::abs(d);
    if (b < min_slope || b < a || b < c || b < 0.3 * strongest) continue;
    // Sharpness: the step across the peak against its slope. A ramp much wider than the blur
    // (the shading's terminator, a soft shadow) is not a rim.
    const int gap = 2 * half;
    if (k - gap - half >= 0 && k + gap + half < n) {
      double inner = 0, outer = 0;
      for (int j = 0; j <= half; ++j) {
        inner += profile_[static_cast<std::size_t>(k - gap - j)];
        outer += profile_[static_cast<std::size_t>(k + gap + j)];
      }
      const double step_height = std::abs(outer - inner) / (half + 1);
      if (step_height / (b * std::sqrt(2.0 * CV_PI)) > 1.25 * options_.max_edge_sigma_px) {
        continue;
      }
    }
    double offset = 0;
    const double denom = a - 2 * b + c;
    if (denom < 0) offset = std::clamp(0.5 * (a - c) / denom, -0.5, 0.5);
    const double rho = rho0 + (k + offset) * step;
    EdgePoint e{cx + rho * dx, cy + rho * dy, 1.0, -d * slope_to_step};
    strongest = std::max(strongest, b);
    // Insert by strength, keeping at most max_edges.
    int pos = ray->count;
    while (pos > 0 && std::abs(ray->edges[pos - 1].contrast) < std::abs(e.contrast)) --pos;
    if (pos >= max_edges) continue;
    for (int j = std::min(ray->count, max_edges - 1); j > pos; --j)
      ray->edges[j] = ray->edges[j - 1];
    ray->edges[pos] = e;
    ray->count = std::min(ray->count + 1, max_edges);
  }
  // Drop hypotheses far weaker than the best (they were kept before the best was seen).
  while (ray->count > 1 &&
         std::abs(ray->edges[ray->count - 1].contrast) < 0.3 * std::abs(ray->edges[0].contrast)) {
    --ray->count;
  }
}

bool CircleRefiner::ShadedProfileEdge(const cv::Mat& gray, double cx, double cy, double dx,
                                      double dy, double rho_guess, double* rho, double* contrast) {
  const double step = options_.sample_step_px;
  const double sigma = std::max(0.4, options_.psf_sigma_px);
  // Samples nearer the edge than `gap` belong to the blurred transition, not to a side.
  const double gap = std::max(1.5, 2.0 * sigma);
  const double half_width =
      std::min(std::max({options_.profile_half_width_px, 0.15 * rho_guess, gap + 2.0}),
               std::max(gap + 2.0, 8.0));
  if (rho_guess - half_width < 0.5) return false;
  const double cross_half = std::max(1.0, 1.25 * sigma);
  double r = rho_guess;
  double c = 0;
  for (int iteration = 0; iteration < 3; ++iteration) {
    const double t0 = -half_width;
    if (!SampleRay(gray, cx, cy, dx, dy, r + t0, r + half_width)) return false;
    const int n = static_cast<int>(profile_.size());
    const int last_inside = static_cast<int>(std::floor((-gap - t0) / step + 1e-9));
    const int first_outside = static_cast<int>(std::ceil((gap - t0) / step - 1e-9));
    if (first_outside + 2 >= n) return false;
    double a_in = 0, b_in = 0, a_out = 0, b_out = 0;
    if (!FitLine(profile_, 0, last_inside, t0, step, &a_in, &b_in) ||
        !FitLine(profile_, first_outside, n - 1, t0, step, &a_out, &b_out)) {
      return false;
    }
    c = a_in - a_out;
    if (std::abs(c) < std::max(options_.min_edge_contrast, 1e-6)) return false;
    // Residual after removing the two sides' mean; its zero is the edge (symmetric PSF).
    double s = 0, st = 0, stt = 0, sg = 0, stg = 0;
    for (int k = 0; k < n; ++k) {
      const double t = t0 + k * step;
      if (std::abs(t) > cross_half + 1e-9) continue;
      const double mid = 0.5 * (a_in + a_out + (b_in + b_out) * t);
      const double g = profile_[static_cast<std::size_t>(k)] - mid;
      s += 1;
      st += t;
      stt += t * t;
      sg += g;
      stg += t * g;
    }
    const double det = s * stt - st * st;
    if (s < 3 || std::abs(det) < 1e-12) return false;
    const double beta = (s * stg - st * sg) / det;
    const double alpha = (sg - beta * st) / s;
    if (!(beta * c < 0)) return false;  // the profile must fall from inside to outside level
    // A rim is as sharp as the blur; the terminator of the shading or a soft shadow is a far
    // wider ramp that a sloped-step model would otherwise happily call an edge.
    const double width_px = std::abs(c) / (std::abs(beta) * std::sqrt(2.0 * CV_PI));
    if (std::getenv("DBGW")) std::printf("width %.2f c %.1f\n", width_px, c);
    if (width_px > options_.max_edge_sigma_px) return false;
    const double shift = std::clamp(-alpha / beta, -gap, gap);
    r += shift;
    if (std::abs(shift) < 0.02) break;
  }
  *rho = r;
  *contrast = c;
  return true;
}

namespace {
// Circle through three points; false when they are (nearly) collinear.
bool CircleThrough(double x1, double y1, double x2, double y2, double x3, double y3, Circle* c) {
  const double bx = x2 - x1, by = y2 - y1, cx = x3 - x1, cy = y3 - y1;
  const double d = 2.0 * (bx * cy - by * cx);
  if (std::abs(d) < 1e-9) return false;
  const double b2 = bx * bx + by * by, c2 = cx * cx + cy * cy;
  const double ux = (cy * b2 - by * c2) / d, uy = (bx * c2 - cx * b2) / d;
  *c = Circle{x1 + ux, y1 + uy, std::hypot(ux, uy)};
  return true;
}

bool Plausible(const Circle& c, const Circle& initial) {
  return c.r >= 0.4 * initial.r && c.r <= 2.0 * initial.r + 2.0 &&
         std::hypot(c.cx - initial.cx, c.cy - initial.cy) <= initial.r + 2.0;
}
}  // namespace

Circle CircleRefiner::ConsensusStart(const Circle& current, const Circle& initial,
                                     double tolerance_px) {
  // MSAC-style consensus (Torr and Zisserman 2000): the circle whose truncated quadratic cost
  // over all rays' edge hypotheses is lowest. Why: a shadow or an occluder beside the marker
  // can make edges on one side that a least-squares fit happily bends toward; the true rim is
  // the circle that many rays agree on to a fraction of a pixel.
  auto cost = [&](const Circle& c) {
    double total = 0;
    for (const Ray& ray : rays_) {
      double best = 1.0;
      for (int j = 0; j < ray.count; ++j) {
        const double res =
            (std::hypot(ray.edges[j].x - c.cx, ray.edges[j].y - c.cy) - c.r) / tolerance_px;
        best = std::min(best, res * res);
      }
      total += best;
    }
    return total;
  };
  Circle best = current;
  double best_cost = cost(current);
  const int n = static_cast<int>(rays_.size());
  // Deterministic triplets spread over the circle (a fixed LCG, so results are repeatable).
  std::uint32_t state = 12345u;
  auto next = [&]() {
    state = state * 1664525u + 1013904223u;
    return static_cast<int>((state >> 8) % static_cast<std::uint32_t>(n));
  };
  constexpr int kTriplets = 32;
  for (int t = 0; t < kTriplets; ++t) {
    const int i = next();
    const int j = (i + n / 6 + next() % std::max(1, n / 3)) % n;
    const int k = (j + n / 6 + next() % std::max(1, n / 3)) % n;
    const Ray &a = rays_[static_cast<std::size_t>(i)], &b = rays_[static_cast<std::size_t>(j)],
              &c = rays_[static_cast<std::size_t>(k)];
    if (a.count == 0 || b.count == 0 || c.count == 0) continue;
    const int ea = next() % a.count, eb = next() % b.count, ec = next() % c.count;
    Circle h;
    if (!CircleThrough(a.edges[ea].x, a.edges[ea].y, b.edges[eb].x, b.edges[eb].y, c.edges[ec].x,
                       c.edges[ec].y, &h) ||
        !Plausible(h, initial)) {
      continue;
    }
    const double hc = cost(h);
    if (hc < best_cost) {
      best_cost = hc;
      best = h;
    }
  }
  return best;
}

bool CircleRefiner::FitCircle(const Circle& initial, Circle* circle, double* rms, bool* converged) {
  Circle c = *circle;
  auto select = [&](const Circle& cc) {
    // Each ray uses its hypothesis nearest the circle (ICP-like association).
    for (Ray& ray : rays_) {
      ray.active = -1;
      double best = 1e300;
      for (int j = 0; j < ray.count; ++j) {
        const double res =
            std::abs(std::hypot(ray.edges[j].x - cc.cx, ray.edges[j].y - cc.cy) - cc.r);
        if (res < best) {
          best = res;
          ray.active = j;
        }
      }
    }
  };
  auto residual = [&](const Ray& ray, const Circle& cc) {
    const EdgePoint& p = ray.edges[ray.active];
    return std::hypot(p.x - cc.cx, p.y - cc.cy) - cc.r;
  };
  auto median_abs_residual = [&](const Circle& cc) {
    scratch_.clear();
    for (const Ray& ray : rays_) {
      if (ray.active >= 0) scratch_.push_back(std::abs(residual(ray, cc)));
    }
    if (scratch_.empty()) return 1e300;
    auto mid = scratch_.begin() + static_cast<std::ptrdiff_t>(scratch_.size() / 2);
    std::nth_element(scratch_.begin(), mid, scratch_.end());
    return *mid;
  };
  // Geometric fit, Tukey biweight by IRLS (Gauss-Newton steps on d_i = |p_i - c| - r).
  constexpr double kTukeyC = 4.685;
  constexpr double kMadToSigma = 1.4826;
  const double scale_floor = options_.min_inlier_px / 2.5;
  *converged = false;
  double scale = 0;
  for (int it = 0; it < options_.max_iterations; ++it) {
    select(c);
    scale = std::max(kMadToSigma * median_abs_residual(c), scale_floor);
    const double cutoff = kTukeyC * scale;
    Eigen::Matrix3d jtj = Eigen::Matrix3d::Zero();
    Eigen::Vector3d jtr = Eigen::Vector3d::Zero();
    int used = 0;
    for (const Ray& ray : rays_) {
      if (ray.active < 0) continue;
      const EdgePoint& p = ray.edges[ray.active];
      const double ex = p.x - c.cx, ey = p.y - c.cy;
      const double d = std::hypot(ex, ey);
      if (d < 1e-9) continue;
      const double res = d - c.r;
      if (std::abs(res) >= cutoff) continue;
      const double u = res / cutoff;
      const double w = p.weight * (1 - u * u) * (1 - u * u);
      const Eigen::Vector3d j(-ex / d, -ey / d, -1.0);
      jtj.noalias() += w * j * j.transpose();
      jtr.noalias() += w * res * j;
      ++used;
    }
    if (used < 5) return false;
    const Eigen::Vector3d delta = jtj.ldlt().solve(-jtr);
    if (!delta.allFinite()) return false;
    c.cx += delta(0);
    c.cy += delta(1);
    c.r += delta(2);
    if (!Plausible(c, initial)) return false;
    if (delta.norm() < 1e-4) {
      *converged = true;
      break;
    }
  }
  select(c);
  // Inliers and their RMS residual.
  const double inlier = std::max(2.5 * scale, options_.min_inlier_px);
  double sum_w = 0, sum_wr2 = 0;
  for (const Ray& ray : rays_) {
    if (ray.active < 0) continue;
    const double res = residual(ray, c);
    if (std::abs(res) > inlier) continue;
    const double w = ray.edges[ray.active].weight;
    sum_w += w;
    sum_wr2 += w * res * res;
  }
  *rms = sum_w > 0 ? std::sqrt(sum_wr2 / sum_w) : 0.0;
  inlier_px_ = inlier;
  *circle = c;
  return true;
}

bool CircleRefiner::Refine(const cv::Mat& gray, const Circle& initial, RefinedCircle* out) {
  *out = RefinedCircle{};
  out->circle = initial;
  if (gray.empty() || gray.type() != CV_8UC1 || !(initial.r > 0)) return false;
  const int n = options_.radial_samples;
  Circle c = initial;
  bool converged = false;
  double rms = 0;
  for (int pass = 0; pass < options_.passes; ++pass) {
    const bool last = pass == options_.passes - 1;
    const bool model = last && options_.edge_locator == EdgeLocator::kShadedProfile;
    double band_lo = 0, band_hi = 0;
    if (pass == 0) {
      band_lo = c.r * (1 - options_.search_band);
      band_hi = c.r * (1 + options_.search_band);
    } else {
      const double half = last ? std::max(2.5, 0.15 * c.r) : std::max(2.0, 0.25 * c.r);
      band_lo = c.r - half;
      band_hi = c.r + half;
    }
    band_lo = std::max(band_lo, 1.0);
    int with_edges = 0;
    for (int i = 0; i < n; ++i) {
      const double angle = 2.0 * CV_PI * (i + 0.5) / n;
      const double dx = std::cos(angle), dy = std::sin(angle);
      Ray& ray = rays_[static_cast<std::size_t>(i)];
      ray.count = 0;
      ray.active = -1;
      if (model) {
        double rho = 0, contrast = 0;
        if (!ShadedProfileEdge(gray, c.cx, c.cy, dx, dy, c.r, &rho, &contrast)) continue;
        // Inverse-variance weighting of the edge location (its variance ~ 1 / contrast^2),
        // capped so that a few very strong rays cannot outvote the rest.
        const double ref = std::max(24.0, 4.0 * options_.min_edge_contrast);
        const double w = std::min(1.0, (contrast / ref) * (contrast / ref));
        ray.edges[0] = EdgePoint{c.cx + rho * dx, c.cy + rho * dy, w, contrast};
        ray.count = 1;
      } else if (SampleRay(gray, c.cx, c.cy, dx, dy, band_lo, band_hi)) {
        GradientPeaks(c.cx, c.cy, dx, dy, band_lo, last ? 1 : kMaxEdges, &ray);
      }
      with_edges += ray.count > 0;
    }
    if (with_edges < 5) return false;
    Circle fitted = c;
    if (pass < 2) {
      const double tolerance = pass == 0 ? std::max(1.0, 0.06 * c.r) : std::max(0.6, 0.03 * c.r);
      fitted = ConsensusStart(c, initial, tolerance);
    }
    if (!FitCircle(initial, &fitted, &rms, &converged)) return false;
    c = fitted;
  }
  // The 50 % contour (and gradient ridge) of a blurred disc lies sigma^2 / (2 r) inside it.
  const double sigma = options_.psf_sigma_px;
  c.r += sigma * sigma / (2.0 * c.r);
  int support = 0;
  double contrast_sum = 0;
  for (const Ray& ray : rays_) {
    if (ray.active < 0) continue;
    const EdgePoint& p = ray.edges[ray.active];
    if (std::abs(std::hypot(p.x - c.cx, p.y - c.cy) - c.r) > inlier_px_ + 0.1) continue;
    ++support;
    contrast_sum += std::abs(p.contrast);
  }
  out->circle = c;
  out->fit_residual_px = rms;
  out->edge_support = static_cast<double>(support) / n;
  out->mean_contrast = support > 0 ? contrast_sum / support : 0.0;
  out->converged = converged;
  return support >= 5 && out->edge_support >= options_.min_edge_support;
}

void CircleRefiner::LastEdgePoints(std::vector<cv::Point2d>* points) const {
  points->clear();
  for (const Ray& ray : rays_) {
    if (ray.active >= 0) points->emplace_back(ray.edges[ray.active].x, ray.edges[ray.active].y);
  }
}

}  // namespace sphere
