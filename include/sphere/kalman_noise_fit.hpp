// Learning the Kalman filter's noise from measured trajectories (issue 8, part 3).
//
// The process noise (white-acceleration spectral densities of centre and radius) and the
// measurement noise (1-sigma of a detected centre and radius) are found by maximum likelihood of
// the innovations (the prediction-error decomposition of the likelihood, Harvey 1989; Mehra
// 1970): every evaluation runs sphere::KalmanFilter over every track and sums
// -0.5 (y^T S^-1 y + log det 2 pi S). Ceres minimises that with respect to the logarithms of
// the four noises (positivity for free, and the scales differ by orders of magnitude), with a
// line-search L-BFGS on central-difference gradients, because the filter recursion is not
// written for automatic differentiation.
#pragma once

#include <vector>

#include "sphere/kalman_filter.hpp"
#include "sphere/types.hpp"

namespace sphere {

// One marker's measured circles in time order (gaps allowed: the filter predicts over them).
struct MeasuredTrack {
  std::vector<double> times_s;  // s, strictly increasing
  std::vector<Circle> circles;  // px, one per time
};

struct KalmanNoiseFitOptions {
  int burn_in_updates = 3;   // innovations skipped at each track start (velocity unknown), 0..100
  int max_iterations = 100;  // L-BFGS iterations, 1..10000
  // Starting point (and the initial-velocity sigmas, which are not fitted): the filter options
  // and measurement sigmas (px, > 0).
  KalmanFilter::Options start_filter;
  double start_position_sigma_px = 0.5;
  double start_radius_sigma_px = 0.5;
  // Throws std::invalid_argument naming the field, its value and the rule.
  void Validate() const;
};

struct KalmanNoiseFit {
  double position_accel_psd = 0;  // px^2/s^3
  double radius_accel_psd = 0;    // px^2/s^3
  double position_sigma_px = 0;   // px, measurement noise of cx and cy
  double radius_sigma_px = 0;     // px, measurement noise of r
  double initial_nll = 0;         // mean negative log-likelihood per innovation, at the start
  double final_nll = 0;           // and at the optimum
  int innovations = 0;            // innovations in the likelihood
  int iterations = 0;             // L-BFGS iterations
  bool converged = false;
};

// Throws std::invalid_argument for invalid options, a track whose sizes differ or whose times
// do not increase, or fewer than 10 usable innovations in all.
KalmanNoiseFit FitKalmanNoise(const std::vector<MeasuredTrack>& tracks,
                              const KalmanNoiseFitOptions& options = {});

// Mean negative log-likelihood per innovation of `tracks` under the given noises (the objective
// above); +inf when the filter fails.
double InnovationNegativeLogLikelihood(const std::vector<MeasuredTrack>& tracks,
                                       const KalmanFilter::Options& filter,
                                       double position_sigma_px, double radius_sigma_px,
                                       int burn_in_updates, int* innovations = nullptr);

}  // namespace sphere
