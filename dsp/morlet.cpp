#include "dsp/morlet.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <numbers>
#include <stdexcept>

namespace sweepbench::dsp {
namespace {

// Two consecutive samples at a time, one per lane of a 2-double vector (SSE2 on baseline x86-64,
// NEON on AArch64; GCC/Clang vector extensions, so no intrinsics): every sum and recurrence below
// is one vector operation for two samples, which halves the work of the loop that dominates a
// Bode point. The lanes are summed at the end, so the sums differ from a one-lane loop only in
// the order of their additions (relative differences ~1e-15 of the sum of |terms|).
using Vec2 [[gnu::vector_size(16)]] = double;
using Mask2 [[gnu::vector_size(16)]] = std::int64_t;

Vec2 load2(const double* p) {
  Vec2 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
// x where x is a number, 0 where it is NaN (a missing sample then adds nothing).
Vec2 zero_nan(Vec2 x, Mask2 present) {
  return std::bit_cast<Vec2>(std::bit_cast<Mask2>(x) & present);
}
double lane_sum(Vec2 v) {
  return v[0] + v[1];
}

// The kernel at sample n, k_n = g(u_n) * exp(-j w u_n) with u_n = t_n - b, is kept as its
// Gaussian and its phasor: two samples on, g_{n+2} = g_n * r_n with r_{n+2} = r_n * q4 (the real
// constant q4 = exp(-4 dt^2 / sigma^2)), and the phasor turns by the constant exp(-j 2 w dt):
// no exp/sincos per sample, and the Gaussian is shared by all frequencies. Each block is
// anchored exactly, which bounds the rounding drift to a block's length (~1e-14).
template <std::size_t K>
struct KernelPair {
  Vec2 pr[K], pi[K];  // phasor exp(-j w u) per frequency
  Vec2 g, r, u;       // Gaussian, its step, u_n
};

// Frequency 0 gets W and its b-derivatives (sums of x k u^p, p = 0..4); the others (noise probes)
// only W.
template <std::size_t K>
struct LaneSums {
  Vec2 s0r[K] = {}, s0i[K] = {};
  Vec2 spr[4] = {}, spi[4] = {};  // sum x k u^p, p = 1..4 (frequency 0)
  Vec2 weight = {};               // sum of g over the samples present
};

template <std::size_t K>
struct Window {
  double dt = 0.0;
  double inv_two_var = 0.0;  // 1 / (2 sigma^2)
  Vec2 q4 = {};              // exp(-4 dt^2 / sigma^2)
  Vec2 two_dt = {};
  double omega[K] = {};
  Vec2 turn_r[K] = {}, turn_i[K] = {};  // exp(-j 2 w dt)
};

template <std::size_t K>
Window<K> window(const double* f_hz, double dt, double sigma_t_s) {
  Window<K> win;
  win.dt = dt;
  win.inv_two_var = 1.0 / (2.0 * sigma_t_s * sigma_t_s);
  const double q4 = std::exp(-4.0 * dt * dt / (sigma_t_s * sigma_t_s));
  win.q4 = Vec2{q4, q4};
  win.two_dt = Vec2{2.0 * dt, 2.0 * dt};
  for (std::size_t i = 0; i < K; ++i) {
    win.omega[i] = 2.0 * std::numbers::pi * f_hz[i];
    const double c = std::cos(2.0 * win.omega[i] * dt), s = -std::sin(2.0 * win.omega[i] * dt);
    win.turn_r[i] = Vec2{c, c};
    win.turn_i[i] = Vec2{s, s};
  }
  return win;
}

// The kernel pair exactly at samples (n, n + 1), u0 = t_n - b.
template <std::size_t K>
KernelPair<K> anchor(const Window<K>& win, double u0) {
  KernelPair<K> k;
  for (int lane = 0; lane < 2; ++lane) {
    const double u = u0 + lane * win.dt;
    k.g[lane] = std::exp(-u * u * win.inv_two_var);
    // g_{n+2} / g_n = exp(-((u + 2 dt)^2 - u^2) / (2 sigma^2))
    k.r[lane] = std::exp(-(4.0 * u * win.dt + 4.0 * win.dt * win.dt) * win.inv_two_var);
    k.u[lane] = u;
    for (std::size_t i = 0; i < K; ++i) {
      k.pr[i][lane] = std::cos(win.omega[i] * u);
      k.pi[i][lane] = -std::sin(win.omega[i] * u);
    }
  }
  return k;
}

// Adds the two samples x (0 where missing; present: which are) and steps the kernel. Inlined
// into the loop so that the kernel and the sums stay in registers as far as they fit.
template <std::size_t K>
[[gnu::always_inline]] inline void accumulate(Vec2 x, Mask2 present, const Window<K>& win,
                                              KernelPair<K>& k, LaneSums<K>& s) {
  s.weight += zero_nan(k.g, present);
  const Vec2 xg = x * k.g;
  Vec2 tr = xg * k.pr[0], ti = xg * k.pi[0];
  s.s0r[0] += tr;
  s.s0i[0] += ti;
  tr *= k.u;
  ti *= k.u;
  s.spr[0] += tr;
  s.spi[0] += ti;
  tr *= k.u;
  ti *= k.u;
  s.spr[1] += tr;
  s.spi[1] += ti;
  tr *= k.u;
  ti *= k.u;
  s.spr[2] += tr;
  s.spi[2] += ti;
  tr *= k.u;
  ti *= k.u;
  s.spr[3] += tr;
  s.spi[3] += ti;
  // Unrolled, so that the arrays become registers (GCC does not unroll these at -O2).
#pragma GCC unroll 4
  for (std::size_t i = 1; i < K; ++i) {
    s.s0r[i] += xg * k.pr[i];
    s.s0i[i] += xg * k.pi[i];
  }
#pragma GCC unroll 4
  for (std::size_t i = 0; i < K; ++i) {
    const Vec2 nr = k.pr[i] * win.turn_r[i] - k.pi[i] * win.turn_i[i];
    k.pi[i] = k.pr[i] * win.turn_i[i] + k.pi[i] * win.turn_r[i];
    k.pr[i] = nr;
  }
  k.g *= k.r;
  k.r *= win.q4;
  k.u += win.two_dt;
}

// W and its derivatives from the sums (frequency 0), W alone for the probes.
template <std::size_t K>
void finish(const LaneSums<K>& lanes, const double* omega, double sigma_t_s, double dt,
            MorletCoefficient* out) {
  const double weight_full = std::sqrt(2.0 * std::numbers::pi) * sigma_t_s / dt;
  const double norm = 2.0 / weight_full;
  const double coverage = std::clamp(lane_sum(lanes.weight) / weight_full, 0.0, 1.0);
  for (std::size_t i = 0; i < K; ++i) {
    out[i].w = norm * std::complex<double>(lane_sum(lanes.s0r[i]), lane_sum(lanes.s0i[i]));
    out[i].coverage = coverage;
  }
  // With a = u/s^2 + j w (u_n = t_n - b), the b-derivatives of x_n g(u_n) exp(-j w u_n) are
  // a, a^2 - 1/s^2, a^3 - 3 a / s^2 and a^4 - 6 a^2 / s^2 + 3 / s^4 times the same.
  const double iv = 1.0 / (sigma_t_s * sigma_t_s);
  const std::complex<double> jw(0.0, omega[0]);
  const std::complex<double> s0(lane_sum(lanes.s0r[0]), lane_sum(lanes.s0i[0]));
  const std::complex<double> s1(lane_sum(lanes.spr[0]), lane_sum(lanes.spi[0]));
  const std::complex<double> s2(lane_sum(lanes.spr[1]), lane_sum(lanes.spi[1]));
  const std::complex<double> s3(lane_sum(lanes.spr[2]), lane_sum(lanes.spi[2]));
  const std::complex<double> s4(lane_sum(lanes.spr[3]), lane_sum(lanes.spi[3]));
  const std::complex<double> a1 = s1 * iv + jw * s0;                                 // sum a
  const std::complex<double> a2 = s2 * iv * iv + 2.0 * jw * iv * s1 + jw * jw * s0;  // sum a^2
  const std::complex<double> a3 = s3 * iv * iv * iv + 3.0 * jw * iv * iv * s2 +
                                  3.0 * jw * jw * iv * s1 + jw * jw * jw * s0;  // sum a^3
  const std::complex<double> jw2 = jw * jw;
  const std::complex<double> a4 = s4 * iv * iv * iv * iv + 4.0 * jw * iv * iv * iv * s3 +
                                  6.0 * jw2 * iv * iv * s2 + 4.0 * jw2 * jw * iv * s1 +
                                  jw2 * jw2 * s0;  // sum a^4
  out[0].dw_db = norm * a1;
  out[0].d2w_db2 = norm * (a2 - iv * s0);
  out[0].d3w_db3 = norm * (a3 - 3.0 * iv * a1);
  out[0].d4w_db4 = norm * (a4 - 6.0 * iv * a2 + 3.0 * iv * iv * s0);
}

template <std::size_t K>
void evaluate(const UniformView& x, const double* f_hz, double b_s, double sigma_t_s,
              MorletCoefficient* out, double support_sigmas) {
  for (std::size_t i = 0; i < K; ++i) out[i] = MorletCoefficient{};
  const auto n_total = static_cast<std::ptrdiff_t>(x.value.size());
  if (n_total == 0 || !(sigma_t_s > 0.0)) return;
  const double n_centre = (b_s - x.t0_s) / x.dt_s;
  const double n_half = support_sigmas * sigma_t_s / x.dt_s;
  const std::ptrdiff_t n_lo =
      std::max<std::ptrdiff_t>(static_cast<std::ptrdiff_t>(std::ceil(n_centre - n_half)), 0);
  const std::ptrdiff_t n_hi = std::min<std::ptrdiff_t>(
      static_cast<std::ptrdiff_t>(std::floor(n_centre + n_half)), n_total - 1);

  const Window<K> win = window<K>(f_hz, x.dt_s, sigma_t_s);
  LaneSums<K> sums;
  const double* v = x.value.data();
  constexpr std::ptrdiff_t kBlock = 256;  // samples per exact anchor
  for (std::ptrdiff_t block = n_lo; block <= n_hi; block += kBlock) {
    const std::ptrdiff_t end = std::min(block + kBlock - 1, n_hi);  // last sample, inclusive
    KernelPair<K> k = anchor<K>(win, x.t0_s + static_cast<double>(block) * win.dt - b_s);
    std::ptrdiff_t n = block;
    for (; n + 1 <= end; n += 2) {
      const Vec2 value = load2(v + n);
      const Mask2 present = value == value;
      accumulate<K>(zero_nan(value, present), present, win, k, sums);
    }
    if (n == end) {  // an odd sample out: the second lane is missing
      const Vec2 value = {v[n], 0.0};
      const Mask2 present = {v[n] == v[n] ? -1 : 0, 0};
      accumulate<K>(zero_nan(value, present), present, win, k, sums);
    }
  }
  finish<K>(sums, win.omega, sigma_t_s, x.dt_s, out);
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
    case 0:
      return;
    case 1:
      return evaluate<1>(x, f_hz.data(), b_s, sigma_t_s, out.data(), support_sigmas);
    case 2:
      return evaluate<2>(x, f_hz.data(), b_s, sigma_t_s, out.data(), support_sigmas);
    case 3:
      return evaluate<3>(x, f_hz.data(), b_s, sigma_t_s, out.data(), support_sigmas);
    default:
      return evaluate<4>(x, f_hz.data(), b_s, sigma_t_s, out.data(), support_sigmas);
  }
}

double paper_normalisation_factor(double sigma_t_s, double dt_s) {
  // Paper: W_p = (1/sqrt(a*sqrt(pi))) * sum_n x_n conj(psi((n - b/dt)/a)), a = sigma_t/dt samples.
  // Ours: W = (2 dt / (sqrt(2 pi) sigma_t)) * (same sum). So W_p = W * sqrt(2 pi) a / (2 sqrt(a
  // sqrt(pi))).
  const double a = sigma_t_s / dt_s;
  return std::sqrt(2.0 * std::numbers::pi) * a / (2.0 * std::sqrt(a * std::sqrt(std::numbers::pi)));
}

}  // namespace sweepbench::dsp
