#include "dsp/morlet.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <stdexcept>

namespace sweepbench::dsp {
namespace {

// The kernel at sample n of a block, k_n = g(u_n) * exp(-j w u_n) with u_n = u_0 + n dt, is
// exp(quadratic in n), so k_{n+1} = k_n * s_n and s_{n+1} = s_n * q with the real constant
// q = exp(-dt^2/sigma^2): two multiplications per sample and no exp/sincos. Each block is anchored
// exactly, which bounds the rounding drift to a block's length (~1e-14).
template <std::size_t K>
void evaluate(const UniformView& x, const double* f_hz, double b_s, double sigma_t_s,
              MorletCoefficient* out, double support_sigmas) {
  // Frequency 0 gets W, dW/db and d2W/db2 (sums of x k, x k u, x k u^2); the others (noise
  // probes) only W. Plain real arithmetic: std::complex multiplication keeps a NaN-recovery path
  // that costs more than the arithmetic here.
  for (std::size_t i = 0; i < K; ++i) out[i] = MorletCoefficient{};
  const auto n_total = static_cast<std::ptrdiff_t>(x.value.size());
  if (n_total == 0 || !(sigma_t_s > 0.0)) return;
  const double n_centre = (b_s - x.t0_s) / x.dt_s;
  const double n_half = support_sigmas * sigma_t_s / x.dt_s;
  const std::ptrdiff_t n_lo = std::max<std::ptrdiff_t>(
      static_cast<std::ptrdiff_t>(std::ceil(n_centre - n_half)), 0);
  const std::ptrdiff_t n_hi = std::min<std::ptrdiff_t>(
      static_cast<std::ptrdiff_t>(std::floor(n_centre + n_half)), n_total - 1);

  const double dt = x.dt_s;
  const double inv_two_var = 1.0 / (2.0 * sigma_t_s * sigma_t_s);
  const double q = std::exp(-dt * dt / (sigma_t_s * sigma_t_s));
  std::array<double, K> omega;
  for (std::size_t i = 0; i < K; ++i) omega[i] = 2.0 * std::numbers::pi * f_hz[i];

  std::array<double, K> s0r{}, s0i{};  // sum x k
  double s1r = 0.0, s1i = 0.0;         // sum x k u   (frequency 0)
  double s2r = 0.0, s2i = 0.0;         // sum x k u^2 (frequency 0)
  double s3r = 0.0, s3i = 0.0;         // sum x k u^3 (frequency 0)
  double s4r = 0.0, s4i = 0.0;         // sum x k u^4 (frequency 0)
  double weight_present = 0.0;
  constexpr std::ptrdiff_t kBlock = 256;
  for (std::ptrdiff_t block = n_lo; block <= n_hi; block += kBlock) {
    const std::ptrdiff_t end = std::min(block + kBlock - 1, n_hi);
    const double u_start = x.t0_s + static_cast<double>(block) * dt - b_s;
    const double g_start = std::exp(-u_start * u_start * inv_two_var);
    const double r_start = std::exp(-(2.0 * u_start * dt + dt * dt) * inv_two_var);
    std::array<double, K> kr, ki, sr, si;
    for (std::size_t i = 0; i < K; ++i) {
      kr[i] = g_start * std::cos(omega[i] * u_start);
      ki[i] = -g_start * std::sin(omega[i] * u_start);
      sr[i] = r_start * std::cos(omega[i] * dt);
      si[i] = -r_start * std::sin(omega[i] * dt);
    }
    double g = g_start;
    double r = r_start;
    double u = u_start;
    const double* v = x.value.data() + block;
    for (std::ptrdiff_t n = 0; n <= end - block; ++n) {
      const double value = v[n];
      if (!std::isnan(value)) {
        weight_present += g;
        const double tr = value * kr[0], ti = value * ki[0];
        s0r[0] += tr;
        s0i[0] += ti;
        const double tur = tr * u, tui = ti * u;
        s1r += tur;
        s1i += tui;
        const double tuur = tur * u, tuui = tui * u;
        s2r += tuur;
        s2i += tuui;
        const double tuuur = tuur * u, tuuui = tuui * u;
        s3r += tuuur;
        s3i += tuuui;
        s4r += tuuur * u;
        s4i += tuuui * u;
        for (std::size_t i = 1; i < K; ++i) {
          s0r[i] += value * kr[i];
          s0i[i] += value * ki[i];
        }
      }
      for (std::size_t i = 0; i < K; ++i) {
        const double nr = kr[i] * sr[i] - ki[i] * si[i];
        const double ni = kr[i] * si[i] + ki[i] * sr[i];
        kr[i] = nr;
        ki[i] = ni;
        sr[i] *= q;
        si[i] *= q;
      }
      g *= r;
      r *= q;
      u += dt;
    }
  }
  const double weight_full = std::sqrt(2.0 * std::numbers::pi) * sigma_t_s / dt;
  const double norm = 2.0 / weight_full;
  const double coverage = std::clamp(weight_present / weight_full, 0.0, 1.0);
  for (std::size_t i = 0; i < K; ++i) {
    out[i].w = norm * std::complex<double>(s0r[i], s0i[i]);
    out[i].coverage = coverage;
  }
  // With a = u/s^2 + j w (u_n = t_n - b), the b-derivatives of x_n g(u_n) exp(-j w u_n) are
  // a, a^2 - 1/s^2, a^3 - 3 a / s^2 and a^4 - 6 a^2 / s^2 + 3 / s^4 times the same.
  const double iv = 1.0 / (sigma_t_s * sigma_t_s);
  const std::complex<double> jw(0.0, omega[0]);
  const std::complex<double> s0(s0r[0], s0i[0]), s1(s1r, s1i), s2(s2r, s2i), s3(s3r, s3i),
      s4(s4r, s4i);
  const std::complex<double> a1 = s1 * iv + jw * s0;                              // sum a
  const std::complex<double> a2 = s2 * iv * iv + 2.0 * jw * iv * s1 + jw * jw * s0;  // sum a^2
  const std::complex<double> a3 = s3 * iv * iv * iv + 3.0 * jw * iv * iv * s2 +
                                  3.0 * jw * jw * iv * s1 + jw * jw * jw * s0;      // sum a^3
  const std::complex<double> jw2 = jw * jw;
  const std::complex<double> a4 = s4 * iv * iv * iv * iv + 4.0 * jw * iv * iv * iv * s3 +
                                  6.0 * jw2 * iv * iv * s2 + 4.0 * jw2 * jw * iv * s1 +
                                  jw2 * jw2 * s0;                                    // sum a^4
  out[0].dw_db = norm * a1;
  out[0].d2w_db2 = norm * (a2 - iv * s0);
  out[0].d3w_db3 = norm * (a3 - 3.0 * iv * a1);
  out[0].d4w_db4 = norm * (a4 - 6.0 * iv * a2 + 3.0 * iv * iv * s0);
}

}  // namespace

MorletCoefficient morlet_coefficient(const UniformView& x, double f_hz, double b_s,
                                     double sigma_t_s, double support_sigmas) {
  MorletCoefficient out;
  evaluate<1>(x, &f_hz, b_s, sigma_t_s, &out, support_sigmas);
  return out;
}

void morlet_coefficients(const UniformView& x, std::span<const double> f_hz, double b_s,
                         double sigma_t_s, std::span<MorletCoefficient> out,
                         double support_sigmas) {
  if (out.size() < f_hz.size() || f_hz.size() > kMaxMorletFrequencies)
    throw std::invalid_argument("morlet_coefficients: at most 4 frequencies, out large enough");
  switch (f_hz.size()) {
    case 0: return;
    case 1: return evaluate<1>(x, f_hz.data(), b_s, sigma_t_s, out.data(), support_sigmas);
    case 2: return evaluate<2>(x, f_hz.data(), b_s, sigma_t_s, out.data(), support_sigmas);
    case 3: return evaluate<3>(x, f_hz.data(), b_s, sigma_t_s, out.data(), support_sigmas);
    default: return evaluate<4>(x, f_hz.data(), b_s, sigma_t_s, out.data(), support_sigmas);
  }
}

double paper_normalisation_factor(double sigma_t_s, double dt_s) {
  // Paper: W_p = (1/sqrt(a*sqrt(pi))) * sum_n x_n conj(psi((n - b/dt)/a)), a = sigma_t/dt samples.
  // Ours: W = (2 dt / (sqrt(2 pi) sigma_t)) * (same sum). So W_p = W * sqrt(2 pi) a / (2 sqrt(a sqrt(pi))).
  const double a = sigma_t_s / dt_s;
  return std::sqrt(2.0 * std::numbers::pi) * a / (2.0 * std::sqrt(a * std::sqrt(std::numbers::pi)));
}

}  // namespace sweepbench::dsp
