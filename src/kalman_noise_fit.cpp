#include "sphere/kalman_noise_fit.hpp"

#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

#include <ceres/ceres.h>

namespace sphere {
namespace {

template <typename T>
std::string Describe(const char* field, T value, const char* rule) {
  std::ostringstream s;
  s << "KalmanNoiseFitOptions::" << field << " = " << value << " is invalid: it must be " << rule
    << ".";
  return s.str();
}

// Far outside any plausible noise: the optimiser is kept out of regions where the filter's
// matrices lose precision.
constexpr double kMinLog = -12.0, kMaxLog = 30.0;

struct NegativeLogLikelihood {
  const std::vector<MeasuredTrack>* tracks;
  KalmanFilter::Options base;
  int burn_in;
  bool operator()(const double* log_params, double* cost) const {
    for (int k = 0; k < 4; ++k) {
      if (!(log_params[k] > kMinLog && log_params[k] < kMaxLog)) return false;
    }
    KalmanFilter::Options o = base;
    o.position_accel_psd = std::exp(log_params[0]);
    o.radius_accel_psd = std::exp(log_params[1]);
    *cost = InnovationNegativeLogLikelihood(*tracks, o, std::exp(log_params[2]),
                                            std::exp(log_params[3]), burn_in);
    return std::isfinite(*cost);
  }
};

}  // namespace

void KalmanNoiseFitOptions::Validate() const {
  if (burn_in_updates < 0 || burn_in_updates > 100)
    throw std::invalid_argument(Describe("burn_in_updates", burn_in_updates, "in 0..100"));
  if (max_iterations < 1 || max_iterations > 10000)
    throw std::invalid_argument(Describe("max_iterations", max_iterations, "in 1..10000"));
  start_filter.Validate();
  if (!(start_position_sigma_px > 0))
    throw std::invalid_argument(
        Describe("start_position_sigma_px", start_position_sigma_px, "> 0 px"));
  if (!(start_radius_sigma_px > 0))
    throw std::invalid_argument(Describe("start_radius_sigma_px", start_radius_sigma_px, "> 0 px"));
}

double InnovationNegativeLogLikelihood(const std::vector<MeasuredTrack>& tracks,
                                       const KalmanFilter::Options& filter,
                                       double position_sigma_px, double radius_sigma_px,
                                       int burn_in_updates, int* innovations) {
  KalmanFilter kf(filter);
  double nll = 0;
  int count = 0;
  for (const MeasuredTrack& track : tracks) {
    if (track.circles.size() < 2) continue;
    CircleMeasurement m;
    m.position_sigma_px = position_sigma_px;
    m.radius_sigma_px = radius_sigma_px;
    m.circle = track.circles[0];
    kf.Init(m, track.times_s[0]);
    for (std::size_t k = 1; k < track.circles.size(); ++k) {
      kf.Predict(track.times_s[k]);
      m.circle = track.circles[k];
      kf.Update(m);
      if (static_cast<int>(k) > burn_in_updates) {
        nll -= kf.LastUpdateLogLikelihood();
        ++count;
      }
    }
  }
  if (innovations != nullptr) *innovations = count;
  if (count == 0) return std::numeric_limits<double>::infinity();
  return nll / count;
}

KalmanNoiseFit FitKalmanNoise(const std::vector<MeasuredTrack>& tracks,
                              const KalmanNoiseFitOptions& options) {
  options.Validate();
  for (std::size_t t = 0; t < tracks.size(); ++t) {
    const MeasuredTrack& track = tracks[t];
    if (track.times_s.size() != track.circles.size()) {
      throw std::invalid_argument("FitKalmanNoise: track " + std::to_string(t) + " has " +
                                  std::to_string(track.times_s.size()) + " times but " +
                                  std::to_string(track.circles.size()) + " circles.");
    }
    for (std::size_t k = 1; k < track.times_s.size(); ++k) {
      if (!(track.times_s[k] > track.times_s[k - 1])) {
        throw std::invalid_argument("FitKalmanNoise: track " + std::to_string(t) + ": time " +
                                    std::to_string(track.times_s[k]) + " s at " +
                                    std::to_string(k) + " does not follow " +
                                    std::to_string(track.times_s[k - 1]) + " s.");
      }
    }
  }
  KalmanNoiseFit fit;
  constexpr int kMinInnovations = 10;
  fit.initial_nll = InnovationNegativeLogLikelihood(
      tracks, options.start_filter, options.start_position_sigma_px, options.start_radius_sigma_px,
      options.burn_in_updates, &fit.innovations);
  if (fit.innovations < kMinInnovations) {
    throw std::invalid_argument("FitKalmanNoise: only " + std::to_string(fit.innovations) +
                                " innovations after burn-in; at least " +
                                std::to_string(kMinInnovations) + " are needed.");
  }
  double log_params[4] = {std::log(options.start_filter.position_accel_psd),
                          std::log(options.start_filter.radius_accel_psd),
                          std::log(options.start_position_sigma_px),
                          std::log(options.start_radius_sigma_px)};
  ceres::NumericDiffOptions diff_options;
  diff_options.relative_step_size = 1e-5;
  ceres::GradientProblem problem(
      new ceres::NumericDiffFirstOrderFunction<NegativeLogLikelihood, ceres::CENTRAL, 4>(
          new NegativeLogLikelihood{&tracks, options.start_filter, options.burn_in_updates},
          ceres::TAKE_OWNERSHIP, diff_options));
  ceres::GradientProblemSolver::Options solver_options;
  solver_options.max_num_iterations = options.max_iterations;
  solver_options.line_search_direction_type = ceres::LBFGS;
  solver_options.function_tolerance = 1e-10;
  solver_options.gradient_tolerance = 1e-9;
  ceres::GradientProblemSolver::Summary summary;
  ceres::Solve(solver_options, problem, log_params, &summary);
  fit.iterations = static_cast<int>(summary.iterations.size());
  fit.converged = summary.termination_type == ceres::CONVERGENCE;
  fit.position_accel_psd = std::exp(log_params[0]);
  fit.radius_accel_psd = std::exp(log_params[1]);
  fit.position_sigma_px = std::exp(log_params[2]);
  fit.radius_sigma_px = std::exp(log_params[3]);
  fit.final_nll = summary.final_cost;
  return fit;
}

}  // namespace sphere
