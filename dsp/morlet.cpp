#include "dsp/morlet.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

#define SWEEPBENCH_MORLET_KERNEL
#include "dsp/morlet_kernel.h"

namespace sweepbench::dsp {
namespace morlet_detail {

void sums_two_lanes(std::size_t frequencies, int derivatives, const SumsInput& in, Sums& out) {
  sums_for<2>(frequencies, derivatives, in, out);
}

bool four_lanes_available() {
#if defined(SWEEPBENCH_MORLET_AVX2)
  static const bool available = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return available;
#else
  return false;
#endif
}

}  // namespace morlet_detail

namespace {

using morlet_detail::Sums;
using morlet_detail::SumsInput;

// W and its derivatives up to `derivatives` from the sums (frequency 0), W alone for the probes.
void finish(const Sums& s, std::size_t count, const double* f_hz, double sigma_t_s, double dt,
            int derivatives, MorletCoefficient* out) {
  const double weight_full = std::sqrt(2.0 * std::numbers::pi) * sigma_t_s / dt;
  const double norm = 2.0 / weight_full;
  const double coverage = std::clamp(s.weight / weight_full, 0.0, 1.0);
  for (std::size_t i = 0; i < count; ++i) {
    out[i].w = norm * std::complex<double>(s.s0r[i], s.s0i[i]);
    out[i].coverage = coverage;
  }
  if (derivatives <= 0) return;
  // With a = u/s^2 + j w (u_n = t_n - b), the b-derivatives of x_n g(u_n) exp(-j w u_n) are
  // a, a^2 - 1/s^2, a^3 - 3 a / s^2 and a^4 - 6 a^2 / s^2 + 3 / s^4 times the same.
  const double iv = 1.0 / (sigma_t_s * sigma_t_s);
  const std::complex<double> jw(0.0, 2.0 * std::numbers::pi * f_hz[0]);
  const std::complex<double> s0(s.s0r[0], s.s0i[0]);
  const std::complex<double> s1(s.spr[0], s.spi[0]);
  const std::complex<double> a1 = s1 * iv + jw * s0;  // sum a
  out[0].dw_db = norm * a1;
  if (derivatives == 1) return;
  const std::complex<double> s2(s.spr[1], s.spi[1]);
  const std::complex<double> s3(s.spr[2], s.spi[2]);
  const std::complex<double> s4(s.spr[3], s.spi[3]);
  const std::complex<double> a2 = s2 * iv * iv + 2.0 * jw * iv * s1 + jw * jw * s0;  // sum a^2
  const std::complex<double> a3 = s3 * iv * iv * iv + 3.0 * jw * iv * iv * s2 +
                                  3.0 * jw * jw * iv * s1 + jw * jw * jw * s0;  // sum a^3
  const std::complex<double> jw2 = jw * jw;
  const std::complex<double> a4 = s4 * iv * iv * iv * iv + 4.0 * jw * iv * iv * iv * s3 +
                                  6.0 * jw2 * iv * iv * s2 + 4.0 * jw2 * jw * iv * s1 +
                                  jw2 * jw2 * s0;  // sum a^4
  out[0].d2w_db2 = norm * (a2 - iv * s0);
  out[0].d3w_db3 = norm * (a3 - 3.0 * iv * a1);
  out[0].d4w_db4 = norm * (a4 - 6.0 * iv * a2 + 3.0 * iv * iv * s0);
}

void evaluate(int lanes, const UniformView& x, const double* f_hz, std::size_t count, double b_s,
              double sigma_t_s, MorletCoefficient* out, double support_sigmas, int derivatives) {
  for (std::size_t i = 0; i < count; ++i) out[i] = MorletCoefficient{};
  const auto n_total = static_cast<std::ptrdiff_t>(x.value.size());
  if (count == 0 || n_total == 0 || !(sigma_t_s > 0.0)) return;
  const double n_centre = (b_s - x.t0_s) / x.dt_s;
  const double n_half = support_sigmas * sigma_t_s / x.dt_s;
  SumsInput in;
  in.v = x.value.data();
  in.n_lo = std::max<std::ptrdiff_t>(static_cast<std::ptrdiff_t>(std::ceil(n_centre - n_half)), 0);
  in.n_hi = std::min<std::ptrdiff_t>(static_cast<std::ptrdiff_t>(std::floor(n_centre + n_half)),
                                     n_total - 1);
  in.t0_s = x.t0_s;
  in.dt_s = x.dt_s;
  in.b_s = b_s;
  in.sigma_t_s = sigma_t_s;
  in.f_hz = f_hz;
  Sums sums;
#if defined(SWEEPBENCH_MORLET_AVX2)
  if (lanes == 4)
    morlet_detail::sums_four_lanes_avx2(count, derivatives, in, sums);
  else
    morlet_detail::sums_two_lanes(count, derivatives, in, sums);
#else
  (void)lanes;
  morlet_detail::sums_two_lanes(count, derivatives, in, sums);
#endif
  finish(sums, count, f_hz, sigma_t_s, x.dt_s, derivatives, out);
}

int default_lanes() {
  return morlet_detail::four_lanes_available() ? 4 : 2;
}

}  // namespace

void morlet_detail::evaluate_with_lanes(int lanes, const UniformView& x,
                                        std::span<const double> f_hz, double b_s, double sigma_t_s,
                                        std::span<MorletCoefficient> out, double support_sigmas,
                                        int derivatives) {
  if (out.size() < f_hz.size() || f_hz.size() > kMaxMorletFrequencies)
    throw std::invalid_argument("morlet_coefficients: at most 4 frequencies, out large enough");
  if (lanes == 4 && !four_lanes_available())
    throw std::invalid_argument("morlet_coefficients: this CPU has no AVX2 and FMA");
  evaluate(lanes, x, f_hz.data(), f_hz.size(), b_s, sigma_t_s, out.data(), support_sigmas,
           derivatives);
}

MorletCoefficient morlet_coefficient(const UniformView& x, double f_hz, double b_s,
                                     double sigma_t_s, double support_sigmas, int derivatives) {
  MorletCoefficient out;
  evaluate(default_lanes(), x, &f_hz, 1, b_s, sigma_t_s, &out, support_sigmas, derivatives);
  return out;
}

void morlet_coefficients(const UniformView& x, std::span<const double> f_hz, double b_s,
                         double sigma_t_s, std::span<MorletCoefficient> out,
                         double support_sigmas) {
  if (out.size() < f_hz.size() || f_hz.size() > kMaxMorletFrequencies)
    throw std::invalid_argument("morlet_coefficients: at most 4 frequencies, out large enough");
  evaluate(default_lanes(), x, f_hz.data(), f_hz.size(), b_s, sigma_t_s, out.data(), support_sigmas,
           4);
}

double paper_normalisation_factor(double sigma_t_s, double dt_s) {
  // Paper: W_p = (1/sqrt(a*sqrt(pi))) * sum_n x_n conj(psi((n - b/dt)/a)), a = sigma_t/dt samples.
  // Ours: W = (2 dt / (sqrt(2 pi) sigma_t)) * (same sum). So W_p = W * sqrt(2 pi) a / (2 sqrt(a
  // sqrt(pi))).
  const double a = sigma_t_s / dt_s;
  return std::sqrt(2.0 * std::numbers::pi) * a / (2.0 * std::sqrt(a * std::sqrt(std::numbers::pi)));
}

}  // namespace sweepbench::dsp
