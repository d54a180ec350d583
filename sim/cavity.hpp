// The simulated suspended Fabry-Perot cavity: free seismic motion, the suspended mirror under the
// actuator, time-domain optics exact for a moving mirror, PDH and transmission detection, and the
// 16-bit converters at 200 kHz. It is the plant of the simulated backend and of the studies.
//
// How one sample is computed (the signal chain, the error bound of each approximation, the
// cost, the subnormal flush, the arithmetic and reproducibility) is docs/simulator.md; what is
// modelled and why, docs/cavity-model.md.
//
// Real-time safety: the constructor allocates and throws; step() and all const accessors are
// noexcept, allocation-free and run on preallocated state.
#pragma once

#include <complex>
#include <cstdint>

#include "sim/cavity_options.hpp"
#include "sim/lanes.hpp"
#include "sim/optics_constants.hpp"
#include "sim/rng.hpp"
#include "sim/seismic.hpp"

namespace gl::sim {

// ADC codes of one sample.
struct AdcFrame {
  std::int16_t pdh;
  std::int16_t trans;
};

// The true state after the latest step (the instant the returned AdcFrame samples).
struct Truth {
  double t_s = 0.0;         // time since construction [s]
  double x_m = 0.0;         // length deviation from the nearest carrier resonance [m]
  double v_m_s = 0.0;       // length velocity [m/s]
  double a_own_m_s2 = 0.0;  // seismic + suspension acceleration, actuator excluded [m/s^2]
  double a_act_m_s2 = 0.0;  // actuator acceleration applied over the latest sample [m/s^2]
  double x_total_m = 0.0;   // length deviation from the resonance at x = 0 [m]
  // x_total_m = length_offset + x_free_m + x_actuated_m (each rounded once):
  double x_free_m = 0.0;      // free motion: own seismic minus the reference cavity's [m]
  double x_actuated_m = 0.0;  // the suspension's response to the actuator [m]
};

// A kinematic trajectory that replaces the seismic free motion (passage studies, tests):
// x_free(t) = x0 + v t + a t^2 / 2, t from the call of set_imposed_motion(). The actuator and
// suspension still act on top.
struct ImposedMotion {
  double x0_m = 0.0;
  double v_m_s = 0.0;
  double a_m_s2 = 0.0;
};

// The optical and analog signals of the latest step, before the ADC (tests, studies).
struct OpticalSignals {
  double trans_power_W = 0.0;  // transmitted power, carrier + sidebands [W]
  double pdh_error_W = 0.0;    // demodulated eps before detector gain and sign [W]
  double trans_V = 0.0;        // transmission detector output after its bandwidth [V]
  double pdh_V = 0.0;          // PDH output after the demodulator low-pass [V]
};

// The light level and the detectors' gains and offsets: what drifts in a lab while the cavity
// runs (laser power, input alignment and mode matching, a photodiode's gain). Cavity::
// set_light_level() changes them between samples; the field then follows with the cavity's
// storage time, as it does on a real cavity.
struct LightLevel {
  double laser_power_W = 0.0;       // power incident on the cavity [W]
  double trans_gain_V_per_W = 0.0;  // transmission photodetector gain [V/W]
  double pdh_gain_V_per_W = 0.0;    // PDH detector and mixer gain [V/W]
  double trans_offset_V = 0.0;      // transmission detector's dark offset [V]
  double pdh_offset_V = 0.0;        // PDH signal's offset [V]
};
LightLevel light_level_of(const CavityOptions& o) noexcept;

// Validated options with their optics constants, computed once: building many cavities of one
// configuration (a calibration sweep, one per passage) then skips the validation and the
// constants (a scan of the PDH response) each time. Throws as Cavity's constructor does.
struct PreparedCavity {
  explicit PreparedCavity(const CavityOptions& o);
  CavityOptions options;
  OpticsConstants constants;
};

class Cavity {
 public:
  // Throws std::invalid_argument naming the key (validate()) if the options are invalid.
  Cavity(const CavityOptions& o, std::uint64_t seed);
  Cavity(const PreparedCavity& p, std::uint64_t seed);

  // One sample: `dac_code` is the host's output for this sample (applied from the next one).
  // Returns the ADC codes at the end of the sample. Real-time safe.
  AdcFrame step(std::int16_t dac_code) noexcept;

  // Computed on demand from the state the step keeps (most users never look at it).
  Truth truth() const noexcept;
  const OpticalSignals& signals() const noexcept { return sig_; }
  const CavityOptions& options() const noexcept { return o_; }

  double adc_volts_per_code() const noexcept { return adc_V_per_code_; }
  double dac_codes_per_volt() const noexcept { return 1.0 / dac_V_per_code_; }
  // Static PDH slope at resonance as the ADC sees it [V/m], > 0 by construction, at the present
  // light level.
  double analytic_pdh_gain_V_per_m() const noexcept { return pdh_gain_V_per_m_; }
  // Transmission signal with the cavity held on resonance, at the ADC (its dark offset
  // included) [V], at the present light level.
  double analytic_trans_max_V() const noexcept { return trans_max_V_ + light_.trans_offset_V; }

  // The light level and the detectors (LightLevel), from the next sample on. Real-time safe:
  // rescales the input fields, the detector gains and their shot noise, without the options'
  // validation (the caller checks the values it drives towards: sim::PlantDrift).
  void set_light_level(const LightLevel& l) noexcept;
  const LightLevel& light_level() const noexcept { return light_; }
  // Amplitude storage time -2L / (c ln(r1 r2)) [s]; the power decays twice as fast.
  double storage_time_s() const { return storage_time_s_; }
  double round_trip_s() const { return k_.round_trip_s; }
  const OpticsConstants& optics() const noexcept { return k_; }

  // Laser on/off (ring-down): off removes carrier and sidebands at the input mirror.
  void set_input_enabled(bool on) noexcept;
  // Replaces the seismic free motion by a trajectory starting now (see ImposedMotion); the
  // seismic filter pauses and resumes from its state after clear_imposed_motion(). The length
  // jumps to x0 + the actuated part: call settle_optics() if the field should not see the jump.
  void set_imposed_motion(const ImposedMotion& m) noexcept;
  void clear_imposed_motion() noexcept;
  // Sets the intracavity field and the detector states to their steady state at the current
  // length (as if the cavity had been held there for many storage times).
  void settle_optics() noexcept;

 private:
  // The sidebands' contributions at one phase, as coefficients of the carrier field E (which
  // arrives last in a step): eps = eps_re Re E + eps_im Im E + eps_0 [W].
  struct SidebandTerms {
    double eps_re, eps_im, eps_0;
    double trans_W;  // transmitted sideband power [W]
    double refl_W;   // reflected sideband power [W]
  };
  // The next sample's motion, phase and sideband terms. They depend on the DAC code given with
  // the current step and on the free motion only, so step() prepares them at its end, off the
  // critical path of the next sample (field recursion -> outputs -> ADC).
  struct Prepared {
    double a_act = 0.0, xp = 0.0, vp = 0.0;  // actuator acceleration, actuated length, velocity
    double xf = 0.0, vf = 0.0, af = 0.0;     // free motion
    double x = 0.0;                          // total length [m]
    double imposed_t = 0.0;                  // time on the imposed trajectory [s]
    bool uses_seismic = false;               // the free motion is the pending seismic sample
    Lanes rt{1.0, 0.0};                      // e^{i dphi} per round trip
    Lanes q0{0.0, 0.0};                      // g e^{i phi} at the first round trip
    std::complex<double> p{1.0, 0.0};        // e^{i phi} at the sample instant, renormalised
    Lanes gp{0.0, 0.0};                      // g e^{i phi} at the sample instant
    SidebandTerms sb{};
  };

  SidebandTerms sideband_terms(double pr, double pi) const noexcept;
  // Optical signals and noise-free detector voltages for the field er + i ei at the sample
  // instant; sets sig_.trans_power_W, sig_.pdh_error_W and refl_power_W_.
  void compute_outputs(double er, double ei, const SidebandTerms& sb, double& trans_V,
                       double& pdh_V) noexcept;
  // Coil driver and suspension over the next sample, for the DAC code given now.
  void advance_mechanics(std::int16_t dac_code) noexcept;
  // next_ from the current state (idempotent: call again after changing the motion or input).
  void prepare_next() noexcept;
  void set_input_fields(bool on) noexcept;
  // Zeroes the decaying states below kTinyState (see Subnormal numbers).
  void flush_tiny_states() noexcept;
  static constexpr unsigned kFlushPeriod = 1024;
  static constexpr double kTinyState = 1e-200;

  CavityOptions o_;
  OpticsConstants k_;
  SeismicModel seismic_;
  NormalStream noise_rng_;

  // constants
  double dt_;
  double k_phase_;  // 4 pi / lambda [rad/m]
  double half_wavelength_, inv_half_wavelength_;
  double adc_V_per_code_, dac_V_per_code_, adc_code_per_V_;
  double a_per_V_;               // actuator acceleration per volt [m/s^2/V]
  double coil_beta_, coil_avg_;  // one-pole decay per sample, average factor
  double pend_phi_[4]{}, pend_gamma_[2]{};
  double pend_w0sq_, pend_damp_;
  double t1_, r1_, inv_r1_, r2_, g_, t2sq_;
  Lanes sb_gr_, sb_gi_;   // (Re G, Re G), (Im G, -Im G), G = g e^{i theta}
  double f_off_, f_res_;  // F(u) = f_off + f_res / (1 - g u) [1]
  double t1_over_r1_;     // t1 / r1 [1]
  Lanes demod2_;          // 2 (Im e^{-i psi}, Re e^{-i psi})
  double pdh_scale_;      // sign * pdh gain
  double pdh_gain_V_per_m_;
  double trans_max_V_;    // transmission signal on resonance, offset excluded [V]
  double h_nu_;           // the photon's energy [J]
  LightLevel light_{};    // the present light level and detectors
  bool input_on_ = true;  // set_input_enabled()
  double storage_time_s_;
  double alpha_t_, alpha_p_;                          // detector one-pole coefficients
  double sigma_t_e2_, sigma_p_e2_, shot_t_, shot_p_;  // noise variances per sample
  double sigma_t_e_, sigma_p_e_;                      // electronic noise std per sample
  double half_inv_t_e_, half_inv_p_e_;                // 0.5 / those (0 if 0)
  bool noisy_;                                        // any detector noise source on
  double ein_on_, es_on_;                             // sqrt of carrier and sideband powers
  double rt_samples_, inv_rt_samples_;                // round trip in samples, and 1 / it
  double taylor4_dphi_limit_;                         // |phase step| of the fast rotations [rad]

  // state
  // products of the input carrier and sideband amplitudes (set_input_enabled())
  double drive_ = 0.0;                     // t1 ein, the field entering per round trip [sqrt(W)]
  double refl_offset_ = 0.0;               // ein / r1 [sqrt(W)]
  double es_res_ = 0.0, es_off_ = 0.0;     // es f_res, es f_off [sqrt(W)]
  double sb_trans_t2_ = 0.0;               // T2 es^2 t1^2 [W]
  double refl_power_W_ = 0.0;              // DC reflected power, for shot noise [W]
  std::complex<double> e_{0.0, 0.0};       // intracavity field at the last round trip [sqrt(W)]
  std::complex<double> e_prev_{0.0, 0.0};  // ... and at the one before
  std::complex<double> p_{1.0, 0.0};       // e^{i phi} at the sample instant
  double s_event_ = 0.0;        // offset of the next round trip into the next sample [samples]
  double x_prev_ = 0.0;         // length at the last sample [m]
  double coil_V_ = 0.0;         // coil driver output at the end of the next sample [V]
  double xp_ = 0.0, vp_ = 0.0;  // actuated part of the length
  bool imposed_ = false;
  ImposedMotion imposed_motion_{};
  double imposed_t_ = 0.0;
  double y_t_ = 0.0, y_p_ = 0.0;  // detector filter states [V]
  bool seismic_pending_ = false;  // seismic_ holds a drawn sample no step has used yet
  double seismic_x_m_ = 0.0;      // seismic length of the last step that used it [m]
  double seismic_v_m_s_ = 0.0, seismic_a_m_s2_ = 0.0;  // ... its velocity and acceleration
  unsigned flush_count_ = 0;                           // samples since the last flush_tiny_states()
  Prepared next_{};
  // What truth() is computed from: the step count, the length at the latest sample and the
  // free motion and actuator acceleration of that sample (the suspension is xp_, vp_).
  std::uint64_t steps_ = 0;
  double truth_x_ = 0.0, truth_xf_ = 0.0, truth_vf_ = 0.0, truth_af_ = 0.0, truth_a_act_ = 0.0;
  OpticalSignals sig_{};
};

}  // namespace gl::sim
