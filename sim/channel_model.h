// Continuous-time channel models of an IMU rate channel and their exact sampled simulation.
//
// A ContinuousModel is a transfer function from factored sections (plus optional raw
// polynomials and a pure delay):
//
//   H(s) = gain * prod(numerator sections) * Nraw(s) / (prod(denominator sections) * Draw(s))
//          * exp(-s * delay_s),                                           s = j*2*pi*f_hz
//
//   first-order section  (f_hz):        1 + s/w                      w = 2*pi*f_hz
//   second-order section (f_hz, zeta):  s^2/w^2 + 2*zeta*s/w + 1
//
// Sections have unit gain at DC, so `gain` is the DC gain (when no raw polynomial changes it).
// Raw polynomials are in s (rad/s), highest power first, as in MATLAB `tf` or
// scipy.signal.lti: {c0, c1, c2} means c0*s^2 + c1*s + c2.
// A numerator section may have a negative f_hz or zeta (right-half-plane zeros); denominator
// sections need f_hz > 0 and zeta > 0, and the whole model must be strictly stable and proper
// (numerator degree <= denominator degree), so that a tone's steady state exists.
//
// SampledSystem simulates the model EXACTLY at the sample instants for an analytic input u(t):
//   x_{k+1} = Ad x_k + integral_0^T expm(A (T - tau)) B u(t_k + tau - delay_s) dtau
//   y_k     = C x_k + D u(t_k - delay_s)
// with Ad = expm(A T) and the convolution integral done by Gauss-Legendre quadrature whose
// order is chosen from the model's and the sample rate's time scales so that the quadrature
// error is below ~1e-12 of the input amplitude for any input up to the Nyquist frequency.
// Steps containing a breakpoint of the input (a kink, e.g. where a sweep segment starts) are
// split there, so piecewise-smooth inputs are simulated exactly too. The delay is exact because
// the input is evaluated at t - delay_s.
#pragma once

#include <Eigen/Dense>
#include <complex>
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

namespace sweepbench::sim {

// A signal known in closed form: the simulator evaluates it wherever it needs to.
struct AnalyticSignal {
  std::function<double(double t_s)> value;
  // Sorted times where the value or its derivatives may be discontinuous (quadrature is split
  // there). Empty for a signal smooth everywhere.
  std::vector<double> breakpoints_s;
  // The value is exactly 0 for t_s < zero_before_s, so a simulation may start from rest at any
  // earlier time. Must be finite.
  double zero_before_s = 0.0;
};

struct ModelSection {
  int order = 1;      // 1 or 2
  double f_hz = 1.0;  // corner / natural frequency in Hz
  double zeta = 1.0;  // damping ratio (second order only)

  static ModelSection first(double f_hz) { return {1, f_hz, 0.0}; }
  static ModelSection second(double f_hz, double zeta) { return {2, f_hz, zeta}; }
};

// A single-input single-output state-space realisation (continuous time, SI units: rad/s).
struct StateSpace {
  Eigen::MatrixXd a;
  Eigen::VectorXd b;
  Eigen::RowVectorXd c;
  double d = 0.0;
  int order() const { return static_cast<int>(a.rows()); }
};

class ContinuousModel {
 public:
  // H(s) = 1 (the "ideal" preset).
  ContinuousModel();
  // Throws std::invalid_argument naming the bad part (e.g. "denominator[1].zeta must be > 0",
  // "model is improper: numerator degree 3 > denominator degree 2", "model is not stable").
  ContinuousModel(double gain, std::vector<ModelSection> numerator,
                  std::vector<ModelSection> denominator, std::vector<double> numerator_poly = {},
                  std::vector<double> denominator_poly = {}, double delay_s = 0.0,
                  std::string name = "custom");

  // Presets (parameters documented here because tests and scenarios rely on them):
  //  "paper"    PAPER.md's reference model, delay 0:
  //             H = (s^2/wz^2 + 2 zz s/wz + 1) / ((s^2/wp^2 + 2 zp s/wp + 1)(1 + s/wr)),
  //             fz = 191.668014 Hz, zz = 0.0665098891, fp = 204.613800 Hz, zp = 0.224972421,
  //             fr = 337.916214 Hz. -3 dB near 141.3 Hz.
  //  "ideal"    H = 1.
  //  "mems"     second-order low-pass fn = 300 Hz, zeta = 0.6, plus a 1.0 ms pure delay; meant
  //             for a 4 kHz internal rate and a 1 kHz output.
  //  "wideband" second-order low-pass fn = 1500 Hz, zeta = 0.7 (+0.002 dB, -9.7 deg at 180 Hz):
  //             almost ideal, for sweeps up to 0.9 of a 400 Hz output's Nyquist frequency.
  //  "isolator" "paper" times a resonant rubber-isolator pair,
  //             (s^2/wi^2 + 2*0.0707107*s/wi + 1) / (s^2/wi^2 + 2*0.05*s/wi + 1), fi = 60 Hz:
  //             the pair alone peaks at +3.01 dB at 60 Hz (ratio of the dampings), the whole
  //             model at about +2.7 dB; away from 60 Hz the pair is ~0 dB.
  // Throws std::invalid_argument listing the known names.
  static ContinuousModel preset(std::string_view name);
  static std::vector<std::string> preset_names();

  // Exact frequency response at f_hz (any real f_hz, including the delay term).
  std::complex<double> response(double f_hz) const;
  // The same without the pure-delay factor (the rational part), so callers can unwrap phase
  // of the rational part and add the exact linear phase -360*f*delay_s themselves.
  std::complex<double> rational_response(double f_hz) const;

  // A realisation of the rational part (delay excluded): a cascade of small, individually
  // frequency-scaled controllable-form blocks, well conditioned for corners from mHz to MHz.
  const StateSpace& state_space() const { return ss_; }
  double delay_s() const { return delay_s_; }
  double gain() const { return gain_; }
  const std::string& name() const { return name_; }
  const std::vector<ModelSection>& numerator() const { return numerator_; }
  const std::vector<ModelSection>& denominator() const { return denominator_; }
  const std::vector<double>& numerator_poly() const { return numerator_poly_; }
  const std::vector<double>& denominator_poly() const { return denominator_poly_; }
  // One line, e.g. "paper: gain 1, num [2nd 191.668014 Hz zeta 0.0665098891], den [...]".
  std::string describe() const;

 private:
  void realise();

  double gain_ = 1.0;
  std::vector<ModelSection> numerator_;
  std::vector<ModelSection> denominator_;
  std::vector<double> numerator_poly_;
  std::vector<double> denominator_poly_;
  double delay_s_ = 0.0;
  std::string name_ = "ideal";
  StateSpace ss_;
};

// Gauss-Legendre nodes on [-1, 1] and their weights (n >= 1), to 1e-15.
void gauss_legendre(int n, std::vector<double>& nodes, std::vector<double>& weights);

class SampledSystem {
 public:
  // period_s: spacing of consecutive step() calls. quadrature_nodes = 0 picks the order
  // automatically (see the file comment); > 0 forces that many nodes per step.
  // Throws std::invalid_argument for a non-positive period or a signal without a value.
  SampledSystem(const ContinuousModel& model, double period_s, AnalyticSignal input,
                int quadrature_nodes = 0);

  // Puts the state at rest (x = 0). Exact when the delayed input is zero before the first
  // step's time, i.e. first t_s <= input.zero_before_s + delay_s.
  void reset();
  // Returns y(t_s) = C x(t_s) + D u(t_s - delay_s), then advances the state to t_s + period_s.
  // Consecutive calls must pass t_s spaced by period_s.
  double step(double t_s);

  int quadrature_nodes() const { return static_cast<int>(node_offsets_s_.size()); }
  double period_s() const { return period_s_; }

 private:
  // Adds the input integral over [lo_s, hi_s] (offsets from the step's start) to `acc`.
  void integrate_piece(double t_start_s, double lo_s, double hi_s, Eigen::VectorXd& acc) const;

  StateSpace ss_;
  double delay_s_ = 0.0;
  double period_s_ = 0.0;
  AnalyticSignal input_;
  Eigen::MatrixXd ad_;                  // expm(A T)
  Eigen::MatrixXd node_gain_;           // column i = w_i expm(A (T - tau_i)) B
  std::vector<double> node_offsets_s_;  // tau_i in (0, T)
  std::vector<double> gl_nodes_;        // reference nodes on [-1, 1] for split steps
  std::vector<double> gl_weights_;
  Eigen::VectorXd x_;
  Eigen::VectorXd x_next_;
  Eigen::VectorXd u_nodes_;
  std::size_t next_breakpoint_ = 0;  // first input breakpoint not yet passed
};

}  // namespace sweepbench::sim
