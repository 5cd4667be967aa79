// Rauch-Tung-Striebel fixed-interval smoother for KalmanFilter runs (Rauch, Tung & Striebel
// 1965): records the predicted and filtered moments of every step, then runs backwards once.
#pragma once

#include <vector>

#include "sphere/kalman_filter.hpp"

namespace sphere {

class RtsSmoother {
 public:
  using State = KalmanFilter::State;
  using Covariance = KalmanFilter::Covariance;
  using Transition = KalmanFilter::Transition;

  struct Step {
    double time_s = 0.0;
    bool segment_start = false;                      // Init: no dynamics link to the previous step
    Transition transition = Transition::Identity();  // F from the previous step to this one
    State predicted = State::Zero();
    Covariance predicted_covariance = Covariance::Identity();
    State filtered = State::Zero();
    Covariance filtered_covariance = Covariance::Identity();
  };

  // Forgets every recorded step (keeps the capacity).
  void Reset() { steps_.clear(); }
  // Reserves room for `steps` so recording allocates nothing in steady state.
  void Reserve(std::size_t steps) { steps_.reserve(steps); }
  // Appends a step. A segment start (a KalmanFilter::Init) is smoothed independently of what
  // came before it, so a re-acquired track does not pull on the old one.
  void AddStep(double time_s, bool segment_start, const Transition& transition,
               const State& predicted, const Covariance& predicted_covariance,
               const State& filtered, const Covariance& filtered_covariance);
  // Replaces the filtered moments of the last step (a measurement update after its predict).
  void UpdateLastFiltered(const State& filtered, const Covariance& filtered_covariance);
  // Replaces the predicted (and, no update having followed, filtered) covariance of the last
  // step: the filter redid its process noise (KalmanFilter::RaiseToManoeuvreNoise).
  void UpdateLastPredictedCovariance(const Covariance& predicted_covariance);

  std::size_t size() const { return steps_.size(); }
  const std::vector<Step>& steps() const { return steps_; }

  // Smoothed states, one per recorded step, in order.
  std::vector<State> Smooth() const;
  // Smoothed states and covariances (either pointer may be null).
  void Smooth(std::vector<State>* states, std::vector<Covariance>* covariances) const;

 private:
  std::vector<Step> steps_;
};

}  // namespace sphere
