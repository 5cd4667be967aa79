#include "sphere/rts_smoother.hpp"

#include <cassert>

#include <Eigen/Cholesky>

namespace sphere {

void RtsSmoother::AddStep(double time_s, bool segment_start, const Transition& transition,
                          const State& predicted, const Covariance& predicted_covariance,
                          const State& filtered, const Covariance& filtered_covariance) {
  Step step;
  step.time_s = time_s;
  step.segment_start = segment_start || steps_.empty();
  step.transition = transition;
  step.predicted = predicted;
  step.predicted_covariance = predicted_covariance;
  step.filtered = filtered;
  step.filtered_covariance = filtered_covariance;
  steps_.push_back(step);
}

void RtsSmoother::UpdateLastFiltered(const State& filtered, const Covariance& filtered_covariance) {
  assert(!steps_.empty());
  steps_.back().filtered = filtered;
  steps_.back().filtered_covariance = filtered_covariance;
}

void RtsSmoother::UpdateLastPredictedCovariance(const Covariance& predicted_covariance) {
  assert(!steps_.empty());
  steps_.back().predicted_covariance = predicted_covariance;
  steps_.back().filtered_covariance = predicted_covariance;
}

std::vector<RtsSmoother::State> RtsSmoother::Smooth() const {
  std::vector<State> states;
  Smooth(&states, nullptr);
  return states;
}

void RtsSmoother::Smooth(std::vector<State>* states, std::vector<Covariance>* covariances) const {
  const std::size_t n = steps_.size();
  std::vector<State> xs(n);
  std::vector<Covariance> ps(n);
  for (std::size_t i = n; i-- > 0;) {
    const Step& step = steps_[i];
    const bool last_of_segment = i + 1 == n || steps_[i + 1].segment_start;
    if (last_of_segment) {
      xs[i] = step.filtered;
      ps[i] = step.filtered_covariance;
      continue;
    }
    const Step& next = steps_[i + 1];
    // Gain C = P_f F^T P_pred^-1, via a Cholesky solve of the symmetric predicted covariance.
    const Covariance pf_ft = step.filtered_covariance * next.transition.transpose();
    const Covariance gain = next.predicted_covariance.llt().solve(pf_ft.transpose()).transpose();
    xs[i] = step.filtered + gain * (xs[i + 1] - next.predicted);
    ps[i] = step.filtered_covariance +
            gain * (ps[i + 1] - next.predicted_covariance) * gain.transpose();
  }
  if (states != nullptr) *states = std::move(xs);
  if (covariances != nullptr) *covariances = std::move(ps);
}

}  // namespace sphere
