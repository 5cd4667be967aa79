#include "sphere/circle_refinement.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <utility>

#include <Eigen/Dense>

#include "sphere/internal/detector_checks.hpp"
#include "sphere/internal/segment_sampler.hpp"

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
  if (!(max_normal_angle_deg >= 5 && max_normal_angle_deg <= 90)) {
    ThrowOption(f("max_normal_angle_deg").c_str(), max_normal_angle_deg, "must be in 5..90");
  }
}

CircleRefiner::CircleRefiner(const Options& options) : options_(options) {
  options_.Validate();
  min_normal_cos_ = std::cos(options_.max_normal_angle_deg * CV_PI / 180.0);
  rays_.resize(static_cast<std::size_t>(options_.radial_samples));
  for (int i = 0; i < options_.radial_samples; ++i) {
    const double angle = 2.0 * CV_PI * (i + 0.5) / options_.radial_samples;
    directions_.emplace_back(std::cos(angle), std::sin(angle));
  }
  scratch_.reserve(rays_.size() * kMaxEdges);
  eligible_.reserve(rays_.size());
  sectors_.assign(rays_.size(), 1.0);
  widths_.reserve(rays_.size());
  // Now, not in the first frame's budget; only when used: ~3 M exp() calls, ~30 ms of every
  // process start otherwise.
  if (options_.limb_model) BuildLimbTables();
  profile_.reserve(256);
  derivative_.reserve(256);
  crossing_t_.reserve(256);
  // The shading model's buffers: at most 6 samples per ray, and a profile's fine cells.
  shade_samples_.reserve(rays_.size() * 6);
  model_cells_.reserve(512);
  model_blurred_.reserve(512);
  blur_kernel_.reserve(64);
}

namespace {
// px, half-width the first pass searches at least around the rim a confident prior predicts
// (Refine): about 2.5 sigma of the smallest prior the engine hands over (0.5 px on the centre,
// 8 % of a 5 px radius). Measured on the engine's guard: 1.0 cost occlusion (seed 11) P@1
// 0.98 -> 0.91; 2.0 moved approach's r 7 px frames from 0.36 to 0.51 px (median error).
constexpr double kMinPriorSearchPx = 1.5;
// std::hypot guards against overflow at a large cost; pixel distances cannot overflow.
inline double Dist(double dx, double dy) { return std::sqrt(dx * dx + dy * dy); }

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

// Least-squares line v = a + b t over samples k in [k0, k1] of `profile` at positions
// `t[k]`; `positions` holds the sums of 1, t and t^2 over those k (CrossingGeometryFor).
template <typename Sums>
bool FitLine(const std::vector<double>& profile, int k0, int k1, const double* t_at,
             const Sums& positions, double* a, double* b) {
  if (k1 - k0 + 1 < 3) return false;
  double sv = 0, stv = 0;
  for (int k = k0; k <= k1; ++k) {
    const double t = t_at[k];
    const double v = profile[static_cast<std::size_t>(k)];
    sv += v;
    stv += t * v;
  }
  const double s = positions.s, st = positions.st, stt = positions.stt;
  const double det = s * stt - st * st;
  if (std::abs(det) < 1e-12) return false;
  *b = (s * stv - st * sv) / det;
  *a = (sv - *b * st) / s;
  return true;
}
}  // namespace

bool CircleRefiner::SampleRay(const cv::Mat& gray, double cx, double cy, double dx, double dy,
                              double rho0, double rho1) {
  const double step = ray_step_px_;
  const int count = static_cast<int>(std::floor((rho1 - rho0) / step + 1e-9)) + 1;
  if (count <= 0) {
    profile_.clear();
    return false;
  }
  const double x0 = cx + rho0 * dx, y0 = cy + rho0 * dy;
  const double x1 = cx + (rho0 + (count - 1) * step) * dx;
  const double y1 = cy + (rho0 + (count - 1) * step) * dy;
  const bool inside = std::min(x0, x1) >= 0 && std::min(y0, y1) >= 0 &&
                      std::max(x0, x1) < gray.cols - 1 && std::max(y0, y1) < gray.rows - 1;
  if (!inside) {
    // Near the border: stop at the first sample outside.
    profile_.clear();
    for (int k = 0; k < count; ++k) {
      double v = 0;
      const double rho = rho0 + k * step;
      if (!Sample(gray, cx + rho * dx, cy + rho * dy, &v)) break;
      profile_.push_back(v);
    }
    return profile_.size() >= 7;
  }
  // Whole segment inside: bilinear interpolation without bounds checks.
  // Every sample is written below; resizing from the last ray's length (not from empty) spares
  // zero-filling them first (~1 % of a tracked frame's instructions).
  profile_.resize(static_cast<std::size_t>(count));
  internal::SampleSegmentInside(gray.ptr<std::uint8_t>(0), gray.step[0], gray.cols, gray.rows, x0,
                                y0, step * dx, step * dy, count, profile_.data());
  return profile_.size() >= 7;
}

void CircleRefiner::GradientPeaks(double cx, double cy, double dx, double dy, double rho0,
                                  int max_edges, Ray* ray) {
  ray->count = 0;
  ray->active = -1;
  // Derivative over +-1 px (two samples at the default step): noise of a 1-sample difference
  // would dominate on H.264 frames.
  const double step = ray_step_px_;
  const int half = derivative_half_;
  const int n = static_cast<int>(profile_.size());
  // Each sample's derivative is needed by three peak tests: computed once.
  derivative_.resize(profile_.size());
  for (int k = half; k + half < n; ++k) {
    derivative_[static_cast<std::size_t>(k)] = (profile_[static_cast<std::size_t>(k + half)] -
                                                profile_[static_cast<std::size_t>(k - half)]) /
                                               (2.0 * half * step);
  }
  auto deriv = [&](int k) { return derivative_[static_cast<std::size_t>(k)]; };
  // A blurred step of height C has a peak slope C / (sigma sqrt(2 pi)).
  const double slope_to_step = std::sqrt(2.0 * CV_PI) * std::max(0.5, options_.psf_sigma_px);
  const double min_slope = min_contrast_ / slope_to_step;
  double strongest = 0;
  for (int k = half + 1; k < n - half - 1; ++k) {
    const double d = deriv(k), a = std::abs(deriv(k - 1)), c = std::abs(deriv(k + 1));
    const double b = std::abs(d);
    if (b < min_slope || b < a || b < c || b < 0.3 * strongest) continue;
    // Sharpness: the step across the peak against its slope. A ramp much wider than the blur
    // (the shading's terminator, a soft shadow) is not a rim.
    const int gap = 2 * half;
    double inner = 0, outer = 0;
    const bool has_levels = k - gap - half >= 0 && k + gap + half < n;
    if (has_levels) {
      for (int j = 0; j <= half; ++j) {
        inner += profile_[static_cast<std::size_t>(k - gap - j)];
        outer += profile_[static_cast<std::size_t>(k + gap + j)];
      }
      inner /= half + 1;
      outer /= half + 1;
      const double step_height = std::abs(outer - inner);
      if (step_height / (b * std::sqrt(2.0 * CV_PI)) > 1.25 * options_.max_edge_sigma_px) {
        continue;
      }
    }
    double offset = 0;
    const double denom = a - 2 * b + c;
    if (denom < 0) offset = std::clamp(0.5 * (a - c) / denom, -0.5, 0.5);
    const double rho = rho0 + (k + offset) * step;
    EdgePoint e{cx + rho * dx, cy + rho * dy, 1.0, -d * slope_to_step};
    e.inside_level = inner;
    e.outside_level = outer;
    e.has_levels = has_levels;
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
                                      double dy, double rho_guess, double* rho, double* contrast,
                                      double* width_out, double* outside_level,
                                      double* outside_slope) {
  return LocateCrossing(
      [&](double rho0, double rho1) { return SampleRay(gray, cx, cy, dx, dy, rho0, rho1); },
      rho_guess, rho, contrast, width_out, outside_level, outside_slope);
}

namespace {
// Half-length of LocateCrossing's profile and the gap it leaves around the crossing, px.
struct ProfileWindow {
  double gap = 0, half_width = 0;
};
ProfileWindow CrossingWindow(double psf_sigma_px, double profile_half_width_px, double rho_guess) {
  const double sigma = std::max(0.4, psf_sigma_px);
  ProfileWindow w;
  // Samples nearer the edge than `gap` belong to the blurred transition, not to a side.
  w.gap = std::max(1.5, 2.0 * sigma);
  w.half_width = std::min(std::max({profile_half_width_px, 0.15 * rho_guess, w.gap + 2.0}),
                          std::max(w.gap + 2.0, 8.0));
  return w;
}
}  // namespace

const CircleRefiner::CrossingGeometry& CircleRefiner::CrossingGeometryFor(double t0, double step,
                                                                          double cross_half, int n,
                                                                          int last_inside,
                                                                          int first_outside) {
  CrossingGeometry& g = crossing_geometry_;
  if (g.t0 == t0 && g.step == step && g.cross_half == cross_half && g.n == n &&
      g.last_inside == last_inside && g.first_outside == first_outside) {
    return g;
  }
  g = CrossingGeometry{};
  g.t0 = t0;
  g.step = step;
  g.cross_half = cross_half;
  g.n = n;
  g.last_inside = last_inside;
  g.first_outside = first_outside;
  // The positions themselves, by the expression the loops over samples evaluated per sample.
  crossing_t_.resize(static_cast<std::size_t>(std::max(0, n)));
  for (int k = 0; k < n; ++k) crossing_t_[static_cast<std::size_t>(k)] = t0 + k * step;
  // Each sum accumulates in the order of k, as when it was summed beside the samples' sums,
  // so the fits are bit-identical to that.
  auto add = [&](PositionSums* sums, int k) {
    const double t = t0 + k * step;
    sums->s += 1;
    sums->st += t;
    sums->stt += t * t;
  };
  for (int k = 0; k <= last_inside; ++k) add(&g.inside, k);
  for (int k = first_outside; k <= n - 1; ++k) add(&g.outside, k);
  // t grows with k, so the samples within cross_half of the crossing are one run.
  g.crossing_first = n;
  for (int k = 0; k < n; ++k) {
    const double t = t0 + k * step;
    if (std::abs(t) > cross_half + 1e-9) continue;
    g.crossing_first = std::min(g.crossing_first, k);
    g.crossing_last = k;
    add(&g.crossing, k);
  }
  return g;
}

template <typename Fill>
bool CircleRefiner::LocateCrossing(Fill&& fill, double rho_guess, double* rho, double* contrast,
                                   double* width_out, double* outside_level,
                                   double* outside_slope) {
  const double step = options_.sample_step_px;
  const double sigma = std::max(0.4, options_.psf_sigma_px);
  const ProfileWindow window =
      CrossingWindow(options_.psf_sigma_px, options_.profile_half_width_px, rho_guess);
  const double gap = window.gap;
  const double half_width = window.half_width;
  if (rho_guess - half_width < 0.5) return false;
  const double cross_half = std::max(1.0, 1.25 * sigma);
  double r = rho_guess;
  double c = 0;
  // The profile's positions relative to the crossing are the same at every iteration.
  const double t0 = -half_width;
  const int last_inside = static_cast<int>(std::floor((-gap - t0) / step + 1e-9));
  const int first_outside = static_cast<int>(std::ceil((gap - t0) / step - 1e-9));
  for (int iteration = 0; iteration < 3; ++iteration) {
    if (!fill(r + t0, r + half_width)) return false;
    const int n = static_cast<int>(profile_.size());
    if (first_outside + 2 >= n) return false;
    const CrossingGeometry& geometry =
        CrossingGeometryFor(t0, step, cross_half, n, last_inside, first_outside);
    const double* t_at = crossing_t_.data();
    double a_in = 0, b_in = 0, a_out = 0, b_out = 0;
    if (!FitLine(profile_, 0, last_inside, t_at, geometry.inside, &a_in, &b_in) ||
        !FitLine(profile_, first_outside, n - 1, t_at, geometry.outside, &a_out, &b_out)) {
      return false;
    }
    c = a_in - a_out;
    if (std::abs(c) < std::max(min_contrast_, 1e-6)) return false;
    // Residual after removing the two sides' mean; its zero is the edge (symmetric PSF).
    double sg = 0, stg = 0;
    for (int k = geometry.crossing_first; k <= geometry.crossing_last; ++k) {
      const double t = t_at[k];
      const double mid = 0.5 * (a_in + a_out + (b_in + b_out) * t);
      const double g = profile_[static_cast<std::size_t>(k)] - mid;
      sg += g;
      stg += t * g;
    }
    const double s = geometry.crossing.s, st = geometry.crossing.st, stt = geometry.crossing.stt;
    const double det = s * stt - st * st;
    if (s < 3 || std::abs(det) < 1e-12) return false;
    const double beta = (s * stg - st * sg) / det;
    const double alpha = (sg - beta * st) / s;
    if (!(beta * c < 0)) return false;  // the profile must fall from inside to outside level
    // A rim is as sharp as the blur; the terminator of the shading or a soft shadow is a far
    // wider ramp that a sloped-step model would otherwise happily call an edge.
    const double width_px = std::abs(c) / (std::abs(beta) * std::sqrt(2.0 * CV_PI));
    if (width_px > options_.max_edge_sigma_px) return false;
    *width_out = width_px;
    const double shift = std::clamp(-alpha / beta, -gap, gap);
    r += shift;
    *outside_level = a_out + b_out * shift;
    *outside_slope = b_out;
    if (std::abs(shift) < 0.02) break;
  }
  *rho = r;
  *contrast = c;
  return true;
}

double CircleRefiner::ShadingModel::Eval(double ux, double uy) const {
  const double uz = std::sqrt(std::max(0.0, 1.0 - ux * ux - uy * uy));
  double v = ambient + std::max(0.0, lx * ux + ly * uy + lz * uz);
  if (specular > 0) {
    const double e = sharpness * (hx * ux + hy * uy + hz * uz - 1.0);
    if (e > -30) v += specular * std::exp(e);
  }
  return v;
}

bool CircleRefiner::FitShading(const cv::Mat& gray, const Circle& c) {
  // The disc's own pixels, away from the blurred rim (the model is of the unblurred surface),
  // spread evenly over its area; only rays whose rim was seen (an occluder's pixels are not
  // the sphere's). Saturated pixels tell nothing of the highlight's height.
  constexpr double kSaturatedLevel = 250;
  const double margin = std::max(1.0, 2.5 * last_sigma_px_);
  const double rho_max = c.r - margin;
  if (rho_max < 2.0) return false;
  const int per_ray = std::clamp(static_cast<int>(std::lround(rho_max / 1.5)), 3, 6);
  shade_samples_.clear();
  int rays_used = 0;
  double contrast_sum = 0;
  for (std::size_t i = 0; i < rays_.size(); ++i) {
    const Ray& ray = rays_[i];
    if (ray.active < 0 || std::abs(ray.active_dist - c.r) > inlier_px_) continue;
    ++rays_used;
    contrast_sum += std::abs(ray.edges[ray.active].contrast);
    const cv::Point2d& d = directions_[i];
    for (int j = 0; j < per_ray; ++j) {
      const double rho = rho_max * std::sqrt((j + 0.5) / per_ray);
      double v = 0;
      if (!Sample(gray, c.cx + rho * d.x, c.cy + rho * d.y, &v) || v >= kSaturatedLevel) continue;
      ShadeSample sample;
      sample.ux = rho / c.r * d.x;
      sample.uy = rho / c.r * d.y;
      sample.uz = std::sqrt(std::max(0.0, 1.0 - (rho / c.r) * (rho / c.r)));
      sample.value = v;
      shade_samples_.push_back(sample);
    }
  }
  const int n = static_cast<int>(shade_samples_.size());
  // The whole rim: on a partly hidden disc the interior holds the occluder as well, and
  // the fit would model it as shading.
  constexpr double kMinRimShare = 0.5;
  if (rays_used < kMinRimShare * static_cast<double>(rays_.size()) || n < 40) return false;
  const double rim_contrast = contrast_sum / rays_used;
  constexpr double kTukeyC = 4.685;
  constexpr double kMadToSigma = 1.4826;
  constexpr double kMinScale = 1.0;  // gray levels: quantisation and noise floor
  double scale = 0;
  auto robust_scale = [&](auto&& model) {
    scratch_.clear();
    for (const ShadeSample& s : shade_samples_) scratch_.push_back(std::abs(s.value - model(s)));
    auto mid = scratch_.begin() + static_cast<std::ptrdiff_t>(scratch_.size() / 2);
    std::nth_element(scratch_.begin(), mid, scratch_.end());
    return std::max(kMinScale, kMadToSigma * *mid);
  };
  auto tukey = [&](double res) {
    const double u = res / (kTukeyC * scale);
    return std::abs(u) < 1 ? (1 - u * u) * (1 - u * u) : 0.0;
  };
  // 1. Start. The brightest sample's normal is either the light's direction (a matte ball) or
  // the half vector (a glossy one: the light is the camera axis mirrored about it). For each
  // hypothesis and a few lobe widths (ambient, diffuse, specular) are linear; the one with the
  // lowest median residual starts the fit.
  std::size_t brightest = 0;
  for (std::size_t k = 1; k < shade_samples_.size(); ++k) {
    if (shade_samples_[k].value > shade_samples_[brightest].value) brightest = k;
  }
  const ShadeSample& top = shade_samples_[brightest];
  constexpr std::array<double, 4> kStartSharpness = {0.0, 8.0, 20.0, 50.0};  // 0: matte
  // Best start of each kind: [0] matte, [1] glossy.
  std::array<ShadingModel, 2> starts;
  std::array<double, 2> best_start = {std::numeric_limits<double>::infinity(),
                                      std::numeric_limits<double>::infinity()};
  for (const double sharpness : kStartSharpness) {
    ShadingModel trial;
    double l[3] = {top.ux, top.uy, top.uz};
    if (sharpness > 0) {
      l[0] = 2 * top.uz * top.ux;
      l[1] = 2 * top.uz * top.uy;
      l[2] = 2 * top.uz * top.uz - 1.0;
      trial.hx = top.ux;
      trial.hy = top.uy;
      trial.hz = top.uz;
    }
    trial.sharpness = sharpness;
    Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
    Eigen::Vector3d atb = Eigen::Vector3d::Zero();
    for (const ShadeSample& s : shade_samples_) {
      const double lambert = std::max(0.0, l[0] * s.ux + l[1] * s.uy + l[2] * s.uz);
      const double lobe =
          sharpness > 0
              ? std::exp(std::max(
                    -30.0, sharpness * (trial.hx * s.ux + trial.hy * s.uy + trial.hz * s.uz - 1.0)))
              : 0.0;
      const Eigen::Vector3d row(1.0, lambert, lobe);
      ata.noalias() += row * row.transpose();
      atb.noalias() += s.value * row;
    }
    ata.diagonal().array() += 1e-6;
    const Eigen::Vector3d x = ata.ldlt().solve(atb);
    if (!x.allFinite()) continue;
    trial.ambient = x(0);
    trial.lx = x(1) * l[0];
    trial.ly = x(1) * l[1];
    trial.lz = x(1) * l[2];
    trial.specular = sharpness > 0 ? std::max(0.0, x(2)) : 0.0;
    const double start_scale =
        robust_scale([&](const ShadeSample& s) { return trial.Eval(s.ux, s.uy); });
    const int kind = sharpness > 0 ? 1 : 0;
    if (start_scale < best_start[static_cast<std::size_t>(kind)]) {
      best_start[static_cast<std::size_t>(kind)] = start_scale;
      starts[static_cast<std::size_t>(kind)] = trial;
    }
  }
  // 2. The full model by Levenberg-Marquardt with the biweight: (ambient, light, specular,
  // log sharpness, half vector's x and y). The half vector is free, not tied to the light:
  // off the optical axis a perspective camera's view direction is not z, and a tied one
  // makes the light's step move the highlight (the steps then fail).
  auto cost_of = [&](const ShadingModel& mm) {
    double total = 0;
    for (const ShadeSample& s : shade_samples_) {
      const double res = (s.value - mm.Eval(s.ux, s.uy)) / (kTukeyC * scale);
      total += std::min(1.0, res * res);
    }
    return total;
  };
  constexpr int kMaxShadingIterations = 8;
  // The model must describe the disc: its residual small against the rim's step (noise and
  // the codec's blocks pass, texture, a pattern or an occluder inside the disc do not).
  constexpr double kMaxResidualShareOfContrast = 0.15;
  shading_count_ = 0;
  // A start that explains the disc far worse than the other kind does not win: not refined.
  constexpr double kMaxStartScaleRatio = 2.0;
  for (std::size_t kind = 0; kind < starts.size(); ++kind) {
    if (!(best_start[kind] < std::numeric_limits<double>::infinity())) continue;
    if (best_start[kind] > kMaxStartScaleRatio * best_start[1 - kind]) continue;
    ShadingModel m = starts[kind];
    const bool glossy = kind == 1 && m.specular > 0;
    const int params = glossy ? 8 : 4;
    scale = best_start[kind];
    auto eval = [&](const ShadeSample& s) { return m.Eval(s.ux, s.uy); };
    double lambda = 1e-3;
    double cost = 0;
    for (int it = 0; it < kMaxShadingIterations; ++it) {
      if (it < 3) {
        scale = robust_scale(eval);
        cost = cost_of(m);
      }
      Eigen::Matrix<double, 8, 8> jtj = Eigen::Matrix<double, 8, 8>::Zero();
      Eigen::Matrix<double, 8, 1> jtr = Eigen::Matrix<double, 8, 1>::Zero();
      for (const ShadeSample& s : shade_samples_) {
        const double lambert = m.lx * s.ux + m.ly * s.uy + m.lz * s.uz;
        const double q = m.hx * s.ux + m.hy * s.uy + m.hz * s.uz - 1.0;
        const double lobe = glossy ? std::exp(std::max(-30.0, m.sharpness * q)) : 0.0;
        const double res = s.value - (m.ambient + std::max(0.0, lambert) + m.specular * lobe);
        const double w = tukey(res);
        if (w <= 0) continue;
        const double lit = lambert > 0 ? 1.0 : 0.0;
        // d(n.h)/d(hx) with hz = sqrt(1 - hx^2 - hy^2).
        const double slope = m.specular * lobe * m.sharpness;
        const double hz = std::max(m.hz, 1e-3);
        Eigen::Matrix<double, 8, 1> j;
        j << 1.0, lit * s.ux, lit * s.uy, lit * s.uz, lobe, m.specular * lobe * q * m.sharpness,
            slope * (s.ux - s.uz * m.hx / hz), slope * (s.uy - s.uz * m.hy / hz);
        jtj.selfadjointView<Eigen::Lower>().rankUpdate(j, w);
        jtr.noalias() += w * res * j;
      }
      jtj.triangularView<Eigen::StrictlyUpper>() = jtj.transpose();
      for (int k = params; k < 8; ++k) {
        jtj.row(k).setZero();
        jtj.col(k).setZero();
        jtj(k, k) = 1;
        jtr(k) = 0;
      }
      bool improved = false;
      for (int attempt = 0; attempt < 4 && !improved; ++attempt) {
        Eigen::Matrix<double, 8, 8> damped = jtj;
        damped.diagonal() += lambda * jtj.diagonal() + Eigen::Matrix<double, 8, 1>::Constant(1e-9);
        const Eigen::Matrix<double, 8, 1> delta = damped.ldlt().solve(jtr);
        if (!delta.allFinite()) return false;
        ShadingModel trial = m;
        trial.ambient += delta(0);
        trial.lx += delta(1);
        trial.ly += delta(2);
        trial.lz += delta(3);
        if (glossy) {
          trial.specular = std::max(0.0, trial.specular + delta(4));
          trial.sharpness =
              std::clamp(trial.sharpness * std::exp(std::clamp(delta(5), -1.0, 1.0)), 1.0, 1000.0);
          trial.hx += delta(6);
          trial.hy += delta(7);
          const double h2 = trial.hx * trial.hx + trial.hy * trial.hy;
          if (h2 > 0.98) {
            trial.hx *= std::sqrt(0.98 / h2);
            trial.hy *= std::sqrt(0.98 / h2);
          }
          trial.hz = std::sqrt(1.0 - trial.hx * trial.hx - trial.hy * trial.hy);
        }
        const double trial_cost = cost_of(trial);
        if (trial_cost <= cost) {
          improved = true;
          m = trial;
          lambda = std::max(1e-6, 0.1 * lambda);
          if (cost - trial_cost < 1e-4 * cost) it = kMaxShadingIterations;  // converged
          cost = trial_cost;
        } else {
          lambda *= 10;
        }
      }
      if (!improved) break;
    }
    scale = robust_scale(eval);
    if (scale <= kMaxResidualShareOfContrast * rim_contrast) {
      shading_scales_[static_cast<std::size_t>(shading_count_)] = scale;
      shading_candidates_[static_cast<std::size_t>(shading_count_++)] = m;
    }
  }
  return shading_count_ > 0;
}

bool CircleRefiner::PredictedEdgeOffset(const cv::Point2d& origin, int i, const Circle& c,
                                        double rho_guess, double sigma_px, double* offset_px,
                                        double* width_px, const cv::Mat* gray, double* mismatch) {
  const Ray& ray = rays_[static_cast<std::size_t>(i)];
  const cv::Point2d& d = directions_[static_cast<std::size_t>(i)];
  const EdgePoint& e = ray.edges[0];
  const double rho_edge = (e.x - origin.x) * d.x + (e.y - origin.y) * d.y;
  // The rim of `c` on this ray.
  const double wx = origin.x - c.cx, wy = origin.y - c.cy;
  const double wd = wx * d.x + wy * d.y;
  const double disc = wd * wd - (wx * wx + wy * wy) + c.r * c.r;
  if (!(disc > 0)) return false;
  const double rim = -wd + std::sqrt(disc);
  // Fine cells with the rim on a cell boundary (the step is exact), blurred by the PSF's
  // integral over each cell.
  constexpr double kCellPx = 0.25;
  const double sigma = std::max(0.2, sigma_px);
  if (std::abs(sigma - blur_kernel_sigma_) > 1e-9) {
    const int half = static_cast<int>(std::ceil(2.5 * sigma / kCellPx));
    blur_kernel_.assign(static_cast<std::size_t>(2 * half + 1), 0.0);
    double sum = 0;
    for (int m = -half; m <= half; ++m) {
      const double a = (m - 0.5) * kCellPx / (sigma * std::sqrt(2.0));
      const double b = (m + 0.5) * kCellPx / (sigma * std::sqrt(2.0));
      const double w = 0.5 * (std::erf(b) - std::erf(a));
      blur_kernel_[static_cast<std::size_t>(m + half)] = w;
      sum += w;
    }
    for (double& w : blur_kernel_) w /= sum;
    blur_kernel_sigma_ = sigma;
  }
  const int half = static_cast<int>(blur_kernel_.size() / 2);
  const ProfileWindow window =
      CrossingWindow(options_.psf_sigma_px, options_.profile_half_width_px, rho_guess);
  // The locator's windows around its guess, and its moves on a model near the guess.
  const double reach = window.half_width + window.gap + 1.0;
  const int k_lo = static_cast<int>(std::floor((rho_guess - reach - rim) / kCellPx)) - half;
  const int k_hi = static_cast<int>(std::ceil((rho_guess + reach - rim) / kCellPx)) + half;
  const int cells = k_hi - k_lo + 1;
  if (cells < 2 * half + 2) return false;
  model_cells_.resize(static_cast<std::size_t>(cells));
  for (int k = k_lo; k <= k_hi; ++k) {
    const double s = rim + (k + 0.5) * kCellPx;
    double v = 0;
    if (k < 0) {
      const double ux = (origin.x + s * d.x - c.cx) / c.r;
      const double uy = (origin.y + s * d.y - c.cy) / c.r;
      v = shading_.Eval(ux, uy);
    } else {
      v = ray.outside_level + ray.outside_slope * (s - rho_edge);
    }
    model_cells_[static_cast<std::size_t>(k - k_lo)] = v;
  }
  // Blurred values at the centres of cells half..cells-1-half.
  const int blurred = cells - 2 * half;
  model_blurred_.resize(static_cast<std::size_t>(blurred));
  for (int j = 0; j < blurred; ++j) {
    double sum = 0;
    for (int m = 0; m <= 2 * half; ++m) {
      sum += blur_kernel_[static_cast<std::size_t>(m)] *
             model_cells_[static_cast<std::size_t>(j + 2 * half - m)];
    }
    model_blurred_[static_cast<std::size_t>(j)] = sum;
  }
  const double first_centre = rim + (k_lo + half + 0.5) * kCellPx;
  const double step = options_.sample_step_px;
  auto fill = [&](double rho0, double rho1) {
    const int count = static_cast<int>(std::floor((rho1 - rho0) / step + 1e-9)) + 1;
    profile_.resize(static_cast<std::size_t>(std::max(0, count)));
    for (int k = 0; k < count; ++k) {
      const double x = (rho0 + k * step - first_centre) / kCellPx;
      const int j = static_cast<int>(std::floor(x));
      if (j < 0 || j + 1 >= blurred) return false;
      const double f = x - j;
      profile_[static_cast<std::size_t>(k)] = model_blurred_[static_cast<std::size_t>(j)] +
                                              f * (model_blurred_[static_cast<std::size_t>(j + 1)] -
                                                   model_blurred_[static_cast<std::size_t>(j)]);
    }
    return count >= 7;
  };
  double rho = 0, contrast = 0, width = 0, level = 0, slope = 0;
  if (!LocateCrossing(fill, rho_guess, &rho, &contrast, &width, &level, &slope)) return false;
  *offset_px = rho - rim;
  *width_px = width;
  if (gray != nullptr) {
    // The image's blurred limb against the model's, the model moved onto the corrected edge:
    // the samples from just outside the rim to `gap` inside, where the shading's form beyond
    // the interior fit (the limb) decides the offset.
    const double shift = rho_edge - *offset_px - rim;
    double sum = 0;
    int count = 0;
    for (double t = -window.gap - 0.5; t <= 0.5 + 1e-9; t += step) {
      const double at = rho_edge - *offset_px + t;
      double observed = 0;
      if (!Sample(*gray, origin.x + at * d.x, origin.y + at * d.y, &observed)) continue;
      const double x = (at - shift - first_centre) / kCellPx;
      const int j = static_cast<int>(std::floor(x));
      if (j < 0 || j + 1 >= blurred) continue;
      const double f = x - j;
      const double predicted = model_blurred_[static_cast<std::size_t>(j)] +
                               f * (model_blurred_[static_cast<std::size_t>(j + 1)] -
                                    model_blurred_[static_cast<std::size_t>(j)]);
      sum += (observed - predicted) * (observed - predicted);
      ++count;
    }
    if (count < 3) return false;
    *mismatch = std::sqrt(sum / count);
  }
  return true;
}

namespace {
// Tables of the PSF-blurred basis of the limb model, as functions of s = (t - edge) / sigma:
//   ramp(s) = integral over v < 0 of v phi(s - v) dv       = s Phi(-s) - phi(s)
//   root(s) = integral over v < 0 of sqrt(-v) phi(s - v) dv (numerical)
// with phi, Phi the standard normal density and distribution. Built once.
struct LimbTables {
  static constexpr double kRange = 24.0;
  static constexpr double kStep = 0.01;
  static constexpr int kSize = static_cast<int>(2 * kRange / kStep) + 1;
  std::vector<double> cdf_inside, ramp, root;  // cdf_inside(s) = Phi(-s)
  LimbTables() : cdf_inside(kSize), ramp(kSize), root(kSize) {
    const double inv_sqrt_2pi = 1.0 / std::sqrt(2.0 * CV_PI);
    for (int i = 0; i < kSize; ++i) {
      const double s = -kRange + i * kStep;
      const double phi = inv_sqrt_2pi * std::exp(-0.5 * s * s);
      const double big_phi = 0.5 * std::erfc(s / std::sqrt(2.0));
      cdf_inside[static_cast<std::size_t>(i)] = big_phi;
      ramp[static_cast<std::size_t>(i)] = s * big_phi - phi;
      // sqrt(x) phi(s + x) over x >= 0, with x = y^2: 2 y^2 phi(s + y^2) dy.
      const double y_max = std::sqrt(std::max(0.0, -s) + 9.0);
      constexpr int kNodes = 600;
      const double h = y_max / kNodes;
      double sum = 0;
      for (int k = 0; k <= kNodes; ++k) {
        const double y = k * h;
        const double x = s + y * y;
        const double f = 2 * y * y * inv_sqrt_2pi * std::exp(-0.5 * x * x);
        sum += (k == 0 || k == kNodes) ? 0.5 * f : f;
      }
      root[static_cast<std::size_t>(i)] = sum * h;
    }
  }
  // Linear interpolation; beyond the range the asymptotes (deep inside: Phi -> 1,
  // ramp -> s, root -> sqrt(-s); far outside: 0).
  void Eval(double s, double* inside, double* ramp_in, double* root_in) const {
    if (s <= -kRange) {
      *inside = 1;
      *ramp_in = s;
      *root_in = std::sqrt(-s);
      return;
    }
    if (s >= kRange) {
      *inside = *ramp_in = *root_in = 0;
      return;
    }
    const double x = (s + kRange) / kStep;
    const int i = std::min(static_cast<int>(x), kSize - 2);
    const double f = x - i;
    const auto k = static_cast<std::size_t>(i);
    *inside = cdf_inside[k] + f * (cdf_inside[k + 1] - cdf_inside[k]);
    *ramp_in = ramp[k] + f * (ramp[k + 1] - ramp[k]);
    *root_in = root[k] + f * (root[k + 1] - root[k]);
  }
};

const LimbTables& Tables() {
  static const LimbTables tables;
  return tables;
}
}  // namespace

void CircleRefiner::BuildLimbTables() { Tables(); }

double CircleRefiner::LimbModelCost(double edge_t, double sigma_px, double t0,
                                    double* contrast) const {
  // Unblurred profile across the rim at offset u = t - edge_t along the ray:
  //   inside  (u < 0): a_in + b_in u + c_in sqrt(-u)   the shaded sphere; the root term is the
  //                                                     Lambert limb, n_z ~ sqrt(2 (r - rho) / r)
  //   outside (u > 0): a_out + b_out u                 background or the contact shadow
  // blurred by a Gaussian PSF of sigma_px. Linear in (a, b, c) for a given edge_t, so the cost
  // of edge_t is a 5-parameter linear least squares (variable projection, Golub and Pereyra
  // 1973). A plain edge locator sees the limb's steep darkening as part of the step and puts
  // the edge inside the disc, most on the sides where the diffuse term fades.
  const LimbTables& tables = Tables();
  Eigen::Matrix<double, 5, 5> ata = Eigen::Matrix<double, 5, 5>::Zero();
  Eigen::Matrix<double, 5, 1> atb = Eigen::Matrix<double, 5, 1>::Zero();
  double btb = 0;
  const double step = options_.sample_step_px;
  const double inv_sigma = 1.0 / sigma_px;
  const double sqrt_sigma = std::sqrt(sigma_px);
  const int n = static_cast<int>(profile_.size());
  for (int k = 0; k < n; ++k) {
    const double t = t0 + k * step;
    const double s = (t - edge_t) * inv_sigma;
    double inside = 0, ramp_in = 0, root_in = 0;
    tables.Eval(s, &inside, &ramp_in, &root_in);
    // Columns: a_in, b_in, c_in, a_out, b_out (b_out's blurred ramp is sigma (s - ramp_in)).
    Eigen::Matrix<double, 5, 1> row;
    row << inside, sigma_px * ramp_in, sqrt_sigma * root_in, 1.0 - inside, sigma_px * (s - ramp_in);
    const double v = profile_[static_cast<std::size_t>(k)];
    ata.noalias() += row * row.transpose();
    atb.noalias() += v * row;
    btb += v * v;
  }
  ata.diagonal().array() += 1e-9;
  const Eigen::Matrix<double, 5, 1> coef = ata.ldlt().solve(atb);
  *contrast = coef(0) - coef(3);
  return btb - 2.0 * coef.dot(atb) + coef.dot(ata * coef);
}

bool CircleRefiner::LimbModelEdge(const cv::Mat& gray, double cx, double cy, double dx, double dy,
                                  double sigma_px, double* rho, double* contrast) {
  const double half_width =
      std::clamp(std::max(options_.profile_half_width_px, 0.15 * *rho), 3.0 * sigma_px + 1.0, 8.0);
  const double inner = std::max(0.5, *rho - half_width);
  const double t0 = inner - *rho;
  if (!SampleRay(gray, cx, cy, dx, dy, inner, *rho + half_width)) return false;
  if (profile_.size() < 9) return false;
  // Newton steps on the cost of the edge offset, with central differences.
  double edge = 0, c = 0;
  constexpr double kDelta = 0.15;
  const double max_shift = std::max(1.0, 1.5 * sigma_px);
  for (int it = 0; it < 3; ++it) {
    double c_minus = 0, c_plus = 0;
    const double f0 = LimbModelCost(edge, sigma_px, t0, &c);
    const double fm = LimbModelCost(edge - kDelta, sigma_px, t0, &c_minus);
    const double fp = LimbModelCost(edge + kDelta, sigma_px, t0, &c_plus);
    const double curvature = fp - 2 * f0 + fm;
    double shift = 0;
    if (curvature > 1e-12) {
      shift = -0.5 * kDelta * (fp - fm) / curvature;
    } else {
      shift = fp < fm ? kDelta : -kDelta;  // not convex here: walk downhill
    }
    shift = std::clamp(shift, -0.75, 0.75);
    edge += shift;
    if (std::abs(edge) > max_shift) return false;
    if (std::abs(shift) < 0.01) break;
  }
  LimbModelCost(edge, sigma_px, t0, &c);
  if (std::abs(c) < min_contrast_) return false;
  *rho += edge;
  *contrast = c;
  return true;
}

void CircleRefiner::EdgeNormal(const cv::Mat& gray, EdgePoint* e) {
  // Sobel (1, 2, 1) x (-1, 0, 1) through bilinear samples 1 px apart: smooths the codec's and
  // the sensor's noise across the edge direction it measures.
  double v[3][3];
  for (int j = 0; j < 3; ++j) {
    for (int i = 0; i < 3; ++i) {
      if (!Sample(gray, e->x + i - 1, e->y + j - 1, &v[j][i])) {
        e->gx = e->gy = 0;
        return;
      }
    }
  }
  const double gx = (v[0][2] - v[0][0]) + 2 * (v[1][2] - v[1][0]) + (v[2][2] - v[2][0]);
  const double gy = (v[2][0] - v[0][0]) + 2 * (v[2][1] - v[0][1]) + (v[2][2] - v[0][2]);
  const double norm = Dist(gx, gy);
  if (norm < 1e-6) {
    e->gx = e->gy = 0;
    return;
  }
  e->gx = gx / norm;
  e->gy = gy / norm;
}

bool CircleRefiner::AlongNormal(const EdgePoint& e, const Circle& c) const {
  if (e.gx == 0 && e.gy == 0) return true;
  const double ex = e.x - c.cx, ey = e.y - c.cy;
  const double d = Dist(ex, ey);
  if (d < 1e-9) return false;
  // Either sign: the dark limb of a shaded sphere can be darker than its background.
  return std::abs(e.gx * ex + e.gy * ey) >= min_normal_cos_ * d;
}

void CircleRefiner::DropBackgroundSteps() {
  // A rim's polarity (limb brighter or darker than what lies behind it) may change along the
  // rim, but only one way: where the limb is darker than the background (a side-lit sphere's
  // dark limb on a light surface). A step of the minority polarity whose limb side is at the
  // level the rest of the rim sees outside is not that: the limb there has no contrast at all
  // (a dim limb whose ambient level equals the background), and the step is a brighter (or
  // darker) object beyond the rim, a pixel or two outside it, on the line the ray happens to
  // cross next. Kept, such edges form a detached arc that a circle larger than the rim (a
  // radius prior a few % high) explains as well as the rim, and the fit slides onto it.
  double polarity = 0;
  for (const Ray& ray : rays_) {
    for (int j = 0; j < ray.count; ++j) polarity += ray.edges[j].contrast;
  }
  if (polarity == 0) return;
  const double sign = polarity > 0 ? 1.0 : -1.0;
  scratch_.clear();
  for (const Ray& ray : rays_) {
    for (int j = 0; j < ray.count; ++j) {
      const EdgePoint& e = ray.edges[j];
      if (e.has_levels && e.contrast * sign > 0) scratch_.push_back(e.outside_level);
    }
  }
  // Too few majority edges to say what the background's level is.
  constexpr std::size_t kMinBackgroundSamples = 5;
  if (scratch_.size() < kMinBackgroundSamples) return;
  auto mid = scratch_.begin() + static_cast<std::ptrdiff_t>(scratch_.size() / 2);
  std::nth_element(scratch_.begin(), mid, scratch_.end());
  const double background = *mid;
  // Which side of the step departs from the background's level: for a dark limb on a
  // uniform background the inside does (by the whole step), for a background step beyond a
  // contrast-less limb the outside does. Dropped when the outside departs by at least half
  // the step more than the inside.
  constexpr double kMinLimbShareOfStep = 0.5;
  for (Ray& ray : rays_) {
    int kept = 0;
    for (int j = 0; j < ray.count; ++j) {
      const EdgePoint& e = ray.edges[j];
      const bool minority = e.has_levels && e.contrast * sign < 0;
      const double step = std::abs(e.outside_level - e.inside_level);
      if (minority && step >= min_contrast_ &&
          std::abs(e.outside_level - background) - std::abs(e.inside_level - background) >
              kMinLimbShareOfStep * step) {
        continue;
      }
      ray.edges[kept++] = e;
    }
    ray.count = kept;
  }
}

namespace {
// Circle through three points; false when they are (nearly) collinear.
bool CircleThrough(double x1, double y1, double x2, double y2, double x3, double y3, Circle* c) {
  const double bx = x2 - x1, by = y2 - y1, cx = x3 - x1, cy = y3 - y1;
  const double d = 2.0 * (bx * cy - by * cx);
  if (std::abs(d) < 1e-9) return false;
  const double b2 = bx * bx + by * by, c2 = cx * cx + cy * cy;
  const double ux = (cy * b2 - by * c2) / d, uy = (bx * c2 - cx * b2) / d;
  *c = Circle{x1 + ux, y1 + uy, Dist(ux, uy)};
  return true;
}

// The refinement's contract: a seed within ~30 % of the radius; 1.5 leaves a margin.
constexpr double kMaxSeedRadiusRatio = 1.5;

bool Plausible(const Circle& c, const Circle& initial) {
  return c.r >= 0.4 * initial.r && c.r <= 2.0 * initial.r + 2.0 &&
         Dist(c.cx - initial.cx, c.cy - initial.cy) <= initial.r + 2.0;
}
}  // namespace

Circle CircleRefiner::ConsensusStart(const Circle& current, const Circle& initial,
                                     double tolerance_px) {
  // MSAC-style consensus (Torr and Zisserman 2000): the circle whose truncated quadratic cost
  // over all rays' edge hypotheses is lowest. Why: a shadow or an occluder beside the marker
  // can make edges on one side that a least-squares fit happily bends toward; the true rim is
  // the circle that many rays agree on to a fraction of a pixel.
  // Stops once the sum reaches `bound`: its terms are >= 0, so the rest cannot bring it below
  // (the caller only asks whether it is below), and most random triplets are far worse.
  auto cost = [&](const Circle& c, double bound) {
    double total = 0;
    for (const Ray& ray : rays_) {
      double best = 1.0;
      for (int j = 0; j < ray.count; ++j) {
        const double res =
            (Dist(ray.edges[j].x - c.cx, ray.edges[j].y - c.cy) - c.r) / tolerance_px;
        best = std::min(best, res * res);
      }
      total += best;
      if (total >= bound) break;
    }
    return total;
  };
  Circle best = current;
  double best_cost = cost(current, std::numeric_limits<double>::infinity());
  const int n = static_cast<int>(rays_.size());
  // Deterministic triplets spread over the circle (a fixed LCG, so results are repeatable).
  std::uint32_t state = 12345u;
  auto next = [&]() {
    state = state * 1664525u + 1013904223u;
    return static_cast<int>((state >> 8) % static_cast<std::uint32_t>(n));
  };
  constexpr int kTriplets = 24;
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
    const double hc = cost(h, best_cost);
    if (hc < best_cost) {
      best_cost = hc;
      best = h;
    }
  }
  return best;
}

Circle CircleRefiner::ArcConsensusStart(const Circle& current, const Circle& initial,
                                        double tolerance_px) {
  // MSAC-style consensus (Torr and Zisserman 2000): the circle whose truncated quadratic cost
  // over all rays' edge hypotheses is lowest. Why: a shadow or an occluder beside the marker
  // can make edges on one side that a least-squares fit happily bends toward; the true rim is
  // the circle that many rays agree on to a fraction of a pixel.
  //
  // The cost is taken over angular sectors of the hypothesis, not over rays: rays fan out from
  // the seed, so where the seed sits near an occluder's edge many rays hit a short stretch of
  // it, and a small circle tangent to that stretch would collect as many votes as the rim.
  // Per sector, the edge support ("the share of angles with a consistent edge").
  const int sectors = static_cast<int>(sectors_.size());
  auto cost = [&](const Circle& c) {
    std::fill(sectors_.begin(), sectors_.end(), 1.0);
    for (const Ray& ray : rays_) {
      for (int j = 0; j < ray.count; ++j) {
        const EdgePoint& e = ray.edges[j];
        if (!AlongNormal(e, c)) continue;
        const double ex = e.x - c.cx, ey = e.y - c.cy;
        const double res = (Dist(ex, ey) - c.r) / tolerance_px;
        const double q = res * res;
        if (q >= 1.0) continue;
        // Diamond angle in [0, 4): monotonic in the polar angle, without atan2.
        const double ax = std::abs(ex), ay = std::abs(ey);
        const double sum = ax + ay;
        if (sum < 1e-12) continue;
        double a = 0;
        if (ey >= 0) {
          a = ex >= 0 ? ey / sum : 1.0 + ax / sum;
        } else {
          a = ex < 0 ? 2.0 + ay / sum : 3.0 + ax / sum;
        }
        const int k = std::min(sectors - 1, static_cast<int>(a * 0.25 * sectors));
        double& slot = sectors_[static_cast<std::size_t>(k)];
        slot = std::min(slot, q);
      }
    }
    double total = 0;
    for (const double v : sectors_) total += v;
    return total;
  };
  Circle best = current;
  double best_cost = cost(current);
  // Triplets are drawn from the rays whose hypotheses could be on a rim around the current
  // centre: within the seed's centre error (up to ~0.5 r, so ~30 deg) plus noise of the ray.
  // Why: on a partly occluded marker the occluder's straight edge gives the strongest
  // hypothesis on many rays; drawn blindly, few triplets would land on the visible arc.
  constexpr double kMinSeedAlignment = 0.7;  // cos 45 deg
  auto plausible_edge = [&](std::size_t ray_index, int j) {
    const EdgePoint& e = rays_[ray_index].edges[j];
    if (e.gx == 0 && e.gy == 0) return true;
    const cv::Point2d& d = directions_[ray_index];
    return std::abs(e.gx * d.x + e.gy * d.y) >= kMinSeedAlignment;
  };
  eligible_.clear();
  for (std::size_t i = 0; i < rays_.size(); ++i) {
    for (int j = 0; j < rays_[i].count; ++j) {
      if (plausible_edge(i, j)) {
        eligible_.push_back(static_cast<int>(i));
        break;
      }
    }
  }
  const int n = static_cast<int>(eligible_.size());
  if (n < 3) return best;
  // Deterministic triplets spread over the rays (a fixed LCG, so results are repeatable).
  std::uint32_t state = 12345u;
  auto next = [&]() {
    state = state * 1664525u + 1013904223u;
    return static_cast<int>((state >> 8) % static_cast<std::uint32_t>(n));
  };
  auto pick = [&](const Ray& ray, std::size_t ray_index) {
    // A random plausible hypothesis of the ray (one exists: the ray is eligible).
    int chosen = 0, seen = 0;
    for (int j = 0; j < ray.count; ++j) {
      if (!plausible_edge(ray_index, j)) continue;
      ++seen;
      if (next() % seen == 0) chosen = j;
    }
    return chosen;
  };
  // Proposals keep to the refinement's contract on the radius (the seed within ~30 % of it). Why: a
  // partly hidden shaded sphere shows a smaller closed-looking contour inside its rim (the lit
  // region, bounded by the terminator and the occluder), which many rays support as well as the
  // visible rim does; it is the wrong size, not a worse fit.
  auto within_contract = [&](const Circle& h) {
    return Plausible(h, initial) && h.r * kMaxSeedRadiusRatio >= initial.r &&
           h.r <= kMaxSeedRadiusRatio * initial.r;
  };
  constexpr int kTriplets = 24;
  constexpr double kLocalFitShare = 1.5;  // hypotheses this close to the best get refitted
  std::array<std::pair<Circle, double>, kTriplets> tried;
  int tried_count = 0;
  for (int t = 0; t < kTriplets; ++t) {
    const int i = next();
    const int j = (i + n / 6 + next() % std::max(1, n / 3)) % n;
    const int k = (j + n / 6 + next() % std::max(1, n / 3)) % n;
    if (i == j || j == k || i == k) continue;
    const auto ia = static_cast<std::size_t>(eligible_[static_cast<std::size_t>(i)]);
    const auto ib = static_cast<std::size_t>(eligible_[static_cast<std::size_t>(j)]);
    const auto ic = static_cast<std::size_t>(eligible_[static_cast<std::size_t>(k)]);
    const Ray &a = rays_[ia], &b = rays_[ib], &c = rays_[ic];
    const int ea = pick(a, ia), eb = pick(b, ib), ec = pick(c, ic);
    Circle h;
    if (!CircleThrough(a.edges[ea].x, a.edges[ea].y, b.edges[eb].x, b.edges[eb].y, c.edges[ec].x,
                       c.edges[ec].y, &h) ||
        !within_contract(h)) {
      continue;
    }
    double hc = cost(h);
    // Local optimisation (LO-RANSAC, Chum, Matas and Kittler 2003): a circle through three
    // noisy points of a short arc can be pixels off in r and miss most of its own rim; refit
    // to the points it explains it lands on the rim those points belong to.
    if (hc < kLocalFitShare * best_cost) {
      Circle refit;
      for (int round = 0; round < 2 && KasaFit(h, 2.0 * tolerance_px, &refit); ++round) {
        if (!within_contract(refit)) break;
        const double rc = cost(refit);
        if (rc >= hc) break;
        hc = rc;
        h = refit;
      }
    }
    tried[static_cast<std::size_t>(tried_count++)] = {h, hc};
    if (hc < best_cost) {
      best_cost = hc;
      best = h;
    }
  }
  // A sphere's silhouette encloses every edge of its own shading (terminator, highlight, the
  // lit region cut by an occluder): of two well supported circles, one inside the other, the
  // outer one is the rim. Why: on a partly hidden small sphere the lit region's boundary can
  // explain the rays as well as the visible rim does, and the consensus alone cannot tell.
  constexpr double kEnclosingCostSlack = 1.2;  // the outer circle may cost this much more
  constexpr double kMinEnclosingRatio = 1.15;  // and must be at least this much larger
  const Circle inner = best;
  double enclosing_cost = kEnclosingCostSlack * best_cost;
  for (int t = 0; t < tried_count; ++t) {
    const auto& [h, hc] = tried[static_cast<std::size_t>(t)];
    if (hc > enclosing_cost || h.r < kMinEnclosingRatio * inner.r) continue;
    if (Dist(h.cx - inner.cx, h.cy - inner.cy) + inner.r > h.r + tolerance_px) continue;
    enclosing_cost = hc;
    best = h;
  }
  return best;
}

bool CircleRefiner::KasaFit(const Circle& around, double tolerance_px, Circle* out) const {
  // Algebraic fit (Kasa 1976): x^2 + y^2 + D x + E y + F = 0 by linear least squares over each
  // ray's hypothesis nearest `around`, within tolerance_px and along its normal. Coordinates
  // relative to `around`'s centre keep the normal equations well conditioned.
  Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
  Eigen::Vector3d atb = Eigen::Vector3d::Zero();
  int used = 0;
  for (const Ray& ray : rays_) {
    const EdgePoint* nearest = nullptr;
    double best = tolerance_px;
    for (int j = 0; j < ray.count; ++j) {
      const EdgePoint& e = ray.edges[j];
      const double res = std::abs(Dist(e.x - around.cx, e.y - around.cy) - around.r);
      if (res < best && AlongNormal(e, around)) {
        best = res;
        nearest = &e;
      }
    }
    if (nearest == nullptr) continue;
    const double x = nearest->x - around.cx, y = nearest->y - around.cy;
    const Eigen::Vector3d row(x, y, 1.0);
    ata.noalias() += row * row.transpose();
    atb.noalias() += -(x * x + y * y) * row;
    ++used;
  }
  if (used < 5) return false;
  const Eigen::Vector3d sol = ata.ldlt().solve(atb);
  if (!sol.allFinite()) return false;
  const double ux = -0.5 * sol(0), uy = -0.5 * sol(1);
  const double r2 = ux * ux + uy * uy - sol(2);
  if (!(r2 > 0)) return false;
  *out = Circle{around.cx + ux, around.cy + uy, std::sqrt(r2)};
  return true;
}

bool CircleRefiner::FitCircle(const Circle& initial, double radius_sigma_px, Circle* circle,
                              double* rms, bool* converged) {
  Circle c = *circle;
  // Without measured normals every edge's gradient is (0, 0), which AlongNormal passes.
  const bool check_normals = normals_measured_;
  auto select = [&](const Circle& cc) {
    // Each ray uses its hypothesis nearest the circle (ICP-like association).
    for (Ray& ray : rays_) {
      ray.active = -1;
      double best = 1e300;
      for (int j = 0; j < ray.count; ++j) {
        // An occluder's straight edge crosses the rays near the rim at the ends of the visible
        // arc; its gradient is across the occluder's edge, not along the circle's normal.
        if (check_normals && !AlongNormal(ray.edges[j], cc)) continue;
        const double d = Dist(ray.edges[j].x - cc.cx, ray.edges[j].y - cc.cy);
        const double res = std::abs(d - cc.r);
        if (res < best) {
          best = res;
          ray.active = j;
          ray.active_dist = d;
        }
      }
    }
  };
  // Of the circle last passed to select (its distances are kept, not computed again).
  auto residual = [&](const Ray& ray, const Circle& cc) { return ray.active_dist - cc.r; };
  auto median_abs_residual = [&](const Circle& cc) {
    // Written through a pointer: push_back was an out-of-line call per ray here (~1 % of the
    // tracking thread's instructions).
    scratch_.resize(rays_.size());
    double* residuals = scratch_.data();
    std::ptrdiff_t count = 0;
    for (const Ray& ray : rays_) {
      if (ray.active >= 0) residuals[count++] = std::abs(residual(ray, cc));
    }
    if (count == 0) return 1e300;
    const auto end = scratch_.begin() + count;
    auto mid = scratch_.begin() + count / 2;
    std::nth_element(scratch_.begin(), mid, end);
    return *mid;
  };
  // Geometric fit, Tukey biweight by IRLS (Gauss-Newton steps on d_i = |p_i - c| - r).
  constexpr double kTukeyC = 4.685;
  constexpr double kRadiusPriorShare = 0.25;
  constexpr double kMadToSigma = 1.4826;
  const double scale_floor = options_.min_inlier_px / 2.5;
  *converged = false;
  double scale = 0;
  for (int it = 0; it < options_.max_iterations; ++it) {
    select(c);
    // The robust scale settles within a few iterations; the median costs more than the rest.
    if (it < 3) scale = std::max(kMadToSigma * median_abs_residual(c), scale_floor);
    const double cutoff = kTukeyC * scale;
    // The normal equations J^T W J and J^T W r of the rows j = (-ex / d, -ey / d, -1), summed
    // as plain scalars: the lower triangle only (all LDLT reads) and the -1 column folded in.
    // Why: it skips the products by the constant -1 and the upper triangle (callgrind, athlete
    // sample: the tracking thread 2001.7 -> 1996.5 M instructions; the loop is bound by its
    // divisions and the select's square roots, not by these sums). Each sum is the same
    // product (w j_a) j_b added in the same order (w (-1) and w (-1) (-1) are exact), so the
    // matrices, and every fit, are bit for bit what they were.
    double jtj00 = 0, jtj10 = 0, jtj11 = 0, jtj20 = 0, jtj21 = 0, jtj22 = 0;
    double jtr0 = 0, jtr1 = 0, jtr2 = 0;
    int used = 0;
    double sum_weight = 0;
    for (const Ray& ray : rays_) {
      if (ray.active < 0) continue;
      const EdgePoint& p = ray.edges[ray.active];
      const double ex = p.x - c.cx, ey = p.y - c.cy;
      const double d = ray.active_dist;  // select(c) above
      if (d < 1e-9) continue;
      const double res = d - c.r;
      if (std::abs(res) >= cutoff) continue;
      const double u = res / cutoff;
      const double w = p.weight * (1 - u * u) * (1 - u * u);
      const double j0 = -ex / d, j1 = -ey / d;
      const double wj0 = w * j0, wj1 = w * j1;
      jtj00 += wj0 * j0;
      jtj10 += wj1 * j0;
      jtj11 += wj1 * j1;
      jtj20 -= wj0;
      jtj21 -= wj1;
      jtj22 += w;
      const double wres = w * res;
      jtr0 += wres * j0;
      jtr1 += wres * j1;
      jtr2 -= wres;
      sum_weight += w;
      ++used;
    }
    Eigen::Matrix3d jtj;
    jtj << jtj00, jtj10, jtj20, jtj10, jtj11, jtj21, jtj20, jtj21, jtj22;
    Eigen::Vector3d jtr(jtr0, jtr1, jtr2);
    if (used < 5) return false;
    if (radius_sigma_px > 0) {
      // In units of unit-weight edge points of the current robust scale, but the edge points'
      // errors are not independent: shading, the codec and blur shift whole arcs together,
      // so the rim carries far less information about r than its point count says. Weighting
      // the prior by a share of the points keeps a full rim in charge of r (it moves r by a
      // few % of the disagreement) while a one-sided arc (dark limb lost in a dark
      // background, half occlusion), whose r and centre trade off, leans on the prior.
      const double points = std::max(1.0, kRadiusPriorShare * sum_weight);
      const double k = points * (scale * scale) / (radius_sigma_px * radius_sigma_px);
      jtj(2, 2) += k;
      jtr(2) += k * (c.r - initial.r);
    }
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

bool CircleRefiner::Refine(const cv::Mat& gray, const Circle& initial, double radius_sigma_px,
                           double centre_sigma_px, RefinedCircle* out) {
  *out = RefinedCircle{};
  out->circle = initial;
  if (gray.empty() || gray.type() != CV_8UC1 || !(initial.r > 0)) return false;
  const int n = options_.radial_samples;
  Circle c = initial;
  bool converged = false;
  min_contrast_ = 0.5 * options_.min_edge_contrast;  // first pass: gather, then adapt
  double rms = 0;
  // Without a radius prior the seed is a raw candidate (a mask blob, a Hough circle, a lost
  // marker's last position) and its arc may be all that is visible: edges are checked against
  // the circle's normal and the start comes from the arc consensus. With a prior (a tracked
  // marker) the prior fixes the scale and the plain consensus is kept. Why: measured on the
  // engine presets, the arc machinery under a prior moved approach and exits by -0.03/-0.04
  // P@1 (and occlusion by +0.04); until that is understood the tracked path stays as it was.
  const bool arc_mode = !(radius_sigma_px > 0);
  const bool check_normals = arc_mode && options_.max_normal_angle_deg < 90;
  normals_measured_ = check_normals;
  for (int pass = 0; pass < options_.passes; ++pass) {
    const bool last = pass == options_.passes - 1;
    const bool model = last && options_.edge_locator == EdgeLocator::kShadedProfile;
    double band_lo = 0, band_hi = 0;
    // The first, wide search only needs to land within a pixel or so: sample it coarser.
    ray_step_px_ = pass == 0 ? std::max(options_.sample_step_px, std::min(1.0, 0.1 * c.r))
                             : options_.sample_step_px;
    derivative_half_ = std::max(1, static_cast<int>(std::lround(1.0 / ray_step_px_)));
    if (pass == 0) {
      double half = c.r * options_.search_band;
      if (centre_sigma_px > 0) {
        const double r_sigma = radius_sigma_px > 0 ? radius_sigma_px : 0.1 * c.r;
        // A ray from the prior centre meets the rim at r + (centre error . direction) + radius
        // error: 2.5 sigma of that sum covers ~99 % of rays.
        const double allowed = std::max(2.0, 2.5 * std::hypot(centre_sigma_px, r_sigma));
        // GradientPeaks finds peaks only (stencil + 1) samples in from each end of the profile
        // (its derivative stencil and both neighbours must be inside), so a profile of +-2.5 px
        // (a 0.5 px prior) at the 1 px step searched nothing and every ray failed (71 % of the
        // engine's prediction-seeded fits). The floor is a floor of the searched band.
        // Wider priors keep searching that margin inside `allowed`: searching all of it lost a
        // dim marker at its first frames (lowlight, seed 11) where it was otherwise kept.
        const int stencil = std::max(1, static_cast<int>(std::lround(1.0 / ray_step_px_)));
        const double margin = (stencil + 1) * ray_step_px_;
        half = std::min(half, std::max(allowed, kMinPriorSearchPx + margin));
      }
      band_lo = c.r - half;
      band_hi = c.r + half;
    } else {
      const double half = last ? std::max(2.5, 0.15 * c.r) : std::max(2.0, 0.25 * c.r);
      band_lo = c.r - half;
      band_hi = c.r + half;
    }
    band_lo = std::max(band_lo, 1.0);
    int with_edges = 0;
    widths_.clear();
    for (int i = 0; i < n; ++i) {
      const double dx = directions_[static_cast<std::size_t>(i)].x;
      const double dy = directions_[static_cast<std::size_t>(i)].y;
      Ray& ray = rays_[static_cast<std::size_t>(i)];
      ray.count = 0;
      ray.active = -1;
      if (model) {
        double rho = 0, contrast = 0, width = 0;
        if (!ShadedProfileEdge(gray, c.cx, c.cy, dx, dy, c.r, &rho, &contrast, &width,
                               &ray.outside_level, &ray.outside_slope)) {
          continue;
        }
        widths_.push_back(width);
        // Inverse-variance weighting of the edge location (its variance ~ 1 / contrast^2),
        // capped so that a few very strong rays cannot outvote the rest.
        const double ref = std::max(24.0, 4.0 * options_.min_edge_contrast);
        const double w = std::min(1.0, (contrast / ref) * (contrast / ref));
        ray.edges[0] = EdgePoint{c.cx + rho * dx, c.cy + rho * dy, w, contrast};
        ray.count = 1;
      } else if (SampleRay(gray, c.cx, c.cy, dx, dy, band_lo, band_hi)) {
        GradientPeaks(c.cx, c.cy, dx, dy, band_lo, last ? 1 : kMaxEdges, &ray);
      }
      if (check_normals) {
        for (int j = 0; j < ray.count; ++j) EdgeNormal(gray, &ray.edges[j]);
      }
      with_edges += ray.count > 0;
    }
    if (with_edges < 5) return false;
    if (model) {
      // The crossing's transition width measures this frame's blur (lens, motion, codec).
      auto mid = widths_.begin() + static_cast<std::ptrdiff_t>(widths_.size() / 2);
      std::nth_element(widths_.begin(), mid, widths_.end());
      last_sigma_px_ = std::clamp(*mid, 0.3, options_.max_edge_sigma_px);
    }
    if (model && options_.limb_model) {
      const double sigma = last_sigma_px_;
      for (int i = 0; i < n; ++i) {
        Ray& ray = rays_[static_cast<std::size_t>(i)];
        if (ray.count == 0) continue;
        const double dx = directions_[static_cast<std::size_t>(i)].x;
        const double dy = directions_[static_cast<std::size_t>(i)].y;
        EdgePoint& e = ray.edges[0];
        double rho = (e.x - c.cx) * dx + (e.y - c.cy) * dy;
        double contrast = e.contrast;
        if (!LimbModelEdge(gray, c.cx, c.cy, dx, dy, sigma, &rho, &contrast)) {
          ray.count = 0;
          continue;
        }
        e.x = c.cx + rho * dx;
        e.y = c.cy + rho * dy;
        e.contrast = contrast;
        if (check_normals) EdgeNormal(gray, &e);
      }
    }
    // Only where a gradient pass keeps several hypotheses per ray to choose from, and only
    // under a radius prior (the tracked path), where a detached arc can pull the fit. Measured:
    // also without a prior (raw candidates, whose support decides whether they exist) it cost
    // recall on the real footage (av1 0.648 -> 0.630, not analysed further); in every pass, the
    // final one (one crossing per ray) included, also the brightness sweep's ROI detection rate
    // (0.992 -> 0.988).
    if (!last && !arc_mode) DropBackgroundSteps();
    Circle fitted = c;
    if (pass < 1) {
      const double tolerance = pass == 0 ? std::max(1.0, 0.06 * c.r) : std::max(0.6, 0.03 * c.r);
      fitted = arc_mode ? ArcConsensusStart(c, initial, tolerance)
                        : ConsensusStart(c, initial, tolerance);
    }
    if (!FitCircle(initial, radius_sigma_px, &fitted, &rms, &converged)) return false;
    // Only without a radius prior (a raw candidate, the refiner's own contract): measured on
    // the engine presets, the correction under a tracker's prior moved approach to P@1 0.925,
    // median 0.385 -> 0.338 px, but athlete's median 0.227 -> 0.237 and occlusion 0.980 ->
    // 0.973 with two failure events (its textured matte balls with a broad highlight: the
    // model's limb, extrapolated from the interior, is wrong there and the limb check does
    // not always catch it). Until the model is fitted to the limb itself, the tracked path
    // stays as it was.
    if (model && arc_mode && options_.shading_correction && !options_.limb_model &&
        FitShading(gray, fitted)) {
      // The crossing estimator is exact for locally linear sides only; a shaded sphere's
      // interior is not (the Lambert limb, the highlight's tail at small r), which puts the
      // lit side's rim outside and the dark limb's inside. On the fitted photometric model of
      // this very disc the same estimator's offset on each ray is known: remove it, refit.
      constexpr double kMaxCorrectionPx = 1.0;
      const cv::Point2d origin(c.cx, c.cy);
      // The PSF: the sigma whose blurred model shows the locator the transition width it
      // measured on the image (its width is not the sigma itself: it averages the slope over
      // the crossing and includes the limb's darkening); calibrated on a quarter of the rays.
      // Of the fitted models (the disc's interior cannot always tell a matte ball lit from
      // the front from a glossy one lit from the side) the one whose blurred limb matches
      // the image's is used; none when neither does.
      constexpr int kCalibrationStride = 4;
      // The limb may miss the image by noise and the codec's error, as the interior does.
      constexpr double kMaxLimbMismatchScales = 2.5;
      const double measured_width = last_sigma_px_;
      double psf_sigma = measured_width;
      double best_mismatch = std::numeric_limits<double>::infinity();
      double best_scale = 0;
      // The blur is the camera's, not the model's: calibrated once, on the first model.
      double calibrated_sigma = -1;
      for (int k = 0; k < shading_count_; ++k) {
        shading_ = shading_candidates_[static_cast<std::size_t>(k)];
        double sigma = calibrated_sigma > 0 ? calibrated_sigma : measured_width;
        double mismatch = std::numeric_limits<double>::infinity();
        for (int round = calibrated_sigma > 0 ? 1 : 0; round < 2; ++round) {
          scratch_.clear();
          widths_.clear();
          for (int i = 0; i < n; i += kCalibrationStride) {
            const Ray& ray = rays_[static_cast<std::size_t>(i)];
            if (ray.count == 0) continue;
            double offset = 0, width = 0, miss = 0;
            if (PredictedEdgeOffset(origin, i, fitted, c.r, sigma, &offset, &width,
                                    round == 1 ? &gray : nullptr, &miss)) {
              scratch_.push_back(width);
              widths_.push_back(miss);
            }
          }
          if (scratch_.size() < 3) break;
          if (round == 1) {
            auto mid = widths_.begin() + static_cast<std::ptrdiff_t>(widths_.size() / 2);
            std::nth_element(widths_.begin(), mid, widths_.end());
            mismatch = *mid;
            break;
          }
          auto mid = scratch_.begin() + static_cast<std::ptrdiff_t>(scratch_.size() / 2);
          std::nth_element(scratch_.begin(), mid, scratch_.end());
          sigma = std::clamp(sigma * measured_width / std::max(*mid, 1e-3), 0.2,
                             options_.max_edge_sigma_px);
          calibrated_sigma = sigma;
        }
        if (mismatch < best_mismatch) {
          best_mismatch = mismatch;
          psf_sigma = sigma;
          best_scale = shading_scales_[static_cast<std::size_t>(k)];
          shading_candidates_[0] = shading_candidates_[static_cast<std::size_t>(k)];
        }
      }
      shading_ = shading_candidates_[0];
      const bool describes = best_mismatch <= kMaxLimbMismatchScales * best_scale;
      int corrected = 0;
      for (int i = 0; i < n; ++i) {
        Ray& ray = rays_[static_cast<std::size_t>(i)];
        ray.shading_offset_px = 0;
        if (ray.count == 0 || !describes) continue;
        double offset = 0, width = 0;
        if (!PredictedEdgeOffset(origin, i, fitted, c.r, psf_sigma, &offset, &width)) continue;
        offset = std::clamp(offset, -kMaxCorrectionPx, kMaxCorrectionPx);
        const cv::Point2d& d = directions_[static_cast<std::size_t>(i)];
        ray.edges[0].x -= offset * d.x;
        ray.edges[0].y -= offset * d.y;
        ray.shading_offset_px = offset;
        ++corrected;
      }
      Circle refit = fitted;
      double refit_rms = 0;
      bool refit_converged = false;
      if (corrected >= 5 &&
          FitCircle(initial, radius_sigma_px, &refit, &refit_rms, &refit_converged)) {
        fitted = refit;
        rms = refit_rms;
        converged = refit_converged;
      } else if (corrected > 0) {
        // Back to the uncorrected edges and their fit (the rays' selection with them).
        for (int i = 0; i < n; ++i) {
          Ray& ray = rays_[static_cast<std::size_t>(i)];
          if (ray.count == 0) continue;
          const cv::Point2d& d = directions_[static_cast<std::size_t>(i)];
          ray.edges[0].x += ray.shading_offset_px * d.x;
          ray.edges[0].y += ray.shading_offset_px * d.y;
        }
        if (!FitCircle(initial, radius_sigma_px, &fitted, &rms, &converged)) return false;
      }
    }
    c = fitted;
    if (pass == 0) {
      // Edges weaker than a share of this marker's typical rim contrast are noise; in a dark
      // frame (low gain) the whole rim is weak, so the floor follows it down.
      scratch_.clear();
      for (const Ray& ray : rays_) {
        if (ray.active >= 0) scratch_.push_back(std::abs(ray.edges[ray.active].contrast));
      }
      if (!scratch_.empty()) {
        auto q = scratch_.begin() + static_cast<std::ptrdiff_t>(3 * scratch_.size() / 4);
        std::nth_element(scratch_.begin(), q, scratch_.end());
        min_contrast_ =
            std::clamp(0.25 * *q, 0.5 * options_.min_edge_contrast, options_.min_edge_contrast);
      }
    }
  }
  // The 50 % contour (and gradient ridge) of a blurred disc lies sigma^2 / (2 r) inside it.
  const double sigma =
      options_.edge_locator == EdgeLocator::kShadedProfile ? last_sigma_px_ : options_.psf_sigma_px;
  c.r += sigma * sigma / (2.0 * c.r);
  int support = 0;
  double contrast_sum = 0;
  for (const Ray& ray : rays_) {
    if (ray.active < 0) continue;
    const EdgePoint& p = ray.edges[ray.active];
    if (std::abs(Dist(p.x - c.cx, p.y - c.cy) - c.r) > inlier_px_ + 0.1) continue;
    if (!AlongNormal(p, c)) continue;
    ++support;
    contrast_sum += std::abs(p.contrast);
  }
  out->circle = c;
  out->fit_residual_px = rms;
  out->edge_support = static_cast<double>(support) / n;
  out->mean_contrast = support > 0 ? contrast_sum / support : 0.0;
  out->converged = converged;
  out->edge_sigma_px = sigma;
  return support >= 5 && out->edge_support >= options_.min_edge_support;
}

void CircleRefiner::LastEdgePoints(std::vector<cv::Point2d>* points) const {
  points->clear();
  for (const Ray& ray : rays_) {
    if (ray.active >= 0) points->emplace_back(ray.edges[ray.active].x, ray.edges[ray.active].y);
  }
}

}  // namespace sphere
