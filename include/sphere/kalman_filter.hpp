// Kalman filter for one marker's circle: constant velocity in x, y and radius, driven by white
// (continuous) acceleration noise, with a measurement noise given per measurement by the
// detector's quality. Fixed-size Eigen types: no heap allocation per step.
#pragma once

#include <Eigen/Core>

#include "sphere/types.hpp"

namespace sphere {

class RtsSmoother;

// One detection fed to the filter. The sigmas come from the detector's quality: a sharp, fully
// visible circle gets small sigmas, a blurred or half-occluded one larger sigmas.
struct CircleMeasurement {
  Circle circle;
  double position_sigma_px = 0.5;  // px, > 0: 1-sigma noise of cx and cy
  double radius_sigma_px = 0.5;    // px, > 0: 1-sigma noise of r
};

class KalmanFilter {
 public:
  // [x, y, vx, vy, r, vr] in px and px/s.
  using State = Eigen::Matrix<double, 6, 1>;
  using Covariance = Eigen::Matrix<double, 6, 6>;
  using Transition = Eigen::Matrix<double, 6, 6>;
  using Innovation = Eigen::Matrix<double, 3, 1>;
  using InnovationCovariance = Eigen::Matrix<double, 3, 3>;

  struct Options {
    // px^2/s^3, > 0: spectral density of the white acceleration of the centre. 4e6 gives a
    // 1-sigma velocity change of sqrt(q * dt) = 129 px/s per 240 fps frame, i.e. accelerations
    // of ~3e4 px/s^2 (a wrist swinging at ~15 m/s^2 seen at ~2000 px/m) stay within 1 sigma.
    double position_accel_psd = 4.0e6;
    // px^2/s^3, > 0: spectral density of the radius's acceleration. Depth changes far more
    // slowly than lateral motion in image terms: 2.5e4 allows ~10 px/s of radius-velocity change
    // per frame (7 px -> 42 px within a second stays well inside 3 sigma).
    double radius_accel_psd = 2.5e4;
    // px/s, > 0: 1-sigma of the unknown centre velocity at Init (a marker at rest or moving at
    // up to ~2000 px/s, i.e. ~8 px per 240 fps frame).
    double initial_velocity_sigma_px_s = 1000.0;
    // px/s, > 0: 1-sigma of the unknown radius velocity at Init.
    double initial_radius_velocity_sigma_px_s = 50.0;
    // (0, 1): probability mass of the chi^2 (3 dof) gate on the innovation.
    double gate_probability = 0.999;
    // >= 1: manoeuvre adaptation (Bar-Shalom, Li & Kirubarajan 2001, section 11.2, adjustable
    // process noise). The centre's acceleration density is position_accel_psd times a scale in
    // [1, max_accel_psd_scale] that follows the normalised innovation squared (NIS) of the
    // position: a turn that the constant-velocity model cannot follow shows as innovations
    // larger than the covariance predicts, and the scale grows until they agree again; on
    // smooth motion it falls back to 1. A track starts at 1 (measured on the approach preset,
    // starting at the maximum let the first frames' noise into the output of a slow marker);
    // a caller that sees a manoeuvre the innovations cannot show (the measurement fell outside
    // the gate) raises it with RaiseToManoeuvreNoise. 1 = fixed process noise.
    double max_accel_psd_scale = 1.0;
    // (0, 1]: weight of the newest position NIS in the fading average that drives the scale
    // (0.3 remembers ~3 updates: a turn is followed within a few frames).
    double nis_fading_weight = 0.3;
    // Throws std::invalid_argument naming the first bad field, its value and the rule.
    void Validate() const;
  };

  // Default options (declared apart: a nested struct's default member initialisers are not
  // usable in a default argument inside the enclosing class).
  KalmanFilter();
  explicit KalmanFilter(const Options& options);

  // Starts a new track at `time_s` from one measurement; the velocities start at 0 with the
  // initial velocity sigmas. Starts a new segment in the recorder, if any.
  void Init(const CircleMeasurement& first, double time_s);
  // Predicts to `time_s` (coasting when no Update follows: the covariance keeps growing).
  // Throws std::invalid_argument when dt = time_s - last time is <= 0 or not finite.
  void Predict(double time_s);
  // Predict with a known acceleration of the centre over the step (a control input, px/s^2):
  // x += v dt + a dt^2 / 2, v += a dt. A marker on an arc (a wrist at the end of a swing)
  // accelerates towards the arc's centre by v^2 / R; a caller that knows the marker's turn
  // gives it here instead of leaving it all to the process noise.
  void Predict(double time_s, const Eigen::Vector2d& accel_px_s2);
  // Squared Mahalanobis distance of `m` to the current prediction (3 dof).
  double MahalanobisSquared(const CircleMeasurement& m) const;
  // True when MahalanobisSquared(m) is within the chi^2 gate of Options::gate_probability.
  bool Gate(const CircleMeasurement& m) const;
  // Corrects the current prediction with `m` (Joseph form, so the covariance stays symmetric
  // positive definite). Records the innovation for calibration and consistency tests.
  // `adapt_noise` = false keeps the process-noise scale as it is: a measurement the caller
  // knows to be biased (a partly hidden disc) must not be read as a manoeuvre.
  void Update(const CircleMeasurement& m, bool adapt_noise = true);

  bool initialized() const { return initialized_; }
  const Options& options() const { return options_; }
  const State& state() const { return x_; }
  const Covariance& covariance() const { return p_; }
  double time_s() const { return time_s_; }
  Circle circle() const;
  Eigen::Vector2d velocity_px_s() const { return x_.segment<2>(2); }
  // 1-sigma position uncertainty (sqrt of the larger eigenvalue of the 2x2 position block);
  // after Predict, that of the prediction: the engine sizes its search ROI with it.
  double PositionSigmaPx() const;
  // s since the last Update (or Init); grows while coasting.
  double TimeSinceUpdateS() const { return time_s_ - last_update_time_s_; }
  // chi^2 (3 dof) threshold used by Gate.
  double gate_threshold() const { return gate_threshold_; }
  // Current factor on position_accel_psd, in [1, max_accel_psd_scale] (see Options).
  double accel_psd_scale() const { return accel_psd_scale_; }
  // A manoeuvre detected outside the innovations (e.g. the marker's look found beyond the
  // gate): right after Predict, raises the scale to max_accel_psd_scale and redoes the last
  // prediction step's process noise at that level. Returns false (and changes nothing) when
  // the scale is already at its maximum or the last call was not Predict.
  bool RaiseToManoeuvreNoise();
  // Restarts the radius part of the state at `radius_px` (1-sigma `sigma_px` > 0) with zero
  // radius velocity, uncorrelated with the centre: after a gap, a caller that knows the
  // marker's whole size discards the radius velocity that partial discs (a marker going
  // behind something) left in the state, which would otherwise be extrapolated over the gap.
  void ResetRadius(double radius_px, double sigma_px);

  // Replaces the centre's velocity (px/s) with one known better from elsewhere, keeping the
  // covariance: when a coast starts, the velocity of the marker's last whole fit, before the
  // partial discs of it going behind something slid with the occluder's edge.
  void SetVelocity(const Eigen::Vector2d& velocity_px_s);

  // Innovation y = z - H x_pred and its covariance S = H P_pred H^T + R of the last Update:
  // the Gaussian log-likelihood of a track is the sum of -0.5 (y^T S^-1 y + log det 2 pi S).
  const Innovation& last_innovation() const { return last_innovation_; }
  const InnovationCovariance& last_innovation_covariance() const { return last_s_; }
  // -0.5 * (y^T S^-1 y + log det(2 pi S)) of the last Update.
  double LastUpdateLogLikelihood() const;

  // When set, every Init/Predict/Update is recorded into `smoother` (not owned; must outlive
  // the filter or be reset to nullptr) for an offline Rauch-Tung-Striebel pass.
  void set_recorder(RtsSmoother* smoother) { recorder_ = smoother; }

  // Transition and process noise over dt_s (exposed for the smoother and for calibration), at
  // the current accel_psd_scale().
  static Transition TransitionFor(double dt_s);
  Covariance ProcessNoiseFor(double dt_s) const;

 private:
  // After an Update: moves accel_psd_scale_ by the fading position NIS (Options).
  void AdaptProcessNoise(const Innovation& y, const InnovationCovariance& s);

  Options options_;
  double gate_threshold_ = 0.0;
  double accel_psd_scale_ = 1.0;
  double last_predict_dt_s_ = 0.0;  // dt of the last Predict; 0 once an Update followed
  double mean_position_nis_ = 2.0;  // fading average of the position NIS (2 dof)
  bool initialized_ = false;
  double time_s_ = 0.0;
  double last_update_time_s_ = 0.0;
  State x_ = State::Zero();
  Covariance p_ = Covariance::Identity();
  Innovation last_innovation_ = Innovation::Zero();
  InnovationCovariance last_s_ = InnovationCovariance::Identity();
  RtsSmoother* recorder_ = nullptr;
};

// Quantile of the chi^2 distribution with `dof` degrees of freedom (1..10) at `probability`
// in (0, 1), by bisection on the regularised incomplete gamma function.
double ChiSquaredQuantile(int dof, double probability);

}  // namespace sphere
