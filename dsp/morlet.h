// Complex Morlet wavelet coefficients, evaluated one (frequency, instant) at a time.
//
// Mother wavelet (PAPER.md): psi(u) = exp(j*w0*u) * exp(-u^2/2). At analysis frequency f the
// scale is a = w0 / (2*pi*f) seconds, so the window in time is a Gaussian of standard deviation
// sigma_t = a = w0 / (2*pi*f) and the wavelet's spectrum is a Gaussian of standard deviation
// sigma_f = 1 / (2*pi*sigma_t) = f / w0 around f. (The paper writes f = Fs*fc/a with a in
// samples and fc = w0/(2*pi); that is the same scale expressed in samples.)
//
// Normalisation (ours): amplitude-preserving,
//     W(f, b) = (2 / (sqrt(2*pi) * sigma_t)) * dt * sum_n x_n * exp(-(t_n-b)^2 / (2 sigma_t^2))
//                                                          * exp(-j*2*pi*f*(t_n - b))
// so that for x(t) = A*cos(2*pi*f*t + p), W(f, b) = A*exp(j*(2*pi*f*b + p)) up to the
// negative-frequency term, of relative size exp(-2*w0^2) (1e-22 at w0 = 5). The paper's
// normalisation 1/sqrt(a*sqrt(pi)) (unit energy, a in samples) differs by the real factor
// paper_normalisation_factor(); ratios and phase differences (all a Bode point needs) are the
// same under both.
//
// Because W is centred on b (the kernel is psi((t - b)/a), conjugated), arg W follows the signal's
// own phase at b; d(arg W)/db is the signal's instantaneous angular frequency there, and dW/db is
// exactly the coefficient of the signal's time derivative (the derivative moves onto the smooth
// kernel): that is how an angle reference becomes a rate reference without finite differences.
#pragma once

#include <complex>
#include <span>

namespace sweepbench::dsp {

// A uniformly sampled stretch of one stream: value[n] was taken at t0_s + n * dt_s (model times
// from the stream's clock fit, never raw arrival times). NaN marks a missing sample.
struct UniformView {
  double t0_s = 0.0;
  double dt_s = 1.0;
  std::span<const double> value;

  double t_end_s() const { return t0_s + dt_s * static_cast<double>(value.size()); }
};

struct MorletCoefficient {
  std::complex<double> w;        // W(f, b), amplitude-normalised as above
  std::complex<double> dw_db;    // dW/db in 1/s: the coefficient of dx/dt
  std::complex<double> d2w_db2;  // d2W/db2 in 1/s^2: the coefficient of d2x/dt2
  std::complex<double> d3w_db3;  // d3W/db3 in 1/s^3
  std::complex<double> d4w_db4;  // d4W/db4 in 1/s^4
  double coverage = 0.0;         // share of the window's Gaussian weight present in the data (0..1)
};

// Default half-width of the evaluated window in standard deviations: beyond 6 sigma the weight is
// below exp(-18) = 1.5e-8 of the peak, and the area left out is 2e-9.
inline constexpr double kMorletSupportSigmas = 6.0;

// Evaluates W and its b-derivatives up to `derivatives` (0, 1 or 4; the others are left 0, and
// each one fewer is less work per sample: W alone costs about half of all four) at (f_hz, b_s)
// with window sigma_t_s. W is the same (to rounding) whatever `derivatives` is. Samples outside the
// view or NaN contribute nothing (coverage says how much was missing). Does not allocate.
MorletCoefficient morlet_coefficient(const UniformView& x, double f_hz, double b_s,
                                     double sigma_t_s, double support_sigmas = kMorletSupportSigmas,
                                     int derivatives = 4);

// The same at up to kMaxMorletFrequencies frequencies sharing one instant and one window, in a
// single pass over the data (the probes of one Bode point). out[i] belongs to f_hz[i]; only out[0]
// carries the derivatives (the others are noise probes: their dw_db and d2w_db2 are left 0).
inline constexpr std::size_t kMaxMorletFrequencies = 4;
void morlet_coefficients(const UniformView& x, std::span<const double> f_hz, double b_s,
                         double sigma_t_s, std::span<MorletCoefficient> out,
                         double support_sigmas = kMorletSupportSigmas);

// The inner loop takes 2 samples per step (2-double vectors: SSE2, NEON) on any CPU, and 4 (AVX2
// with FMA, x86-64 only) where the CPU has them, chosen once at run time: 2.4 times fewer
// instructions for a Bode point's sums. The two differ only by rounding (the order of the
// additions, fused multiply-adds): relative 1e-15 of the sums of |terms|.
namespace morlet_detail {
bool four_lanes_available();
// morlet_coefficients with a given inner loop (lanes 2, or 4 where four_lanes_available(); else
// std::invalid_argument): for tests and benchmarks.
void evaluate_with_lanes(int lanes, const UniformView& x, std::span<const double> f_hz, double b_s,
                         double sigma_t_s, std::span<MorletCoefficient> out,
                         double support_sigmas = kMorletSupportSigmas, int derivatives = 4);
}  // namespace morlet_detail

// sigma_t for a given w0 at f, and back.
inline double morlet_sigma_t_s(double w0, double f_hz) {
  return w0 / (2.0 * 3.14159265358979323846 * f_hz);
}
inline double morlet_w0(double sigma_t_s, double f_hz) {
  return 2.0 * 3.14159265358979323846 * f_hz * sigma_t_s;
}

// W_paper = factor * W_ours for the paper's unit-energy normalisation with a in samples
// (a = sigma_t / dt): factor = sqrt(2*pi) * a / (2 * sqrt(a * sqrt(pi))).
double paper_normalisation_factor(double sigma_t_s, double dt_s);

}  // namespace sweepbench::dsp
