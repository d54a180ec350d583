// Tests of the linear servo (lock/servo.hpp) and its biquad sections (lock/biquad.hpp).
//
// The margins design_servo() states are checked independently of the code that computed them:
// the real Servo::update() runs in a time-domain loop with an exact ZOH free-mass plant and a
// latency delay line, a sine at the stated UGF is injected at the output summing point, and the
// open-loop gain is measured by demodulating the signals before and after the injection, as a
// commissioner's swept-sine measurement would; closed-loop stability is checked on a state
// matrix built here with Eigen. The servo is then run on the kinematic test cavity: catching a
// drifting cavity at a passage, holding off a constant own acceleration with the boost (and the
// closed-form static offset without it), with both calibration signs. The engage logic, the
// clamp, anti-windup, disengage, fault handling, allocation-freedom of update() and the error
// texts of validate() complete the file. Expected values are closed forms, not recorded runs.
#include "lock/servo.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <atomic>
#include <cmath>
#include <complex>
#include <cstdio>
#include <cstdlib>
#include <new>
#include <numbers>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "sim/kinematic_cavity.hpp"

// Counting global allocator: update() must not allocate. (GCC flags malloc/free inside a
// replaced operator new/delete as mismatched; the pairing is exactly what replacement means.)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
namespace {
std::atomic<long> g_allocations{0};
}  // namespace
void* operator new(std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace gl::lock {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kLinewidth_m = 1064e-9 / (2.0 * 500.0);  // lambda / (2 F) = 1.064 nm
constexpr double kFullRangeAccel_m_s2 = 10.0 * 180e-6;    // +-10 V on the default actuator

// The exact discrete free mass behind an L-sample delay line: the command given at sample n acts
// as a constant acceleration over [n + L, n + L + 1) (ZOH), like sim::KinematicCavity.
class DelayedFreeMass {
 public:
  explicit DelayedFreeMass(const ServoPlant& p)
      : p_(p), dt_(1.0 / p.sample_rate_hz), delay_(p.latency_samples + 1, 0.0) {}
  double pdh_V() const { return p_.pdh_gain_V_per_m * x_; }
  void advance(double u_V, double own_accel_m_s2 = 0.0) {
    delay_[head_] = u_V;
    head_ = (head_ + 1) % delay_.size();
    const double applied = delay_[head_];  // the oldest: given latency_samples samples ago
    const double a = own_accel_m_s2 + p_.actuator_gain_m_s2_per_V * applied;
    x_ += v_ * dt_ + 0.5 * a * dt_ * dt_;
    v_ += a * dt_;
  }
  double x_m() const { return x_; }

 private:
  ServoPlant p_;
  double dt_;
  std::vector<double> delay_;
  size_t head_ = 0;
  double x_ = 0.0;
  double v_ = 0.0;
};

ServoPlant flipped(ServoPlant p) {
  p.pdh_gain_V_per_m = -p.pdh_gain_V_per_m;
  p.actuator_gain_m_s2_per_V = -p.actuator_gain_m_s2_per_V;
  return p;
}

// Open-loop gain measured by injecting amplitude_V at f_hz at the output summing point:
// u_total = u_servo + injection; G = -U_servo / U_total from the demodulated amplitudes.
std::complex<double> measure_open_loop_gain(const ServoDesign& d, double f_hz, double amplitude_V) {
  Servo servo(d);
  DelayedFreeMass plant(d.plant);
  servo.engage();
  const double fs = d.plant.sample_rate_hz;
  const long settle = static_cast<long>(0.1 * fs);    // >> closed-loop time constants (~ms)
  const long n_meas = std::lround(50.0 * fs / f_hz);  // ~50 periods
  std::complex<double> u_servo_sum = 0.0;
  std::complex<double> u_total_sum = 0.0;
  for (long n = 0; n < settle + n_meas; ++n) {
    const double phase = 2.0 * kPi * f_hz * static_cast<double>(n) / fs;
    const double u_servo = servo.update(plant.pdh_V());
    const double u_total = u_servo + amplitude_V * std::sin(phase);
    plant.advance(u_total);
    if (n >= settle) {
      const std::complex<double> lo = std::polar(1.0, -phase);
      u_servo_sum += u_servo * lo;
      u_total_sum += u_total * lo;
    }
  }
  EXPECT_FALSE(servo.saturated());
  return -u_servo_sum / u_total_sum;
}

// Closed-loop state matrix of the delayed free mass with the design's controller, written
// independently of servo.cpp: state [x/x_s, v T/x_s, delay line, controller], with x_s = 1 nm so
// that all entries are of order one.
Eigen::MatrixXd closed_loop_matrix(const ServoDesign& d, int latency_samples) {
  const int L = latency_samples;
  const int nc = 2 * d.n_sections;
  const int n = 2 + L + nc;
  const double T = 1.0 / d.plant.sample_rate_hz;
  const double x_s = 1e-9;
  const double b = d.plant.actuator_gain_m_s2_per_V * T * T / x_s;  // x step per volt [1/V]
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(n, n);
  // Controller as a state-space cascade: each DF2T section is (Ai, Bi, Ci, Di).
  Eigen::MatrixXd Ac = Eigen::MatrixXd::Zero(nc, nc);
  Eigen::VectorXd Bc = Eigen::VectorXd::Zero(nc);
  Eigen::RowVectorXd Cc = Eigen::RowVectorXd::Zero(nc);
  double Dc = 1.0;
  for (int i = 0; i < d.n_sections; ++i) {
    const BiquadCoeffs& c = d.sections[i];
    Eigen::Matrix2d Ai;
    Ai << -c.a1, 1.0, -c.a2, 0.0;
    const Eigen::Vector2d Bi(c.b1 - c.a1 * c.b0, c.b2 - c.a2 * c.b0);
    const Eigen::RowVector2d Ci(1.0, 0.0);
    const double Di = c.b0;
    // Series: previous output (Cc s + Dc e) feeds section i.
    Ac.block(2 * i, 0, 2, nc) += Bi * Cc;
    Ac.block<2, 2>(2 * i, 2 * i) = Ai;
    Bc.segment<2>(2 * i) = Bi * Dc;
    Cc = Di * Cc;
    Cc.segment<2>(2 * i) += Ci;
    Dc = Di * Dc;
  }
  // Controller input e = gain H x = gain H x_s * state(0).
  const double e_per_state = d.gain * d.plant.pdh_gain_V_per_m * x_s;
  const int c0 = 2 + L;
  A.block(c0, c0, nc, nc) = Ac;
  A.block(c0, 0, nc, 1) = Bc * e_per_state;
  Eigen::RowVectorXd u = Eigen::RowVectorXd::Zero(n);  // servo output as a row over the state
  u.segment(c0, nc) = Cc;
  u(0) += Dc * e_per_state;
  Eigen::RowVectorXd applied = u;
  if (L > 0) {
    A.row(2) = u;
    for (int k = 1; k < L; ++k) A(2 + k, 1 + k) = 1.0;
    applied = Eigen::RowVectorXd::Unit(n, 1 + L);
  }
  A.row(0) += 0.5 * b * applied;
  A(0, 0) += 1.0;
  A(0, 1) += 1.0;
  A.row(1) += b * applied;
  A(1, 1) += 1.0;
  return A;
}

double spectral_radius(const Eigen::MatrixXd& A) {
  return Eigen::EigenSolver<Eigen::MatrixXd>(A, false).eigenvalues().cwiseAbs().maxCoeff();
}

// One run of the kinematic cavity: the servo engages when transmission first exceeds 10 % of
// T_max. Returns what the lock criterion and the residual need.
struct CatchResult {
  bool engaged = false;
  double min_trans_after_settle = 0.0;  // [fraction of T_max]
  double mean_x_m = 0.0;                // over the last half
  double max_abs_x_m = 0.0;             // over the last half
};
CatchResult run_catch(const ServoDesign& d, double v0_m_s, double a0_m_s2, double duration_s,
                      double settle_s = 20e-3) {
  sim::KinematicCavityOptions co;
  co.pdh_gain_V_per_m = d.plant.pdh_gain_V_per_m;
  co.actuator_gain_m_s2_per_V = d.plant.actuator_gain_m_s2_per_V;
  co.latency_samples = d.plant.latency_samples;
  co.x0_m = -std::copysign(3.0 * kLinewidth_m, v0_m_s);  // approaching the resonance
  co.v0_m_s = v0_m_s;
  co.a0_m_s2 = a0_m_s2;
  sim::KinematicCavity cavity(co);
  Servo servo(d);
  const long n_total = std::lround(duration_s * co.sample_rate_hz);
  long engaged_at = -1;
  CatchResult r;
  r.min_trans_after_settle = 1.0;
  double sum_x = 0.0;
  long n_sum = 0;
  for (long n = 0; n < n_total; ++n) {
    const auto s = cavity.observe();
    if (engaged_at < 0 && s.trans_V > 0.1 * co.trans_max_V) {
      servo.engage();
      engaged_at = n;
    }
    if (engaged_at >= 0 && n - engaged_at > std::lround(settle_s * co.sample_rate_hz)) {
      r.min_trans_after_settle = std::min(r.min_trans_after_settle, s.trans_V / co.trans_max_V);
    }
    if (n >= n_total / 2) {
      sum_x += cavity.x_m();
      ++n_sum;
      r.max_abs_x_m = std::max(r.max_abs_x_m, std::abs(cavity.x_m()));
    }
    cavity.advance(servo.update(s.pdh_V));
  }
  r.engaged = engaged_at >= 0;
  if (!r.engaged) r.min_trans_after_settle = 0.0;
  r.mean_x_m = sum_x / static_cast<double>(n_sum);
  return r;
}

TEST(ServoDesign, DefaultDesignStatesTargetUgfAndPhaseMarginWithMargins) {
  const ServoDesign d = design_servo(ServoOptions{}, ServoPlant{});
  std::printf(
      "default design: UGF %.3f Hz, PM %.3f deg, GM %.2f dB, lower GM %.2f dB, "
      "%d lead stage(s) of %.1f deg, gain %.4g V/V, closed-loop radius %.6f\n",
      d.ugf_hz, d.phase_margin_deg, d.gain_margin_db, d.lower_gain_margin_db, d.n_lead_sections,
      d.lead_deg_per_stage, d.gain, d.closed_loop_radius);
  EXPECT_NEAR(d.ugf_hz, ServoOptions{}.ugf_hz, 1e-3);
  EXPECT_NEAR(d.phase_margin_deg, ServoOptions{}.phase_margin_deg, 1e-3);
  EXPECT_GE(d.gain_margin_db, ServoOptions{}.min_gain_margin_db);
  EXPECT_GE(d.lower_gain_margin_db, ServoOptions{}.min_gain_margin_db);
  EXPECT_LT(d.closed_loop_radius, 1.0);
}

TEST(ServoDesign, StatedUgfAndMarginAgreeWithTheModelFunction) {
  const ServoDesign d = design_servo(ServoOptions{}, ServoPlant{});
  const std::complex<double> g = open_loop_gain(d, d.ugf_hz);
  EXPECT_NEAR(std::abs(g), 1.0, 1e-6);
  EXPECT_NEAR(std::arg(g) * 180.0 / kPi, -180.0 + d.phase_margin_deg, 1e-4);
}

class MeasuredLoop : public ::testing::TestWithParam<bool> {};

TEST_P(MeasuredLoop, MeasuredOpenLoopGainIsUnityAtStatedUgfWithStatedPhaseMargin) {
  const ServoPlant plant = GetParam() ? flipped(ServoPlant{}) : ServoPlant{};
  const ServoDesign d = design_servo(ServoOptions{}, plant);
  const std::complex<double> g = measure_open_loop_gain(d, d.ugf_hz, 0.1);
  const double phase_deg = std::arg(g) * 180.0 / kPi;
  std::printf("measured at %.3f Hz: |G| = %.5f, arg G = %.3f deg (stated PM %.3f deg)\n", d.ugf_hz,
              std::abs(g), phase_deg, d.phase_margin_deg);
  EXPECT_NEAR(std::abs(g), 1.0, 0.03);
  EXPECT_NEAR(phase_deg, -180.0 + d.phase_margin_deg, 2.0);
}

TEST_P(MeasuredLoop, MeasuredGainAtStatedPhaseCrossoverMatchesGainMargin) {
  // The -180 deg crossing above the UGF, found on the model, measured in the time domain.
  const ServoPlant plant = GetParam() ? flipped(ServoPlant{}) : ServoPlant{};
  const ServoDesign d = design_servo(ServoOptions{}, plant);
  // Step up from the UGF (arg G = -140 deg) until arg G passes -180 deg (Im G turns positive),
  // then bisect; steps of 1 Hz cannot jump over a whole turn of phase.
  double lo = d.ugf_hz;
  while (std::imag(open_loop_gain(d, lo + 1.0)) < 0.0) lo += 1.0;
  double hi = lo + 1.0;
  for (int i = 0; i < 60; ++i) {
    const double mid = 0.5 * (lo + hi);
    (std::imag(open_loop_gain(d, mid)) < 0.0 ? lo : hi) = mid;
  }
  const std::complex<double> g = measure_open_loop_gain(d, lo, 0.1);
  EXPECT_NEAR(-20.0 * std::log10(std::abs(g)), d.gain_margin_db, 0.3);
  EXPECT_NEAR(std::abs(std::arg(g)) * 180.0 / kPi, 180.0, 2.0);
}

std::string sign_name(const ::testing::TestParamInfo<bool>& p) {
  return p.param ? "Flipped" : "Default";
}
INSTANTIATE_TEST_SUITE_P(BothCalibrationSigns, MeasuredLoop, ::testing::Bool(), sign_name);

TEST(ServoDesign, ClosedLoopEigenvaluesAreInsideUnitCircleAtDesignLatency) {
  const ServoDesign d = design_servo(ServoOptions{}, ServoPlant{});
  const double r = spectral_radius(closed_loop_matrix(d, d.plant.latency_samples));
  EXPECT_LT(r, 1.0);
  EXPECT_NEAR(r, d.closed_loop_radius, 1e-6);
}

TEST(ServoDesign, SameControllerIsUnstableWhenLatencyEatsThePhaseMargin) {
  // 40 deg at 500 Hz is 222 us of extra delay: 45 samples at 200 kHz. Past that the loop
  // crosses with negative margin.
  const ServoDesign d = design_servo(ServoOptions{}, ServoPlant{});
  const int extra =
      static_cast<int>(std::ceil(d.phase_margin_deg / 360.0 / d.ugf_hz * d.plant.sample_rate_hz));
  EXPECT_LT(spectral_radius(closed_loop_matrix(d, d.plant.latency_samples + extra - 10)), 1.0);
  EXPECT_GT(spectral_radius(closed_loop_matrix(d, d.plant.latency_samples + extra + 2)), 1.0);
}

TEST(ServoDesign, RejectsTargetsTheLatencyMakesImpossible) {
  ServoPlant slow;
  slow.latency_samples = 200;  // 1 ms: the delay alone costs 180 deg at 500 Hz
  try {
    design_servo(ServoOptions{}, slow);
    FAIL() << "expected ConfigException";
  } catch (const ConfigException& e) {
    ASSERT_EQ(e.errors().size(), 1u) << e.what();
    EXPECT_EQ(e.errors()[0].key, "servo.phase_margin_deg") << e.what();
  }
  slow.latency_samples = 60;  // reachable phase, but the lead then leaves too little gain margin
  try {
    design_servo(ServoOptions{}, slow);
    FAIL() << "expected ConfigException";
  } catch (const ConfigException& e) {
    ASSERT_EQ(e.errors().size(), 1u) << e.what();
    EXPECT_EQ(e.errors()[0].key, "servo.min_gain_margin_db") << e.what();
  }
}

TEST(ServoDesign, RejectsInvalidPlantNamingTheField) {
  ServoPlant p;
  p.actuator_gain_m_s2_per_V = 0.0;
  EXPECT_THROW(
      {
        try {
          design_servo(ServoOptions{}, p);
        } catch (const std::invalid_argument& e) {
          EXPECT_NE(std::string(e.what()).find("actuator_gain_m_s2_per_V"), std::string::npos);
          throw;
        }
      },
      std::invalid_argument);
}

TEST(ServoCatch, CatchesDriftingCavityAndBoostHoldsOffOwnAcceleration) {
  for (bool flip : {false, true}) {
    const ServoPlant plant = flip ? flipped(ServoPlant{}) : ServoPlant{};
    const ServoDesign d = design_servo(ServoOptions{}, plant);
    const CatchResult r = run_catch(d, 0.4e-6, 50e-6, 1.0);
    SCOPED_TRACE(flip ? "flipped signs" : "default signs");
    ASSERT_TRUE(r.engaged);
    EXPECT_GT(r.min_trans_after_settle, 0.2);
    // The boost integrates the constant force away: no static offset.
    EXPECT_LT(std::abs(r.mean_x_m), 1e-3 * kLinewidth_m);
    EXPECT_LT(r.max_abs_x_m, 1e-2 * kLinewidth_m);
  }
}

TEST(ServoCatch, WithoutBoostOwnAccelerationLeavesTheClosedFormOffset) {
  // Static balance a0 + K_act u = 0 with u = gain C(1) H x: x = -a0 / (K_act gain C(1) H).
  ServoOptions o;
  o.boost_corner_hz = 0.0;
  const ServoDesign d = design_servo(o, ServoPlant{});
  double dc = 1.0;
  for (int i = 0; i < d.n_sections; ++i) dc *= frequency_response(d.sections[i], 0.0, 1.0).real();
  const double a0 = 50e-6;
  const double expected =
      -a0 / (d.plant.actuator_gain_m_s2_per_V * d.gain * dc * d.plant.pdh_gain_V_per_m);
  const CatchResult r = run_catch(d, 0.4e-6, a0, 0.5);
  EXPECT_GT(r.min_trans_after_settle, 0.2);
  EXPECT_NEAR(r.mean_x_m, expected, 0.02 * std::abs(expected));
}

TEST(ServoCatch, ReportsCatchRangeOfPassageSpeeds) {
  // Not a pass/fail line for each speed: the range is a property of the actuator (full range
  // 1800 um/s^2), the linewidth and the latency, reported for the design notes. The physics
  // bound is v_max ~ sqrt(2 a_max * linewidth) ~ 2 um/s; the servo must reach at least half.
  const ServoDesign d = design_servo(ServoOptions{}, ServoPlant{});
  ServoOptions no_ramp;
  no_ramp.engage_ramp_s = 0.0;
  const ServoDesign d0 = design_servo(no_ramp, ServoPlant{});
  double fastest = 0.0;  // every speed up to this one is caught in both directions
  bool all_below = true;
  for (double v :
       {0.1e-6, 0.25e-6, 0.5e-6, 0.75e-6, 1e-6, 1.25e-6, 1.5e-6, 1.75e-6, 2e-6, 2.5e-6, 3e-6}) {
    const bool ok = run_catch(d, v, 0.0, 0.1).min_trans_after_settle > 0.2;
    const bool ok0 = run_catch(d0, v, 0.0, 0.1).min_trans_after_settle > 0.2;
    const bool ok_back = run_catch(d, -v, 0.0, 0.1).min_trans_after_settle > 0.2;
    std::printf("passage at %.2f um/s: %s (1 ms ramp), %s (no ramp), %s (other direction)\n",
                v * 1e6, ok ? "caught" : "lost", ok0 ? "caught" : "lost",
                ok_back ? "caught" : "lost");
    if (!(ok && ok_back)) all_below = false;
    if (all_below) fastest = v;
  }
  const double v_bound = std::sqrt(2.0 * kFullRangeAccel_m_s2 * kLinewidth_m);
  EXPECT_GE(fastest, 0.5 * v_bound);
}

TEST(Servo, OutputIsClampedToLimitAndFlagsSaturation) {
  ServoOptions o;
  o.output_limit_V = 2.0;
  o.engage_ramp_s = 0.0;
  const ServoDesign d = design_servo(o, ServoPlant{});
  Servo servo(d);
  servo.engage();
  for (double e : {100.0, -100.0}) {
    const double u = servo.update(e);
    EXPECT_EQ(std::abs(u), 2.0);
    EXPECT_TRUE(servo.saturated());
  }
  servo.disengage();
  servo.engage();
  EXPECT_LT(std::abs(servo.update(1e-3)), 2.0);
  EXPECT_FALSE(servo.saturated());
}

// Holds lock on the linear plant, applies an own acceleration beyond the actuator's range for
// 20 ms, removes it, and returns the largest |x| after the removal plus the largest |integral|.
struct WindupResult {
  double overshoot_m;
  double max_integral_V;
};
WindupResult run_windup(bool anti_windup) {
  ServoOptions o;
  o.anti_windup = anti_windup;
  const ServoDesign d = design_servo(o, ServoPlant{});
  Servo servo(d);
  DelayedFreeMass plant(d.plant);
  servo.engage();
  const double fs = d.plant.sample_rate_hz;
  const long on = std::lround(0.05 * fs);
  const long off = on + std::lround(0.02 * fs);
  const long end = off + std::lround(0.3 * fs);
  WindupResult r{0.0, 0.0};
  for (long n = 0; n < end; ++n) {
    const double a = (n >= on && n < off) ? 1.3 * kFullRangeAccel_m_s2 : 0.0;
    const double u = servo.update(plant.pdh_V());
    plant.advance(u, a);
    r.max_integral_V = std::max(r.max_integral_V, std::abs(servo.boost_integral()));
    if (n >= off + std::lround(0.02 * fs)) r.overshoot_m = std::max(r.overshoot_m, -plant.x_m());
  }
  return r;
}

TEST(Servo, AntiWindupAvoidsLargeOvershootAfterLongSaturation) {
  const WindupResult with = run_windup(true);
  const WindupResult without = run_windup(false);
  std::printf(
      "after 20 ms beyond full range: overshoot %.3g m with anti-windup, %.3g m without; "
      "largest integral %.3g V vs %.3g V\n",
      with.overshoot_m, without.overshoot_m, with.max_integral_V, without.max_integral_V);
  EXPECT_LT(with.overshoot_m, 0.2 * without.overshoot_m);
  EXPECT_LT(with.max_integral_V, 0.2 * without.max_integral_V);
}

TEST(Servo, EngageRampScalesTheOutputLinearlyAndBoostWaitsForItsDelay) {
  ServoOptions ramped;
  ramped.engage_ramp_s = 1e-3;
  ramped.boost_delay_s = 5e-3;
  ServoOptions direct = ramped;
  direct.engage_ramp_s = 0.0;
  Servo a(design_servo(ramped, ServoPlant{}));
  Servo b(design_servo(direct, ServoPlant{}));
  a.engage();
  b.engage();
  const long n_ramp = std::lround(ramped.engage_ramp_s * ServoPlant{}.sample_rate_hz);
  const long n_boost = std::lround(ramped.boost_delay_s * ServoPlant{}.sample_rate_hz);
  for (long n = 1; n <= n_boost + 10; ++n) {
    const double e = 1e-3 * std::sin(0.01 * static_cast<double>(n));
    const double ua = a.update(e);
    const double ub = b.update(e);
    const double ramp = std::min(1.0, static_cast<double>(n) / static_cast<double>(n_ramp));
    ASSERT_NEAR(ua, ramp * ub, 1e-12 * (1.0 + std::abs(ub))) << "sample " << n;
    ASSERT_EQ(a.boost_on(), n > n_boost) << "sample " << n;
  }
}

TEST(Servo, DisengageOutputsExactlyZeroAndClearsState) {
  const ServoDesign d = design_servo(ServoOptions{}, ServoPlant{});
  Servo servo(d);
  EXPECT_EQ(servo.update(1.0), 0.0);  // not engaged yet
  servo.engage();
  for (int n = 0; n < 5000; ++n) servo.update(0.3);
  servo.disengage();
  EXPECT_FALSE(servo.engaged());
  for (int n = 0; n < 100; ++n) EXPECT_EQ(servo.update(0.3), 0.0);
  // Re-engaged, it behaves exactly as a fresh servo.
  Servo fresh(d);
  servo.engage();
  fresh.engage();
  for (int n = 0; n < 3000; ++n) ASSERT_EQ(servo.update(0.01), fresh.update(0.01));
  EXPECT_EQ(Servo{}.update(1.0), 0.0);  // no design: nothing out
}

TEST(Servo, NonFiniteInputDisengagesWithFault) {
  Servo servo(design_servo(ServoOptions{}, ServoPlant{}));
  servo.engage();
  servo.update(0.1);
  EXPECT_EQ(servo.update(std::nan("")), 0.0);
  EXPECT_TRUE(servo.fault());
  EXPECT_FALSE(servo.engaged());
  EXPECT_EQ(servo.update(0.1), 0.0);
}

TEST(Servo, UpdateDoesNotAllocate) {
  const ServoDesign d = design_servo(ServoOptions{}, ServoPlant{});
  Servo servo(d);
  const long before = g_allocations.load();
  servo.load(d);
  servo.engage();
  double sum = 0.0;
  for (int n = 0; n < 20000; ++n) sum += servo.update(1e-3 * std::sin(0.001 * n));
  servo.disengage();
  EXPECT_EQ(g_allocations.load() - before, 0);
  EXPECT_TRUE(std::isfinite(sum));
}

TEST(ServoOptions, DefaultsAreValidAndEveryParamIsDocumented) {
  EXPECT_TRUE(validate(ServoOptions{}).empty());
  std::set<std::string_view> keys;
  for (const auto& p : servo_params()) {
    EXPECT_TRUE(keys.insert(p.key).second) << p.key;
    EXPECT_FALSE(p.doc.empty()) << p.key;
    const double v = get_param(ServoOptions{}, p);
    EXPECT_GE(v, p.min) << p.key;
    EXPECT_LE(v, p.max) << p.key;
  }
  EXPECT_EQ(keys.size(), servo_params().size());
}

TEST(ServoOptions, ValidateNamesTheFieldAndItsRange) {
  ServoOptions o;
  o.ugf_hz = 20000.0;
  o.output_limit_V = 0.0;
  o.rolloff_hz = 0.0;  // else also the cross-field rule rolloff_hz >= 4 ugf_hz fires
  const ConfigErrors errors = validate(o);
  ASSERT_EQ(errors.size(), 2u) << join_errors(errors);
  EXPECT_EQ(errors[0].key, "ugf_hz");
  EXPECT_NE(errors[0].message.find("[10, 5000] Hz"), std::string::npos) << errors[0].message;
  EXPECT_EQ(errors[1].key, "output_limit_V");
  EXPECT_NE(errors[1].message.find("[0.01, 10] V"), std::string::npos) << errors[1].message;
  try {
    design_servo(o, ServoPlant{});
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("ugf_hz: 20000 is out of range"), std::string::npos)
        << e.what();
  }
}

TEST(ServoOptions, ValidateChecksCrossFieldRules) {
  ServoOptions o;
  o.boost_corner_hz = 200.0;  // > ugf_hz / 4
  o.rolloff_hz = 1000.0;      // < 4 ugf_hz
  const ConfigErrors errors = validate(o);
  ASSERT_EQ(errors.size(), 2u) << join_errors(errors);
  EXPECT_EQ(errors[0].key, "boost_corner_hz");
  EXPECT_EQ(errors[1].key, "rolloff_hz");
}

TEST(Biquad, TustinSectionsMatchAnalogResponseAtPrewarpFrequency) {
  const double fs = 200e3;
  const double fc = 500.0;
  const BiquadCoeffs lead = lead_section(fc, 60.0, fs);
  EXPECT_NEAR(std::arg(frequency_response(lead, fc, fs)) * 180.0 / kPi, 60.0, 1e-9);
  EXPECT_NEAR(std::abs(frequency_response(lead, 0.0, fs)), 1.0, 1e-12);
  const BiquadCoeffs lp = lowpass_section(10e3, 0.7, fs);
  const std::complex<double> h = frequency_response(lp, 10e3, fs);  // analog: -j q
  EXPECT_NEAR(std::abs(h), 0.7, 1e-9);
  EXPECT_NEAR(std::arg(h), -kPi / 2.0, 1e-9);
  const BiquadCoeffs boost = boost_section(50.0, fs);  // (s + wb) / s at wb: 1 - j
  EXPECT_NEAR(std::abs(frequency_response(boost, 50.0, fs) - std::complex<double>(1.0, -1.0)), 0.0,
              1e-9);
  EXPECT_DOUBLE_EQ(boost.a1, -1.0);  // the integrator pole exactly at z = 1
}

TEST(Biquad, ProcessImplementsTheDifferenceEquation) {
  const BiquadCoeffs c{0.3, -0.2, 0.1, -0.5, 0.2};
  Biquad q(c);
  double x1 = 0, x2 = 0, y1 = 0, y2 = 0;
  for (int n = 0; n < 50; ++n) {
    const double x = std::cos(0.3 * n) + (n == 0 ? 1.0 : 0.0);
    const double y = c.b0 * x + c.b1 * x1 + c.b2 * x2 - c.a1 * y1 - c.a2 * y2;
    ASSERT_NEAR(q.process(x), y, 1e-12);
    x2 = x1;
    x1 = x;
    y2 = y1;
    y1 = y;
  }
}

}  // namespace
}  // namespace gl::lock
