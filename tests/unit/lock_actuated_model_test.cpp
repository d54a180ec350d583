// The controller's model of the actuated chain and the model-based pulse plan
// (lock/actuated_model.hpp), against an independent exact integration: a classical Runge-Kutta
// integration of the same ODEs (coil pole, damped pendulum, constant-acceleration free motion)
// with a step 1000 times below the fastest time constant, whose own error is far below the
// tolerances.
//
// Covers: the closed-form propagation forward and backward in time, the per-sample map, and the
// plan over a grid of (v0, a0, D, f0, Q): it brings the length back to the resonance at the end
// of tau3 with the requested velocity, where the free-mass plan of the method misses.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "lock/actuated_model.hpp"
#include "lock/planner.hpp"

namespace gl::lock {
namespace {

constexpr double kAct = 360e-6;
constexpr double kFs = 200e3;
constexpr double kTwoPi = 2.0 * std::numbers::pi;

struct Plant {
  double f0_hz, q, coil_hz;
};

// y = (free displacement, free velocity, coil acceleration f, actuated x, actuated v).
struct Full {
  double xf = 0, vf = 0, f = 0, x = 0, v = 0;
};

// RK4 of f' = wc (u - f), x'' = f - (w0/Q) x' - w0^2 x, free motion at constant a_free, for
// duration t under constant u; with `hold`, u is instead the glide's hold command, computed
// from the state at every stage: -a_free + (w0/Q) x' + w0^2 x.
Full rk4(Full s, const Plant& p, double u, double a_free, double t, bool hold = false) {
  const double w0 = kTwoPi * p.f0_hz, wc = kTwoPi * p.coil_hz;
  const auto deriv = [&](const Full& y) {
    Full d;
    d.xf = y.vf;
    d.vf = a_free;
    const double command = hold ? -a_free + w0 / p.q * y.v + w0 * w0 * y.x : u;
    d.f = wc * (command - y.f);
    d.x = y.v;
    d.v = y.f - w0 / p.q * y.v - w0 * w0 * y.x;
    return d;
  };
  const auto add = [](const Full& a, const Full& b, double h) {
    return Full{a.xf + h * b.xf, a.vf + h * b.vf, a.f + h * b.f, a.x + h * b.x, a.v + h * b.v};
  };
  const int n = std::max(1, static_cast<int>(std::ceil(std::fabs(t) * wc * 200.0)));
  const double h = t / n;
  for (int i = 0; i < n; ++i) {
    const Full k1 = deriv(s), k2 = deriv(add(s, k1, h / 2)), k3 = deriv(add(s, k2, h / 2)),
               k4 = deriv(add(s, k3, h));
    s.xf += h / 6 * (k1.xf + 2 * k2.xf + 2 * k3.xf + k4.xf);
    s.vf += h / 6 * (k1.vf + 2 * k2.vf + 2 * k3.vf + k4.vf);
    s.f += h / 6 * (k1.f + 2 * k2.f + 2 * k3.f + k4.f);
    s.x += h / 6 * (k1.x + 2 * k2.x + 2 * k3.x + k4.x);
    s.v += h / 6 * (k1.v + 2 * k2.v + 2 * k3.v + k4.v);
  }
  return s;
}

TEST(ActuatedModel, PropagatesAsTheExactSolutionForwardAndBackward) {
  for (const Plant p : {Plant{1.0, 10.0, 2000.0}, Plant{0.3, 0.7, 500.0}, Plant{3.0, 1e4, 5e3}}) {
    const ActuatedModel m(p.f0_hz, p.q, p.coil_hz, kFs);
    const ActuatedState s0{150e-6, 2e-8, -3e-6};
    for (const double t : {50e-6, 3e-3, 0.08}) {
      for (const double u : {0.0, 360e-6, -1800e-6}) {
        const ActuatedState a = m.propagate(s0, u, t);
        const Full r = rk4(Full{0, 0, s0.f_m_s2, s0.x_m, s0.v_m_s}, p, u, 0.0, t);
        EXPECT_NEAR(a.f_m_s2, r.f, 1e-12) << p.f0_hz << " Hz, t " << t;
        EXPECT_NEAR(a.x_m, r.x, 1e-16) << p.f0_hz << " Hz, t " << t;
        EXPECT_NEAR(a.v_m_s, r.v, 1e-13) << p.f0_hz << " Hz, t " << t;
        // Backwards from there returns to the start, over the short times it is meant for
        // (the coil's mode grows as e^{wc |t|} backwards: 1.9 over 50 us at 2 kHz).
        if (t * p.coil_hz < 0.2) {
          const ActuatedState b = m.propagate(a, u, -t);
          EXPECT_NEAR(b.x_m, s0.x_m, 1e-16);
          EXPECT_NEAR(b.v_m_s, s0.v_m_s, 1e-13);
        }
      }
    }
  }
}

TEST(ActuatedModel, TheSampleMapIsThePropagationOverOneSample) {
  const ActuatedModel m(1.0, 10.0, 2000.0, kFs);
  ActuatedState a{0.0, 1e-8, 2e-6}, b = a;
  for (int i = 0; i < 20000; ++i) {
    const double u = (i / 3000) % 2 ? kAct : -kAct;
    a = m.step(a, u);
    b = m.propagate(b, u, 1.0 / kFs);
  }
  // Equal to the rounding of 20000 steps (1e-9 of the state).
  EXPECT_NEAR(a.x_m, b.x_m, 1e-9 * std::fabs(b.x_m));
  EXPECT_NEAR(a.v_m_s, b.v_m_s, 1e-9 * 1e-5);
  // A flat actuator applies the command at once.
  const ActuatedModel flat(1.0, 10.0, 0.0, kFs);
  EXPECT_TRUE(flat.flat_actuator());
  EXPECT_EQ(flat.step({123.0, 0.0, 0.0}, kAct).f_m_s2, kAct);
}

// The second crossing of a guided-lock sequence, in the frame of the departure from it (the
// cavity now moves at +v0): the tau1 force, +a_act in this frame, has pushed the mirror from rest
// for 2 v0 / a_act; plan, then integrate everything exactly.
struct Case {
  double v0, a0, d, f0, q;
};

ModelPlanInput input_for(const Case& c, const ActuatedModel& m, double& v_final) {
  const double tau1 = 2.0 * c.v0 / kAct;
  const ActuatedState s2 = m.propagate({}, kAct, tau1);
  ModelPlanInput in;
  in.start = s2;
  // The total velocity is +v0, of which the actuated part is s2.v.
  in.v_free_m_s = c.v0 - s2.v_m_s;
  in.a_free_m_s2 = c.a0;
  in.u_before_m_s2 = kAct;  // the tau1 force pulls along the departure from the 2nd passage
  in.flip_delay_s = 21.0 / kFs;
  in.u_pulse1_m_s2 = -kAct;
  v_final = -c.d * c.v0;
  in.v_final_m_s = v_final;
  // The free-mass guess, as the controller makes it.
  const double d2 = in.flip_delay_s;
  const double a_before = kAct + c.a0;
  const PulsePlan guess = plan_pulses_from(c.v0 * d2 + 0.5 * a_before * d2 * d2,
                                           c.v0 + a_before * d2, c.d * c.v0, c.a0, kAct);
  in.tau2_guess_s = guess.tau2_s;
  in.tau3_guess_s = guess.tau3_s;
  return in;
}

// Integrates the sequence exactly (RK4) and returns the total displacement and velocity at the
// end of tau3.
Full integrate(const Plant& p, const ModelPlanInput& in, double tau2, double tau3) {
  Full s{0.0, in.v_free_m_s, in.start.f_m_s2, in.start.x_m, in.start.v_m_s};
  s = rk4(s, p, in.u_before_m_s2, in.a_free_m_s2, in.flip_delay_s);
  s = rk4(s, p, in.u_pulse1_m_s2, in.a_free_m_s2, tau2);
  s = rk4(s, p, -in.u_pulse1_m_s2, in.a_free_m_s2, tau3);
  return s;
}

TEST(ModelPlan, ReturnsToTheResonanceWithTheRequestedVelocityOverAGridOfPlants) {
  int cases = 0;
  // Speeds whose sequence (about 4 v0 / a_act) fits the default max_sequence_s of 0.15 s.
  for (const double v0 : {0.5e-6, 2e-6, 5e-6, 9e-6, 12e-6}) {
    for (const double a0 : {-80e-6, 0.0, 80e-6}) {
      // (D = 0, arriving at rest, is not reachable on every suspension: on a 2 Hz, Q 3 one at
      // 12 um/s the slowest arrival at the resonance is 0.9 um/s (D = 0.075), and the plan is
      // refused. D = 0 is
      // tested on the default suspension below.)
      for (const double d : {0.1, 0.2, 0.3}) {
        for (const double f0 : {0.5, 1.0, 2.0}) {
          for (const double q : {3.0, 10.0, 100.0}) {
            const Case c{v0, a0, d, f0, q};
            const Plant p{f0, q, 2000.0};
            const ActuatedModel m(f0, q, 2000.0, kFs);
            double v_final = 0.0;
            const ModelPlanInput in = input_for(c, m, v_final);
            const ModelPlan plan = plan_with_model(m, in);
            ASSERT_TRUE(plan.feasible)
                << "v0 " << v0 << " a0 " << a0 << " D " << d << " f0 " << f0 << " Q " << q;
            EXPECT_LE(plan.iterations, 6);
            const Full end = integrate(p, in, plan.tau2_s, plan.tau3_s);
            const double y = end.xf + (end.x - in.start.x_m);
            const double v = end.vf + end.v;
            // Back at the resonance to a thousandth of a line width, at the requested speed
            // to 1e-4 of v0.
            EXPECT_NEAR(y, 0.0, 1e-12)
                << "v0 " << v0 << " a0 " << a0 << " D " << d << " f0 " << f0 << " Q " << q;
            EXPECT_NEAR(v, v_final, 1e-4 * v0)
                << "v0 " << v0 << " a0 " << a0 << " D " << d << " f0 " << f0 << " Q " << q;
            ++cases;
          }
        }
      }
    }
  }
  EXPECT_EQ(cases, 405);
}

// The model strategy's full plan: pulse 1 starts at a_act and is raised to a stronger pulse
// after early_s, and the sequence ends with the glide of terminal_margin under the hold command.
// Integrated exactly with the hold computed from the state, the length reaches the resonance at
// the end of the glide with the aimed velocity. (The model takes the hold's coil lag into account
// only at the glide's start; the lag behind the slowly changing hold command itself leaves
// errors of tens of picometres, far inside the line width.)
TEST(ModelPlan, ReachesTheResonanceAtTheEndOfTheGlideWithStrongerPulses) {
  constexpr double kPulse = 5.0 * kAct;
  int cases = 0;
  for (const double v0 : {1e-6, 5e-6, 12e-6}) {
    for (const double a0 : {-80e-6, 0.0, 80e-6}) {
      for (const Plant p : {Plant{1.0, 10.0, 2000.0}, Plant{2.0, 3.0, 2000.0}}) {
        const ActuatedModel m(p.f0_hz, p.q, p.coil_hz, kFs);
        double unused = 0.0;
        ModelPlanInput in = input_for(Case{v0, a0, 0.1, p.f0_hz, p.q}, m, unused);
        const TerminalMargin t = terminal_margin(v0, 0.1, kPulse, 1.0);
        ASSERT_GT(t.glide_s, 0.0);
        in.u_pulse1_early_m_s2 = -kAct;
        in.early_s = 30.0 / kFs;
        in.u_pulse1_m_s2 = -kPulse;
        in.v_final_m_s = -t.aim * v0;
        in.glide_s = t.glide_s;
        const double d2 = in.flip_delay_s;
        const double a_before = kAct + a0;
        const PulsePlan guess = plan_pulses_from(v0 * d2 + 0.5 * a_before * d2 * d2 - t.glide_m,
                                                 v0 + a_before * d2, t.approach_m_s, a0, kPulse);
        in.tau2_guess_s = guess.tau2_s;
        in.tau3_guess_s = guess.tau3_s;
        const ModelPlan plan = plan_with_model(m, in);
        ASSERT_TRUE(plan.feasible) << "v0 " << v0 << " a0 " << a0 << " f0 " << p.f0_hz;
        Full s{0.0, in.v_free_m_s, in.start.f_m_s2, in.start.x_m, in.start.v_m_s};
        s = rk4(s, p, in.u_before_m_s2, a0, d2);
        s = rk4(s, p, -kAct, a0, in.early_s);
        s = rk4(s, p, -kPulse, a0, plan.tau2_s - in.early_s);
        s = rk4(s, p, kPulse, a0, plan.tau3_s);
        // At the glide's gate: short of the resonance (y > 0 on the departure side), coming in.
        EXPECT_GT(s.xf + (s.x - in.start.x_m), 0.0);
        EXPECT_LT(s.vf + s.v, 0.0);
        s = rk4(s, p, 0.0, a0, t.glide_s, true);
        EXPECT_NEAR(s.xf + (s.x - in.start.x_m), 0.0, 1e-10)
            << "v0 " << v0 << " a0 " << a0 << " f0 " << p.f0_hz;
        EXPECT_NEAR(s.vf + s.v, in.v_final_m_s, 1e-3 * v0)
            << "v0 " << v0 << " a0 " << a0 << " f0 " << p.f0_hz;
        ++cases;
      }
    }
  }
  EXPECT_EQ(cases, 18);
}

TEST(ModelPlan, ArrivesAtRestWhenAskedOnTheDefaultSuspension) {
  const Plant p{1.0, 10.0, 2000.0};
  const ActuatedModel m(1.0, 10.0, 2000.0, kFs);
  for (const double v0 : {0.5e-6, 2e-6, 5e-6, 10e-6}) {
    double v_final = 0.0;
    const ModelPlanInput in = input_for(Case{v0, 0.0, 0.0, 1.0, 10.0}, m, v_final);
    const ModelPlan plan = plan_with_model(m, in);
    ASSERT_TRUE(plan.feasible) << "v0 " << v0;
    const Full end = integrate(p, in, plan.tau2_s, plan.tau3_s);
    EXPECT_NEAR(end.xf + (end.x - in.start.x_m), 0.0, 1e-12) << "v0 " << v0;
    EXPECT_NEAR(end.vf + end.v, 0.0, 1e-4 * v0) << "v0 " << v0;
  }
}

// What the model is for: at 9 um/s on a 1 Hz, Q 10 suspension the free-mass plan brings the
// cavity back far from D (the pull-back of the displaced mirror), the model's plan at D.
TEST(ModelPlan, CorrectsWhatTheFreeMassPlanMissesOnASuspendedMirror) {
  const Case c{9e-6, 0.0, 0.1, 1.0, 10.0};
  const Plant p{1.0, 10.0, 2000.0};
  const ActuatedModel m(1.0, 10.0, 2000.0, kFs);
  double v_final = 0.0;
  const ModelPlanInput in = input_for(c, m, v_final);
  // The free-mass plan, integrated on the suspended mirror: where it passes the resonance.
  const Full free_mass = integrate(p, in, in.tau2_guess_s, in.tau3_guess_s);
  const double y_free = free_mass.xf + (free_mass.x - in.start.x_m);
  // It misses the resonance by tens of line widths.
  EXPECT_GT(std::fabs(y_free), 10e-9) << y_free;
  const ModelPlan plan = plan_with_model(m, in);
  ASSERT_TRUE(plan.feasible);
  const Full end = integrate(p, in, plan.tau2_s, plan.tau3_s);
  EXPECT_NEAR((end.vf + end.v) / c.v0, -c.d, 1e-4);
}

TEST(ModelPlan, RefusesAnUnreachablePlan) {
  const ActuatedModel m(1.0, 10.0, 2000.0, kFs);
  ModelPlanInput in;
  in.v_free_m_s = 5e-6;
  in.a_free_m_s2 = -2.0 * kAct;  // the own acceleration overwhelms the pulses
  in.u_pulse1_m_s2 = -kAct;
  in.u_before_m_s2 = kAct;
  in.v_final_m_s = -0.5e-6;
  in.tau2_guess_s = 0.03;
  in.tau3_guess_s = 0.01;
  EXPECT_FALSE(plan_with_model(m, in).feasible);
  in.tau2_guess_s = std::nan("");
  EXPECT_FALSE(plan_with_model(m, in).feasible);
}

}  // namespace
}  // namespace gl::lock
