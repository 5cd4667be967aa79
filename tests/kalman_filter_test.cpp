// Kalman filter and RTS smoother: exactness without noise, statistical consistency (NEES)
// with noise, smoother gain, gating, no heap allocation per step, and bad input.
#include <cmath>
#include <cstdio>
#include <random>
#include <stdexcept>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <Eigen/Cholesky>

#include "sphere/kalman_filter.hpp"
#include "sphere/rts_smoother.hpp"

namespace sphere {
namespace {

constexpr double kFrameDtS = 1.0 / 240.0;
constexpr double kMaxNoiseFreeErrorPx = 1e-6;
constexpr double kMaxNoiseFreeVelocityErrorPxS = 1e-3;
// Share of time steps whose Monte-Carlo average NEES lies inside the two-sided 95 % chi^2
// bounds: 95 % expected for a consistent filter, 90 % leaves room for sampling noise.
constexpr double kMinShareInsideNeesBounds = 0.90;
constexpr int kMonteCarloRuns = 60;
constexpr int kStepsPerRun = 150;
constexpr double kOutlierSigmas = 10.0;

using State = KalmanFilter::State;
using Covariance = KalmanFilter::Covariance;

// Two-sided 95 % bounds of the average of `runs` chi^2(dof) samples, by the Wilson-Hilferty
// approximation (accurate to < 0.1 % for dof * runs in the hundreds).
std::pair<double, double> AverageChiSquaredBounds95(int dof, int runs) {
  const double k = static_cast<double>(dof) * runs;
  auto quantile = [k](double z) {
    const double a = 2.0 / (9.0 * k);
    return k * std::pow(1.0 - a + z * std::sqrt(a), 3.0);
  };
  return {quantile(-1.959964) / runs, quantile(1.959964) / runs};
}

// Simulates the filter's own model: state driven by white acceleration, measurements with
// Gaussian noise, so a correct filter is consistent by construction.
class Simulator {
 public:
  Simulator(const KalmanFilter& filter, double position_sigma_px, double radius_sigma_px,
            unsigned seed)
      : filter_(filter),
        position_sigma_px_(position_sigma_px),
        radius_sigma_px_(radius_sigma_px),
        rng_(seed) {}

  State InitialTruth() {
    State x;
    const auto& o = filter_.options();
    x << 400.0, 240.0, o.initial_velocity_sigma_px_s * normal_(rng_),
        o.initial_velocity_sigma_px_s * normal_(rng_), 20.0,
        o.initial_radius_velocity_sigma_px_s * normal_(rng_);
    return x;
  }
  State Propagate(const State& x, double dt_s) {
    const Covariance q = filter_.ProcessNoiseFor(dt_s);
    const Eigen::LLT<Covariance> llt(q);
    State w;
    for (int i = 0; i < 6; ++i) w(i) = normal_(rng_);
    return KalmanFilter::TransitionFor(dt_s) * x + llt.matrixL() * w;
  }
  CircleMeasurement Measure(const State& x) {
    CircleMeasurement m;
    m.circle =
        Circle{x(0) + position_sigma_px_ * normal_(rng_), x(1) + position_sigma_px_ * normal_(rng_),
               x(4) + radius_sigma_px_ * normal_(rng_)};
    m.position_sigma_px = position_sigma_px_;
    m.radius_sigma_px = radius_sigma_px_;
    return m;
  }

 private:
  const KalmanFilter& filter_;
  double position_sigma_px_, radius_sigma_px_;
  std::mt19937 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
};

double Nees(const State& truth, const State& estimate, const Covariance& p) {
  const State e = truth - estimate;
  return e.dot(p.llt().solve(e));
}

TEST(KalmanFilter, NoiseFreeConstantVelocityIsRecoveredExactly) {
  KalmanFilter filter;
  const double vx = 350.0, vy = -120.0, vr = 6.0;
  auto truth = [&](double t) { return Circle{100.0 + vx * t, 300.0 + vy * t, 10.0 + vr * t}; };
  filter.Init(CircleMeasurement{truth(0.0)}, 0.0);
  double t = 0.0;
  for (int i = 1; i <= 480; ++i) {
    t = i * kFrameDtS;
    filter.Predict(t);
    filter.Update(CircleMeasurement{truth(t)});
  }
  const Circle expected = truth(t);
  EXPECT_NEAR(filter.circle().cx, expected.cx, kMaxNoiseFreeErrorPx);
  EXPECT_NEAR(filter.circle().cy, expected.cy, kMaxNoiseFreeErrorPx);
  EXPECT_NEAR(filter.circle().r, expected.r, kMaxNoiseFreeErrorPx);
  EXPECT_NEAR(filter.velocity_px_s().x(), vx, kMaxNoiseFreeVelocityErrorPxS);
  EXPECT_NEAR(filter.velocity_px_s().y(), vy, kMaxNoiseFreeVelocityErrorPxS);
  EXPECT_NEAR(filter.state()(5), vr, kMaxNoiseFreeVelocityErrorPxS);
  // Coasting on a perfect track predicts the truth exactly too.
  filter.Predict(t + 10 * kFrameDtS);
  EXPECT_NEAR(filter.circle().cx, truth(t + 10 * kFrameDtS).cx, kMaxNoiseFreeErrorPx);
}

// Runs the Monte-Carlo NEES test with the given frame gaps (1 = every frame).
double ShareOfStepsInsideNeesBounds(const std::vector<int>& gaps, unsigned seed,
                                    double* mean_nees) {
  KalmanFilter filter;
  Simulator sim(filter, 0.4, 0.3, seed);
  std::vector<double> nees_sum(kStepsPerRun, 0.0);
  for (int run = 0; run < kMonteCarloRuns; ++run) {
    State x = sim.InitialTruth();
    double t = 0.0;
    // Init from a measurement of the truth: the filter's prior is then exactly the truth's
    // distribution (position from the measurement, velocities around zero).
    filter.Init(sim.Measure(x), t);
    for (int k = 0; k < kStepsPerRun; ++k) {
      const double dt = gaps[static_cast<std::size_t>(k) % gaps.size()] * kFrameDtS;
      t += dt;
      x = sim.Propagate(x, dt);
      filter.Predict(t);
      filter.Update(sim.Measure(x));
      nees_sum[static_cast<std::size_t>(k)] += Nees(x, filter.state(), filter.covariance());
    }
  }
  const auto [lo, hi] = AverageChiSquaredBounds95(6, kMonteCarloRuns);
  int inside = 0;
  double total = 0.0;
  for (double s : nees_sum) {
    const double avg = s / kMonteCarloRuns;
    inside += (avg >= lo && avg <= hi) ? 1 : 0;
    total += avg;
  }
  *mean_nees = total / kStepsPerRun;
  std::printf("NEES bounds [%.3f, %.3f], mean %.3f, share inside %.3f\n", lo, hi, *mean_nees,
              static_cast<double>(inside) / kStepsPerRun);
  return static_cast<double>(inside) / kStepsPerRun;
}

TEST(KalmanFilter, NeesLiesWithinChiSquaredBounds) {
  double mean_nees = 0.0;
  EXPECT_GE(ShareOfStepsInsideNeesBounds({1}, 7, &mean_nees), kMinShareInsideNeesBounds);
  const auto [lo, hi] = AverageChiSquaredBounds95(6, kMonteCarloRuns);
  EXPECT_GE(mean_nees, lo);
  EXPECT_LE(mean_nees, hi);
}

TEST(KalmanFilter, DroppedFramesKeepTheFilterConsistent) {
  // Irregular timestamps: 1, 2, 1, 4, 1, 1, 3 frame intervals (dropped frames).
  double mean_nees = 0.0;
  EXPECT_GE(ShareOfStepsInsideNeesBounds({1, 2, 1, 4, 1, 1, 3}, 11, &mean_nees),
            kMinShareInsideNeesBounds);
}

TEST(KalmanFilter, CoastingGrowsTheUncertainty) {
  KalmanFilter filter;
  filter.Init(CircleMeasurement{Circle{50, 50, 10}}, 0.0);
  double previous_sigma = filter.PositionSigmaPx();
  for (int i = 1; i <= 20; ++i) {
    filter.Predict(i * kFrameDtS);
    EXPECT_GT(filter.PositionSigmaPx(), previous_sigma);
    previous_sigma = filter.PositionSigmaPx();
  }
  EXPECT_NEAR(filter.TimeSinceUpdateS(), 20 * kFrameDtS, 1e-12);
  filter.Update(CircleMeasurement{Circle{50, 50, 10}});
  EXPECT_EQ(filter.TimeSinceUpdateS(), 0.0);
  EXPECT_LT(filter.PositionSigmaPx(), previous_sigma);
}

// A known acceleration (Engine: a fast marker's turn) is a control input: the noise-free
// state follows x + v dt + a dt^2 / 2, v + a dt, and the covariance is the same as without it.
TEST(KalmanFilter, AccelerationInputMovesThePredictionAlongTheParabola) {
  KalmanFilter with_input, without_input;
  const CircleMeasurement first{Circle{50, 60, 10}};
  with_input.Init(first, 0.0);
  without_input.Init(first, 0.0);
  const Eigen::Vector2d accel_px_s2(2.0e5, -1.0e5);
  with_input.Predict(kFrameDtS, accel_px_s2);
  without_input.Predict(kFrameDtS);
  const double half_dt2 = 0.5 * kFrameDtS * kFrameDtS;
  EXPECT_NEAR(with_input.circle().cx, 50 + accel_px_s2.x() * half_dt2, kMaxNoiseFreeErrorPx);
  EXPECT_NEAR(with_input.circle().cy, 60 + accel_px_s2.y() * half_dt2, kMaxNoiseFreeErrorPx);
  EXPECT_NEAR(with_input.velocity_px_s().x(), accel_px_s2.x() * kFrameDtS,
              kMaxNoiseFreeVelocityErrorPxS);
  EXPECT_NEAR(with_input.velocity_px_s().y(), accel_px_s2.y() * kFrameDtS,
              kMaxNoiseFreeVelocityErrorPxS);
  EXPECT_TRUE(with_input.covariance().isApprox(without_input.covariance()));
}

// After a gap the engine restarts the radius at the marker's whole-disc size: the radius and
// its velocity are replaced, decorrelated from the centre, and the centre is left as it was.
TEST(KalmanFilter, ResetRadiusRestartsOnlyTheRadius) {
  KalmanFilter filter;
  filter.Init(CircleMeasurement{Circle{50, 50, 10}}, 0.0);
  for (int i = 1; i <= 5; ++i) {
    filter.Predict(i * kFrameDtS);
    filter.Update(CircleMeasurement{Circle{50.0 + i, 50.0, 10.0 - 0.5 * i}});
  }
  const Eigen::Vector4d centre_before = filter.state().head<4>();
  const Eigen::Matrix4d centre_covariance_before = filter.covariance().topLeftCorner<4, 4>();
  ASSERT_LT(filter.state()(5), 0.0);  // the shrinking partial discs left a radius velocity
  constexpr double kWholeRadiusPx = 12.0, kRadiusSigmaPx = 0.5;
  filter.ResetRadius(kWholeRadiusPx, kRadiusSigmaPx);
  EXPECT_EQ(filter.circle().r, kWholeRadiusPx);
  EXPECT_EQ(filter.state()(5), 0.0);
  EXPECT_EQ(filter.covariance()(4, 4), kRadiusSigmaPx * kRadiusSigmaPx);
  EXPECT_TRUE(filter.state().head<4>() == centre_before);
  const Eigen::Matrix4d centre_covariance_after = filter.covariance().topLeftCorner<4, 4>();
  EXPECT_TRUE(centre_covariance_after == centre_covariance_before);
  const Eigen::Matrix<double, 4, 2> centre_radius_covariance =
      filter.covariance().block<4, 2>(0, 4);
  EXPECT_TRUE(centre_radius_covariance.isZero());
  // Still a valid covariance: the next update goes through.
  filter.Predict(6 * kFrameDtS);
  filter.Update(CircleMeasurement{Circle{56, 50, 12}});
  EXPECT_NEAR(filter.circle().r, kWholeRadiusPx, 0.1);
}

TEST(RtsSmoother, SmoothedErrorIsLowerThanFilteredError) {
  KalmanFilter filter;
  RtsSmoother smoother;
  filter.set_recorder(&smoother);
  Simulator sim(filter, 0.5, 0.4, 23);
  double filter_sq = 0.0, smooth_sq = 0.0;
  for (int run = 0; run < 20; ++run) {
    smoother.Reset();
    std::vector<State> truth;
    State x = sim.InitialTruth();
    filter.Init(sim.Measure(x), 0.0);
    truth.push_back(x);
    std::vector<State> filtered{filter.state()};
    for (int k = 1; k <= kStepsPerRun; ++k) {
      x = sim.Propagate(x, kFrameDtS);
      filter.Predict(k * kFrameDtS);
      if (k % 17 != 5) filter.Update(sim.Measure(x));  // with a few coasted frames
      truth.push_back(x);
      filtered.push_back(filter.state());
    }
    const std::vector<State> smoothed = smoother.Smooth();
    ASSERT_EQ(smoothed.size(), truth.size());
    for (std::size_t k = 0; k < truth.size(); ++k) {
      filter_sq += (filtered[k] - truth[k]).head<2>().squaredNorm();
      smooth_sq += (smoothed[k] - truth[k]).head<2>().squaredNorm();
    }
  }
  const double n = 20.0 * (kStepsPerRun + 1);
  const double filter_rms = std::sqrt(filter_sq / n), smooth_rms = std::sqrt(smooth_sq / n);
  std::printf("position RMS error: filter %.4f px, RTS smoother %.4f px\n", filter_rms, smooth_rms);
  EXPECT_LT(smooth_rms, filter_rms);
}

TEST(RtsSmoother, SegmentsAreSmoothedIndependently) {
  KalmanFilter filter;
  RtsSmoother smoother;
  filter.set_recorder(&smoother);
  filter.Init(CircleMeasurement{Circle{10, 10, 5}}, 0.0);
  for (int k = 1; k <= 10; ++k) {
    filter.Predict(k * kFrameDtS);
    filter.Update(CircleMeasurement{Circle{10, 10, 5}});
  }
  // A re-acquired track far away must not drag the first segment's end towards it.
  filter.Init(CircleMeasurement{Circle{300, 300, 5}}, 11 * kFrameDtS);
  filter.Predict(12 * kFrameDtS);
  filter.Update(CircleMeasurement{Circle{300, 300, 5}});
  const std::vector<State> smoothed = smoother.Smooth();
  ASSERT_EQ(smoothed.size(), 13u);
  EXPECT_NEAR(smoothed[10](0), 10.0, 1e-6);
  EXPECT_NEAR(smoothed[11](0), 300.0, 1e-6);
}

TEST(KalmanFilter, GateRejectsATenSigmaOutlier) {
  KalmanFilter filter;
  Simulator sim(filter, 0.5, 0.5, 5);
  State x = sim.InitialTruth();
  filter.Init(sim.Measure(x), 0.0);
  for (int k = 1; k <= 60; ++k) {
    x = sim.Propagate(x, kFrameDtS);
    filter.Predict(k * kFrameDtS);
    filter.Update(sim.Measure(x));
  }
  x = sim.Propagate(x, kFrameDtS);
  filter.Predict(61 * kFrameDtS);
  CircleMeasurement good{filter.circle(), 0.5, 0.5};
  const double sx = std::sqrt(filter.covariance()(0, 0) + 0.25);
  good.circle.cx += sx;  // one sigma
  EXPECT_TRUE(filter.Gate(good));
  CircleMeasurement outlier = good;
  outlier.circle.cx = filter.circle().cx + kOutlierSigmas * sx;
  EXPECT_NEAR(filter.MahalanobisSquared(outlier), kOutlierSigmas * kOutlierSigmas, 1e-6);
  EXPECT_FALSE(filter.Gate(outlier));
  // The threshold is the 99.9 % quantile of chi^2 with 3 dof.
  EXPECT_NEAR(filter.gate_threshold(), 16.2662361962381, 1e-6);
}

// A marker on a swinging wrist: 5000 px/s on a circle of 80 px radius, i.e. a centripetal
// acceleration of 3.1e5 px/s^2, ~10x the 1-sigma level of the default white acceleration.
constexpr double kOrbitSpeedPxS = 5000.0;
constexpr double kOrbitRadiusPx = 80.0;
constexpr double kOrbitMeasurementSigmaPx = 0.5;
constexpr int kOrbitFrames = 240;
constexpr double kOrbitMaxAccelPsdScale = 64.0;
// Every measurement of the orbit must pass the 99.9 % gate once adaptive (raised where one
// falls outside; a fixed filter gates most of them out), and the mean position NEES over the
// second half (the turn's steady state) must stay below this: twice the 2-dof expectation,
// the price of modelling a deterministic turn as white noise.
constexpr double kMaxOrbitMeanPositionNees = 4.0;
constexpr double kMaxOrbitRmsErrorPx = 1.0;

struct OrbitRun {
  int gated_out = 0;
  double mean_position_nees = 0.0;  // second half
  double rms_error_px = 0.0;        // second half
};

OrbitRun RunOrbit(double max_accel_psd_scale) {
  KalmanFilter::Options o;
  o.initial_velocity_sigma_px_s = 6000.0;
  o.max_accel_psd_scale = max_accel_psd_scale;
  KalmanFilter filter(o);
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, kOrbitMeasurementSigmaPx);
  const double omega = kOrbitSpeedPxS / kOrbitRadiusPx;
  auto truth = [&](int k) {
    const double t = k * kFrameDtS;
    return Eigen::Vector2d(400.0 + kOrbitRadiusPx * std::cos(omega * t),
                           240.0 + kOrbitRadiusPx * std::sin(omega * t));
  };
  auto measure = [&](int k) {
    const Eigen::Vector2d p = truth(k);
    return CircleMeasurement{Circle{p.x() + noise(rng), p.y() + noise(rng), 12.0},
                             kOrbitMeasurementSigmaPx, kOrbitMeasurementSigmaPx};
  };
  OrbitRun run;
  filter.Init(measure(0), 0.0);
  int scored = 0;
  double nees_sum = 0.0, squared_error_sum = 0.0;
  for (int k = 1; k < kOrbitFrames; ++k) {
    filter.Predict(k * kFrameDtS);
    const CircleMeasurement m = measure(k);
    // The engine raises the noise when another cue (the marker's look) confirms a
    // measurement beyond the gate; here the truth confirms it.
    if (!filter.Gate(m) && !(filter.RaiseToManoeuvreNoise() && filter.Gate(m))) {
      ++run.gated_out;
      continue;
    }
    filter.Update(m);
    if (k < kOrbitFrames / 2) continue;
    const Eigen::Vector2d e = filter.state().head<2>() - truth(k);
    const Eigen::Matrix2d p = filter.covariance().topLeftCorner<2, 2>();
    nees_sum += e.dot(p.llt().solve(e));
    squared_error_sum += e.squaredNorm();
    ++scored;
  }
  if (scored > 0) {
    run.mean_position_nees = nees_sum / scored;
    run.rms_error_px = std::sqrt(squared_error_sum / scored);
  }
  return run;
}

TEST(KalmanFilter, AdaptiveNoiseFollowsATightOrbit) {
  const OrbitRun fixed = RunOrbit(1.0);
  const OrbitRun adaptive = RunOrbit(kOrbitMaxAccelPsdScale);
  std::printf("orbit: fixed q gated out %d of %d; adaptive gated out %d, NEES %.2f, RMS %.3f px\n",
              fixed.gated_out, kOrbitFrames - 1, adaptive.gated_out, adaptive.mean_position_nees,
              adaptive.rms_error_px);
  EXPECT_GT(fixed.gated_out, 0);  // the reason for the adaptation
  EXPECT_EQ(adaptive.gated_out, 0);
  EXPECT_LE(adaptive.mean_position_nees, kMaxOrbitMeanPositionNees);
  EXPECT_LE(adaptive.rms_error_px, kMaxOrbitRmsErrorPx);
}

TEST(KalmanFilter, AdaptiveNoiseSettlesOnSmoothMotion) {
  // On the filter's own (smooth) model the scale falls back to 1 and consistency holds.
  KalmanFilter::Options o;
  o.max_accel_psd_scale = kOrbitMaxAccelPsdScale;
  KalmanFilter filter(o);
  EXPECT_DOUBLE_EQ(filter.accel_psd_scale(), 1.0);
  const KalmanFilter model;  // the truth moves by the fixed default noise
  Simulator sim(model, 0.5, 0.5, 3);
  State x = sim.InitialTruth();
  filter.Init(sim.Measure(x), 0.0);
  EXPECT_DOUBLE_EQ(filter.accel_psd_scale(), 1.0);
  // A manoeuvre raised by the caller decays again on smooth motion.
  x = sim.Propagate(x, kFrameDtS);
  filter.Predict(kFrameDtS);
  EXPECT_TRUE(filter.RaiseToManoeuvreNoise());
  EXPECT_DOUBLE_EQ(filter.accel_psd_scale(), kOrbitMaxAccelPsdScale);
  EXPECT_FALSE(filter.RaiseToManoeuvreNoise());  // already at the maximum
  filter.Update(sim.Measure(x));
  EXPECT_FALSE(filter.RaiseToManoeuvreNoise());  // only right after Predict
  double scale_sum = 0.0;
  int scored = 0;
  for (int k = 2; k <= 240; ++k) {
    x = sim.Propagate(x, kFrameDtS);
    filter.Predict(k * kFrameDtS);
    filter.Update(sim.Measure(x));
    if (k > 120) {
      scale_sum += filter.accel_psd_scale();
      ++scored;
    }
  }
  constexpr double kMaxMeanSmoothScale = 3.0;
  std::printf("smooth motion: mean scale %.2f over the second half\n", scale_sum / scored);
  EXPECT_LE(scale_sum / scored, kMaxMeanSmoothScale);
}

TEST(KalmanFilter, PredictAndUpdateDoNotAllocate) {
  KalmanFilter filter;
  filter.Init(CircleMeasurement{Circle{20, 30, 8}}, 0.0);
  const CircleMeasurement m{Circle{21, 30.5, 8.1}, 0.4, 0.3};
  Eigen::internal::set_is_malloc_allowed(false);
  for (int k = 1; k <= 100; ++k) {
    filter.Predict(k * kFrameDtS);
    (void)filter.Gate(m);
    filter.Update(m);
    (void)filter.PositionSigmaPx();
    (void)filter.LastUpdateLogLikelihood();
  }
  Eigen::internal::set_is_malloc_allowed(true);
  EXPECT_NEAR(filter.circle().cx, 21.0, 0.1);
}

// Proves the guard used above is live in this build: a dynamic-size allocation aborts.
TEST(KalmanFilterDeathTest, AllocationGuardIsActive) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_DEATH(
      {
        Eigen::internal::set_is_malloc_allowed(false);
        Eigen::VectorXd v(64);
        v.setZero();
        std::printf("%f\n", v.sum());
      },
      "heap allocation is forbidden");
}

TEST(KalmanFilter, NonPositiveOrNanDtThrows) {
  KalmanFilter filter;
  filter.Init(CircleMeasurement{Circle{20, 30, 8}}, 1.0);
  EXPECT_THROW(filter.Predict(1.0), std::invalid_argument);
  EXPECT_THROW(filter.Predict(0.5), std::invalid_argument);
  EXPECT_THROW(filter.Predict(std::nan("")), std::invalid_argument);
  EXPECT_THROW(filter.Predict(INFINITY), std::invalid_argument);
  EXPECT_NO_THROW(filter.Predict(1.0 + kFrameDtS));
}

TEST(KalmanFilter, NonPositiveNoiseIsRejectedNamingTheField) {
  auto message_for = [](KalmanFilter::Options o) -> std::string {
    try {
      KalmanFilter filter(o);
    } catch (const std::invalid_argument& e) {
      return e.what();
    }
    return "";
  };
  KalmanFilter::Options o;
  o.position_accel_psd = 0.0;
  EXPECT_THAT(message_for(o), ::testing::HasSubstr("position_accel_psd"));
  o = {};
  o.radius_accel_psd = -1.0;
  EXPECT_THAT(message_for(o), ::testing::HasSubstr("radius_accel_psd"));
  o = {};
  o.initial_velocity_sigma_px_s = std::nan("");
  EXPECT_THAT(message_for(o), ::testing::HasSubstr("initial_velocity_sigma_px_s"));
  o = {};
  o.gate_probability = 1.0;
  EXPECT_THAT(message_for(o), ::testing::HasSubstr("gate_probability"));
  EXPECT_EQ(message_for(KalmanFilter::Options{}), "");
}

TEST(ChiSquaredQuantile, MatchesTables) {
  EXPECT_NEAR(ChiSquaredQuantile(1, 0.95), 3.841458820694124, 1e-8);
  EXPECT_NEAR(ChiSquaredQuantile(2, 0.99), 9.21034037197618, 1e-8);
  EXPECT_NEAR(ChiSquaredQuantile(6, 0.025), 1.2373442457912, 1e-8);
}

}  // namespace
}  // namespace sphere
