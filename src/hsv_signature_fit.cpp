#include "sphere/hsv_signature_fit.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>

#include <ceres/ceres.h>
#include <opencv2/imgproc.hpp>

#include "sphere/frame_format.hpp"
#include "sphere/internal/signature_percentiles.hpp"

namespace sphere {
namespace {

template <typename T>
std::string Describe(const char* field, T value, const char* rule) {
  std::ostringstream s;
  s << "HsvSignatureFitOptions::" << field << " = " << value << " is invalid: it must be " << rule
    << ".";
  return s.str();
}

struct PixelSample {
  double h, s, v;
  bool marker;
};

// The probability is kept inside [kFloor, 1 - kFloor] so that a few mislabelled pixels (a
// highlight, an annotation a pixel off) cost a bounded amount instead of dominating the fit.
constexpr double kFloor = 0.01;
// Half-widths of the hue box and the S/V parameter bounds: a little past the data range, so a box
// may open fully on one side.
constexpr double kFullHueHalfWidth = 90.0;
constexpr double kSvLow = -30.0, kSvHigh = 285.0;

inline double Value(double x) { return x; }
template <typename T, int N>
inline double Value(const ceres::Jet<T, N>& x) {
  return x.a;
}

template <typename T>
T Logistic(const T& x) {
  using std::exp;
  return T(1.0) / (T(1.0) + exp(-x));
}

// Soft-box membership (0..1) of one pixel: product of logistic edges.
template <typename T>
T Membership(const T* hue, const T* sv, const PixelSample& p, double softness, bool use_hue,
             bool use_saturation) {
  using std::sqrt;
  T m = Logistic((T(p.v) - sv[2]) / softness) * Logistic((sv[3] - T(p.v)) / softness);
  if (use_saturation) {
    m *= Logistic((T(p.s) - sv[0]) / softness) * Logistic((sv[1] - T(p.s)) / softness);
  }
  if (use_hue) {
    // Circular hue distance to the box centre (OpenCV hue period 180); the wrap offset is a
    // constant of the current point, so the derivative is that of d itself.
    T d = T(p.h) - hue[0];
    d -= 180.0 * std::round(Value(d) / 180.0);
    const T abs_d = sqrt(d * d + T(1.0));
    m *= Logistic((hue[1] - abs_d) / (0.5 * softness));
  }
  return m;
}

struct CrossEntropyResidual {
  PixelSample pixel;
  double weight;
  double softness;
  bool use_hue, use_saturation;
  template <typename T>
  bool operator()(const T* hue, const T* sv, T* residual) const {
    using std::log;
    using std::sqrt;
    const T m = Membership(hue, sv, pixel, softness, use_hue, use_saturation);
    const T p = T(kFloor) + T(1.0 - 2.0 * kFloor) * m;
    const T nll = pixel.marker ? -log(p) : -log(T(1.0) - p);
    // Ceres minimises 1/2 sum r^2: r = sqrt(2 w nll) makes the cost the weighted cross-entropy.
    residual[0] = sqrt(T(2.0 * weight) * nll);
    return true;
  }
};

double MeanCrossEntropy(const std::vector<PixelSample>& samples, const double* hue,
                        const double* sv, double softness, bool use_hue, bool use_saturation,
                        double w_marker, double w_background) {
  double sum = 0, weights = 0;
  for (const PixelSample& p : samples) {
    const double m = Membership(hue, sv, p, softness, use_hue, use_saturation);
    const double q = kFloor + (1.0 - 2.0 * kFloor) * m;
    const double w = p.marker ? w_marker : w_background;
    sum += w * (p.marker ? -std::log(q) : -std::log(1.0 - q));
    weights += w;
  }
  return weights > 0 ? sum / weights : 0.0;
}

double BalancedErrorRate(const std::vector<PixelSample>& samples, const HsvSignature& sig,
                         bool gray_frames) {
  int markers = 0, background = 0, missed = 0, accepted = 0;
  for (const PixelSample& p : samples) {
    const int h = static_cast<int>(p.h), s = static_cast<int>(p.s), v = static_cast<int>(p.v);
    const bool in = gray_frames ? (v >= sig.val_min && v <= sig.val_max) : sig.Contains(h, s, v);
    if (p.marker) {
      ++markers;
      if (!in) ++missed;
    } else {
      ++background;
      if (in) ++accepted;
    }
  }
  const double miss = markers > 0 ? static_cast<double>(missed) / markers : 0.0;
  const double fa = background > 0 ? static_cast<double>(accepted) / background : 0.0;
  return 0.5 * (miss + fa);
}

int ClampDn(double x) { return std::clamp(static_cast<int>(std::lround(x)), 0, 255); }

}  // namespace

void HsvSignatureFitOptions::Validate() const {
  if (!(inner_radius_ratio > 0 && inner_radius_ratio <= 1))
    throw std::invalid_argument(Describe("inner_radius_ratio", inner_radius_ratio, "in (0, 1]"));
  if (!(annulus_inner_ratio >= 1))
    throw std::invalid_argument(Describe("annulus_inner_ratio", annulus_inner_ratio, ">= 1"));
  if (!(annulus_outer_ratio > annulus_inner_ratio))
    throw std::invalid_argument(
        Describe("annulus_outer_ratio", annulus_outer_ratio, "> annulus_inner_ratio"));
  if (max_marker_samples < 10 || max_marker_samples > 1000000)
    throw std::invalid_argument(
        Describe("max_marker_samples", max_marker_samples, "in 10..1000000"));
  if (max_background_samples < 10 || max_background_samples > 1000000)
    throw std::invalid_argument(
        Describe("max_background_samples", max_background_samples, "in 10..1000000"));
  if (!(random_background_share >= 0 && random_background_share <= 1))
    throw std::invalid_argument(
        Describe("random_background_share", random_background_share, "in 0..1"));
  if (!(edge_softness_dn > 0))
    throw std::invalid_argument(Describe("edge_softness_dn", edge_softness_dn, "> 0"));
  if (max_iterations < 1 || max_iterations > 1000)
    throw std::invalid_argument(Describe("max_iterations", max_iterations, "in 1..1000"));
}

HsvSignatureFit FitHsvSignature(const std::vector<cv::Mat>& frames,
                                const std::vector<std::vector<Circle>>& circles,
                                const HsvSignature& reference,
                                const HsvSignatureFitOptions& options) {
  options.Validate();
  reference.Validate();
  if (frames.size() != circles.size() || frames.empty()) {
    throw std::invalid_argument("FitHsvSignature: " + std::to_string(frames.size()) +
                                " frames and " + std::to_string(circles.size()) +
                                " circle lists were given; they must be equal and non-zero.");
  }
  bool gray_frames = true;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const std::string problem = DescribeFrameProblem(frames[i]);
    if (!problem.empty())
      throw std::invalid_argument("FitHsvSignature: frame " + std::to_string(i) + ": " + problem);
    if (frames[i].channels() != 1) gray_frames = false;
  }

  std::mt19937_64 rng(options.seed);
  std::vector<PixelSample> marker_pixels, annulus_pixels, random_pixels;
  cv::Mat bgr, hsv;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    ToBgr8(frames[i], &bgr);
    cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
    const std::vector<Circle>& cs = circles[i];
    auto near_any_marker = [&](double x, double y, double ratio) {
      for (const Circle& c : cs) {
        if (std::hypot(x - c.cx, y - c.cy) <= ratio * c.r) return true;
      }
      return false;
    };
    auto sample_at = [&](int col, int row, bool marker) {
      const cv::Vec3b& p = hsv.at<cv::Vec3b>(row, col);
      return PixelSample{static_cast<double>(p[0]), static_cast<double>(p[1]),
                         static_cast<double>(p[2]), marker};
    };
    for (const Circle& c : cs) {
      const double outer = options.annulus_outer_ratio * c.r;
      const int c0 = std::max(0, static_cast<int>(std::floor(c.cx - outer)));
      const int c1 = std::min(hsv.cols - 1, static_cast<int>(std::ceil(c.cx + outer)));
      const int r0 = std::max(0, static_cast<int>(std::floor(c.cy - outer)));
      const int r1 = std::min(hsv.rows - 1, static_cast<int>(std::ceil(c.cy + outer)));
      for (int row = r0; row <= r1; ++row) {
        for (int col = c0; col <= c1; ++col) {
          const double d = std::hypot(col - c.cx, row - c.cy);
          if (d <= options.inner_radius_ratio * c.r) {
            marker_pixels.push_back(sample_at(col, row, true));
          } else if (d >= options.annulus_inner_ratio * c.r && d <= outer &&
                     !near_any_marker(col, row, options.annulus_inner_ratio)) {
            annulus_pixels.push_back(sample_at(col, row, false));
          }
        }
      }
    }
    const int wanted =
        static_cast<int>(options.max_background_samples * options.random_background_share /
                         static_cast<double>(frames.size())) +
        1;
    std::uniform_int_distribution<int> col_dist(0, hsv.cols - 1), row_dist(0, hsv.rows - 1);
    for (int k = 0, tries = 0; k < wanted && tries < 20 * wanted; ++tries) {
      const int col = col_dist(rng), row = row_dist(rng);
      if (near_any_marker(col, row, options.annulus_inner_ratio)) continue;
      random_pixels.push_back(sample_at(col, row, false));
      ++k;
    }
  }
  if (marker_pixels.empty()) {
    throw std::invalid_argument(
        "FitHsvSignature: no annotated disc has a pixel inside its frame; nothing to learn from.");
  }
  auto keep_random = [&](std::vector<PixelSample>* v, std::size_t n) {
    if (v->size() <= n) return;
    std::shuffle(v->begin(), v->end(), rng);
    v->resize(n);
  };
  keep_random(&marker_pixels, static_cast<std::size_t>(options.max_marker_samples));
  const auto annulus_budget = static_cast<std::size_t>(options.max_background_samples *
                                                       (1.0 - options.random_background_share));
  keep_random(&annulus_pixels, std::max<std::size_t>(annulus_budget, 1));
  keep_random(&random_pixels,
              static_cast<std::size_t>(options.max_background_samples) -
                  std::min(annulus_pixels.size(),
                           static_cast<std::size_t>(options.max_background_samples)));

  std::vector<PixelSample> samples = marker_pixels;
  samples.insert(samples.end(), annulus_pixels.begin(), annulus_pixels.end());
  samples.insert(samples.end(), random_pixels.begin(), random_pixels.end());
  const double n_marker = static_cast<double>(marker_pixels.size());
  const double n_background = static_cast<double>(samples.size()) - n_marker;
  // Class balance: both classes weigh as much in total, so a small marker is not drowned by
  // its surroundings.
  const double w_marker = n_background > 0 ? 0.5 / n_marker : 1.0 / n_marker;
  const double w_background = n_background > 0 ? 0.5 / n_background : 0.0;

  // Start from the robust percentile estimate: it decides whether the marker is gray (its
  // hue range is then the full circle) and puts the box near the data so the fit converges.
  std::vector<cv::Mat> frame_list(frames.begin(), frames.end());
  bool gray_start = false;
  const HsvSignature start = internal::PercentileSignature(frame_list, circles, 0.95, &gray_start);
  const bool use_hue = !gray_frames && !(start.hue_min == 0 && start.hue_max == 179);
  const bool use_saturation = !gray_frames;

  double hue[2] = {0.0, 1000.0};
  if (use_hue) {
    const double lo = start.hue_min;
    double hi = start.hue_max;
    if (hi < lo) hi += 180.0;
    hue[0] = 0.5 * (lo + hi);
    hue[1] = std::max(2.0, 0.5 * (hi - lo));
  }
  double sv[4] = {static_cast<double>(start.sat_min), static_cast<double>(start.sat_max),
                  static_cast<double>(start.val_min), static_cast<double>(start.val_max)};
  if (!use_saturation) {
    sv[0] = kSvLow;
    sv[1] = kSvHigh;
  }

  HsvSignatureFit fit;
  fit.gray_marker = !use_hue;
  fit.marker_samples = static_cast<int>(n_marker);
  fit.background_samples = static_cast<int>(n_background);
  const double softness = options.edge_softness_dn;
  fit.initial_cost =
      MeanCrossEntropy(samples, hue, sv, softness, use_hue, use_saturation, w_marker, w_background);

  ceres::Problem problem;
  for (const PixelSample& p : samples) {
    auto* cost =
        new ceres::AutoDiffCostFunction<CrossEntropyResidual, 1, 2, 4>(new CrossEntropyResidual{
            p, p.marker ? w_marker : w_background, softness, use_hue, use_saturation});
    problem.AddResidualBlock(cost, nullptr, hue, sv);
  }
  if (use_hue) {
    problem.SetParameterLowerBound(hue, 1, 0.5);
    problem.SetParameterUpperBound(hue, 1, kFullHueHalfWidth + 5.0);
  } else {
    problem.SetParameterBlockConstant(hue);
  }
  for (int k = 0; k < 4; ++k) {
    problem.SetParameterLowerBound(sv, k, kSvLow);
    problem.SetParameterUpperBound(sv, k, kSvHigh);
  }
  if (!use_saturation) {
    // Gray frames carry no saturation; only the V window is learned.
    problem.SetManifold(sv, new ceres::SubsetManifold(4, {0, 1}));
  }
  ceres::Solver::Options solver_options;
  solver_options.max_num_iterations = options.max_iterations;
  solver_options.linear_solver_type = ceres::DENSE_QR;
  solver_options.num_threads = 1;
  ceres::Solver::Summary summary;
  ceres::Solve(solver_options, &problem, &summary);
  fit.iterations = static_cast<int>(summary.iterations.size());
  fit.final_cost =
      MeanCrossEntropy(samples, hue, sv, softness, use_hue, use_saturation, w_marker, w_background);

  // Harden: each soft edge's 50 % point becomes an inclusive integer bound.
  HsvSignature& sig = fit.signature;
  if (use_hue && hue[1] < kFullHueHalfWidth - 0.5) {
    auto wrap = [](long h) { return static_cast<int>(((h % 180) + 180) % 180); };
    sig.hue_min = wrap(std::lround(hue[0] - hue[1]));
    sig.hue_max = wrap(std::lround(hue[0] + hue[1]));
  } else {
    sig.hue_min = 0;
    sig.hue_max = 179;
  }
  sig.sat_min = use_saturation ? ClampDn(sv[0]) : 0;
  sig.sat_max = use_saturation ? ClampDn(sv[1]) : 255;
  sig.val_min = ClampDn(sv[2]);
  sig.val_max = ClampDn(sv[3]);
  if (sig.sat_min > sig.sat_max) std::swap(sig.sat_min, sig.sat_max);
  if (sig.val_min > sig.val_max) std::swap(sig.val_min, sig.val_max);
  sig.Validate();
  fit.reference_error_rate = BalancedErrorRate(samples, reference, gray_frames);
  fit.fitted_error_rate = BalancedErrorRate(samples, sig, gray_frames);
  return fit;
}

}  // namespace sphere
