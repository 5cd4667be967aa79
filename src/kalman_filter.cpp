#include "sphere/kalman_filter.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "sphere/rts_smoother.hpp"

namespace sphere {
namespace {

// State indices: the three (position, velocity) pairs that share one 1-D model.
constexpr int kX = 0, kY = 1, kVx = 2, kVy = 3, kR = 4, kVr = 5;

// Mean of a chi^2 with 2 dof: the position NIS of a filter whose covariance is right.
constexpr double kExpectedPositionNis = 2.0;
// Average position NIS above which the process noise is raised: ~the 87 % quantile of chi^2
// with 2 dof, which a consistent filter's fading average seldom passes.
constexpr double kRaisePositionNis = 4.0;
// Bounds of one update's change of the process-noise scale.
constexpr double kMinScaleStep = 0.5, kMaxScaleStep = 4.0;

void RequirePositive(const char* field, double value) {
  if (!(value > 0.0) || !std::isfinite(value)) {
    std::ostringstream msg;
    msg << "KalmanFilter::Options::" << field << " is " << value << "; it must be finite and > 0";
    throw std::invalid_argument(msg.str());
  }
}

void RequireMeasurement(const CircleMeasurement& m) {
  // A bad measurement would poison the state forever; it is a programmer error upstream.
  assert(std::isfinite(m.circle.cx) && std::isfinite(m.circle.cy) && std::isfinite(m.circle.r));
  assert(m.position_sigma_px > 0.0 && m.radius_sigma_px > 0.0);
  (void)m;
}

Eigen::Matrix<double, 3, 6> MeasurementMatrix() {
  Eigen::Matrix<double, 3, 6> h = Eigen::Matrix<double, 3, 6>::Zero();
  h(0, kX) = 1.0;
  h(1, kY) = 1.0;
  h(2, kR) = 1.0;
  return h;
}

// Regularised lower incomplete gamma P(a, x) by its power series, which converges for every x;
// the gate only needs a handful of evaluations at construction.
double LowerRegularizedGamma(double a, double x) {
  if (x <= 0.0) return 0.0;
  double term = 1.0 / a;
  double sum = term;
  for (int n = 1; n < 2000; ++n) {
    term *= x / (a + n);
    sum += term;
    if (term < sum * 1e-16) break;
  }
  return std::exp(-x + a * std::log(x) - std::lgamma(a)) * sum;
}

}  // namespace

double ChiSquaredQuantile(int dof, double probability) {
  if (dof < 1 || dof > 10 || !(probability > 0.0 && probability < 1.0)) {
    throw std::invalid_argument("ChiSquaredQuantile needs dof in 1..10 and probability in (0, 1)");
  }
  const double a = 0.5 * dof;
  double lo = 0.0, hi = 1.0;
  while (LowerRegularizedGamma(a, 0.5 * hi) < probability) hi *= 2.0;
  for (int i = 0; i < 200 && hi - lo > 1e-12 * hi; ++i) {
    const double mid = 0.5 * (lo + hi);
    (LowerRegularizedGamma(a, 0.5 * mid) < probability ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

void KalmanFilter::Options::Validate() const {
  RequirePositive("position_accel_psd", position_accel_psd);
  RequirePositive("radius_accel_psd", radius_accel_psd);
  RequirePositive("initial_velocity_sigma_px_s", initial_velocity_sigma_px_s);
  RequirePositive("initial_radius_velocity_sigma_px_s", initial_radius_velocity_sigma_px_s);
  if (!(max_accel_psd_scale >= 1.0) || !std::isfinite(max_accel_psd_scale)) {
    std::ostringstream msg;
    msg << "KalmanFilter::Options::max_accel_psd_scale is " << max_accel_psd_scale
        << "; it must be finite and >= 1";
    throw std::invalid_argument(msg.str());
  }
  if (!(nis_fading_weight > 0.0 && nis_fading_weight <= 1.0)) {
    std::ostringstream msg;
    msg << "KalmanFilter::Options::nis_fading_weight is " << nis_fading_weight
        << "; it must lie in (0, 1]";
    throw std::invalid_argument(msg.str());
  }
  if (!(gate_probability > 0.0 && gate_probability < 1.0)) {
    std::ostringstream msg;
    msg << "KalmanFilter::Options::gate_probability is " << gate_probability
        << "; it must lie in (0, 1)";
    throw std::invalid_argument(msg.str());
  }
}

KalmanFilter::KalmanFilter(const Options& options) : options_(options) {
  options_.Validate();
  gate_threshold_ = ChiSquaredQuantile(3, options_.gate_probability);
}

KalmanFilter::Transition KalmanFilter::TransitionFor(double dt_s) {
  Transition f = Transition::Identity();
  f(kX, kVx) = dt_s;
  f(kY, kVy) = dt_s;
  f(kR, kVr) = dt_s;
  return f;
}

KalmanFilter::Covariance KalmanFilter::ProcessNoiseFor(double dt_s) const {
  // Continuous white acceleration integrated over dt: q [dt^3/3, dt^2/2; dt^2/2, dt] per axis
  // (Bar-Shalom, Li & Kirubarajan 2001, section 6.2.2).
  const double dt2 = dt_s * dt_s;
  const double pp = dt2 * dt_s / 3.0, pv = dt2 / 2.0, vv = dt_s;
  Covariance q = Covariance::Zero();
  const int pos[3] = {kX, kY, kR};
  const int vel[3] = {kVx, kVy, kVr};
  for (int axis = 0; axis < 3; ++axis) {
    const double psd =
        axis < 2 ? options_.position_accel_psd * accel_psd_scale_ : options_.radius_accel_psd;
    q(pos[axis], pos[axis]) = psd * pp;
    q(pos[axis], vel[axis]) = psd * pv;
    q(vel[axis], pos[axis]) = psd * pv;
    q(vel[axis], vel[axis]) = psd * vv;
  }
  return q;
}

void KalmanFilter::Init(const CircleMeasurement& first, double time_s) {
  RequireMeasurement(first);
  if (!std::isfinite(time_s)) {
    throw std::invalid_argument("KalmanFilter::Init: time_s must be finite");
  }
  x_ << first.circle.cx, first.circle.cy, 0.0, 0.0, first.circle.r, 0.0;
  p_.setZero();
  const double pos_var = first.position_sigma_px * first.position_sigma_px;
  const double vel_var =
      options_.initial_velocity_sigma_px_s * options_.initial_velocity_sigma_px_s;
  p_(kX, kX) = pos_var;
  p_(kY, kY) = pos_var;
  p_(kVx, kVx) = vel_var;
  p_(kVy, kVy) = vel_var;
  p_(kR, kR) = first.radius_sigma_px * first.radius_sigma_px;
  p_(kVr, kVr) =
      options_.initial_radius_velocity_sigma_px_s * options_.initial_radius_velocity_sigma_px_s;
  time_s_ = time_s;
  last_update_time_s_ = time_s;
  accel_psd_scale_ = 1.0;
  mean_position_nis_ = kExpectedPositionNis;
  initialized_ = true;
  last_innovation_.setZero();
  last_s_.setIdentity();
  if (recorder_ != nullptr) {
    recorder_->AddStep(time_s_, true, Transition::Identity(), x_, p_, x_, p_);
  }
}

void KalmanFilter::Predict(double time_s) { Predict(time_s, Eigen::Vector2d::Zero()); }

void KalmanFilter::Predict(double time_s, const Eigen::Vector2d& accel_px_s2) {
  assert(initialized_ && "KalmanFilter::Predict before Init");
  const double dt_s = time_s - time_s_;
  if (!(dt_s > 0.0) || !std::isfinite(dt_s)) {
    std::ostringstream msg;
    msg << "KalmanFilter::Predict: dt = " << dt_s << " s (from " << time_s_ << " s to " << time_s
        << " s); timestamps must increase strictly and be finite";
    throw std::invalid_argument(msg.str());
  }
  const Transition f = TransitionFor(dt_s);
  x_ = f * x_;
  x_(kX) += 0.5 * accel_px_s2.x() * dt_s * dt_s;
  x_(kY) += 0.5 * accel_px_s2.y() * dt_s * dt_s;
  x_(kVx) += accel_px_s2.x() * dt_s;
  x_(kVy) += accel_px_s2.y() * dt_s;
  p_ = f * p_ * f.transpose() + ProcessNoiseFor(dt_s);
  time_s_ = time_s;
  last_predict_dt_s_ = dt_s;
  if (recorder_ != nullptr) recorder_->AddStep(time_s_, false, f, x_, p_, x_, p_);
}

namespace {
struct InnovationTerms {
  KalmanFilter::Innovation y;
  KalmanFilter::InnovationCovariance s;
};

InnovationTerms Innovate(const KalmanFilter::State& x, const KalmanFilter::Covariance& p,
                         const CircleMeasurement& m) {
  InnovationTerms t;
  t.y << m.circle.cx - x(kX), m.circle.cy - x(kY), m.circle.r - x(kR);
  const int idx[3] = {kX, kY, kR};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) t.s(i, j) = p(idx[i], idx[j]);
  }
  const double pos_var = m.position_sigma_px * m.position_sigma_px;
  t.s(0, 0) += pos_var;
  t.s(1, 1) += pos_var;
  t.s(2, 2) += m.radius_sigma_px * m.radius_sigma_px;
  return t;
}
}  // namespace

double KalmanFilter::MahalanobisSquared(const CircleMeasurement& m) const {
  RequireMeasurement(m);
  const InnovationTerms t = Innovate(x_, p_, m);
  return t.y.dot(t.s.llt().solve(t.y));
}

bool KalmanFilter::Gate(const CircleMeasurement& m) const {
  return MahalanobisSquared(m) <= gate_threshold_;
}

void KalmanFilter::Update(const CircleMeasurement& m, bool adapt_noise) {
  assert(initialized_ && "KalmanFilter::Update before Init");
  RequireMeasurement(m);
  const InnovationTerms t = Innovate(x_, p_, m);
  const Eigen::Matrix<double, 3, 6> h = MeasurementMatrix();
  // K = P H^T S^-1, computed as (S^-1 H P)^T with S symmetric.
  const Eigen::Matrix<double, 6, 3> pht = p_ * h.transpose();
  const Eigen::Matrix<double, 6, 3> k = t.s.llt().solve(pht.transpose()).transpose();
  x_ += k * t.y;
  Eigen::Matrix<double, 3, 3> r = Eigen::Matrix<double, 3, 3>::Zero();
  r(0, 0) = r(1, 1) = m.position_sigma_px * m.position_sigma_px;
  r(2, 2) = m.radius_sigma_px * m.radius_sigma_px;
  const Covariance i_kh = Covariance::Identity() - k * h;
  p_ = i_kh * p_ * i_kh.transpose() + k * r * k.transpose();
  p_ = 0.5 * (p_ + p_.transpose());
  last_innovation_ = t.y;
  last_s_ = t.s;
  last_update_time_s_ = time_s_;
  last_predict_dt_s_ = 0.0;
  if (adapt_noise) AdaptProcessNoise(t.y, t.s);
  if (recorder_ != nullptr) recorder_->UpdateLastFiltered(x_, p_);
}

void KalmanFilter::AdaptProcessNoise(const Innovation& y, const InnovationCovariance& s) {
  if (!(options_.max_accel_psd_scale > 1.0)) return;
  const Eigen::Vector2d y_position = y.head<2>();
  const Eigen::Matrix2d s_position = s.topLeftCorner<2, 2>();
  const double nis = y_position.dot(s_position.llt().solve(y_position));
  const double w = options_.nis_fading_weight;
  mean_position_nis_ = (1.0 - w) * mean_position_nis_ + w * nis;
  // Multiplicative step toward the scale at which the average NIS equals its expectation
  // under a consistent filter. The step is bounded so one outlier (a poor fit) cannot blow
  // the gate open and one lucky small innovation cannot close it in the middle of a turn.
  // Up only past kRaisePositionNis: on smooth motion the average NIS wanders above 2 by
  // chance, and every raise lets more measurement noise through to the output.
  const double ratio = mean_position_nis_ / kExpectedPositionNis;
  double step = 1.0;
  if (mean_position_nis_ > kRaisePositionNis) {
    step = std::min(ratio, kMaxScaleStep);
  } else if (ratio < 1.0) {
    step = std::max(ratio, kMinScaleStep);
  }
  accel_psd_scale_ = std::clamp(accel_psd_scale_ * step, 1.0, options_.max_accel_psd_scale);
}

bool KalmanFilter::RaiseToManoeuvreNoise() {
  if (!(last_predict_dt_s_ > 0.0) || !(accel_psd_scale_ < options_.max_accel_psd_scale))
    return false;
  // The process noise is linear in the scale: the step's extra share is added on top.
  const double old_scale = accel_psd_scale_;
  accel_psd_scale_ = 1.0;
  const Covariance unit = ProcessNoiseFor(last_predict_dt_s_);
  accel_psd_scale_ = options_.max_accel_psd_scale;
  Covariance extra = (accel_psd_scale_ - old_scale) * unit;
  // The radius block does not scale (ProcessNoiseFor's radius density is fixed).
  extra.row(kR).setZero();
  extra.col(kR).setZero();
  extra.row(kVr).setZero();
  extra.col(kVr).setZero();
  p_ += extra;
  mean_position_nis_ = std::max(mean_position_nis_, kRaisePositionNis);
  if (recorder_ != nullptr) recorder_->UpdateLastPredictedCovariance(p_);
  return true;
}

void KalmanFilter::ResetRadius(double radius_px, double sigma_px) {
  assert(std::isfinite(radius_px) && sigma_px > 0.0);
  x_(kR) = radius_px;
  x_(kVr) = 0.0;
  p_.row(kR).setZero();
  p_.col(kR).setZero();
  p_.row(kVr).setZero();
  p_.col(kVr).setZero();
  p_(kR, kR) = sigma_px * sigma_px;
  p_(kVr, kVr) =
      options_.initial_radius_velocity_sigma_px_s * options_.initial_radius_velocity_sigma_px_s;
  if (recorder_ != nullptr) recorder_->UpdateLastFiltered(x_, p_);
}

void KalmanFilter::SetVelocity(const Eigen::Vector2d& velocity_px_s) {
  assert(velocity_px_s.allFinite());
  x_.segment<2>(kVx) = velocity_px_s;
  if (recorder_ != nullptr) recorder_->UpdateLastFiltered(x_, p_);
}

Circle KalmanFilter::circle() const { return Circle{x_(kX), x_(kY), x_(kR)}; }

double KalmanFilter::PositionSigmaPx() const {
  // Closed-form larger eigenvalue of the symmetric 2x2 block.
  const double a = p_(kX, kX), b = p_(kX, kY), d = p_(kY, kY);
  const double half_trace = 0.5 * (a + d);
  const double disc = std::sqrt(0.25 * (a - d) * (a - d) + b * b);
  return std::sqrt(std::max(0.0, half_trace + disc));
}

double KalmanFilter::LastUpdateLogLikelihood() const {
  const Eigen::LLT<InnovationCovariance> llt(last_s_);
  const double mahalanobis = last_innovation_.dot(llt.solve(last_innovation_));
  const InnovationCovariance l = llt.matrixL();
  const double log_det = 2.0 * (std::log(l(0, 0)) + std::log(l(1, 1)) + std::log(l(2, 2)));
  constexpr double kLog2Pi = 1.8378770664093453;
  return -0.5 * (mahalanobis + log_det + 3.0 * kLog2Pi);
}

KalmanFilter::KalmanFilter() : KalmanFilter(Options()) {}

}  // namespace sphere
