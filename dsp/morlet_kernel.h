// Internal to dsp/morlet.cpp and dsp/morlet_avx2.cpp: the inner loop of the Morlet sums, written
// once for L consecutive samples per step. L = 2 is the baseline (SSE2 on x86-64, NEON on
// AArch64); L = 4 is compiled with -mavx2 -mfma into dsp/morlet_avx2.cpp and chosen at run time
// on x86-64 CPUs that have both. Everything below the entry points has internal linkage and uses
// no standard library templates, so that no copy compiled for AVX2 can be picked by the linker
// for code that also runs on CPUs without it.
//
// The kernel at sample n, k_n = g(u_n) exp(-j w u_n) with u_n = t_n - b, is kept as its Gaussian
// and its phasor: L samples on, g_{n+L} = g_n r_n with r_{n+L} = r_n q (the real constant
// q = exp(-L^2 dt^2 / sigma^2)), and the phasor turns by the constant exp(-j L w dt): no
// exp/sincos per sample, and the Gaussian is shared by all frequencies. Each block of 128 steps
// is anchored exactly, which bounds the rounding drift to 128 steps (~1e-14). The lanes are summed
// at the end, so the sums differ from a one-lane loop only in the order of their additions
// (relative differences ~1e-15 of the sum of |terms|); with L = 2 they are bit for bit those of
// the previous two-lane code.
#pragma once

#include <cstddef>
#include <cstdint>

namespace sweepbench::dsp::morlet_detail {

inline constexpr std::size_t kMaxFrequencies = 4;

// One evaluation: samples v[n_lo .. n_hi] (inclusive; NaN = missing) of a stream whose sample n
// sits at t0_s + n dt_s, the window centred on b_s, frequencies f_hz[0 .. K).
struct SumsInput {
  const double* v = nullptr;
  std::ptrdiff_t n_lo = 0;
  std::ptrdiff_t n_hi = -1;
  double t0_s = 0.0;
  double dt_s = 1.0;
  double b_s = 0.0;
  double sigma_t_s = 1.0;
  const double* f_hz = nullptr;
};

// sum x k per frequency (real, imaginary), sum x k u^p for p = 1 .. derivatives (frequency 0;
// the others stay 0), and the sum of g over the samples present.
struct Sums {
  double s0r[kMaxFrequencies] = {};
  double s0i[kMaxFrequencies] = {};
  double spr[4] = {};
  double spi[4] = {};
  double weight = 0.0;
};

// frequencies: 1 .. kMaxFrequencies; derivatives: 0, 1 or 4 (2 and 3 are computed as 4).
void sums_two_lanes(std::size_t frequencies, int derivatives, const SumsInput& in, Sums& out);
#if defined(SWEEPBENCH_MORLET_AVX2)
void sums_four_lanes_avx2(std::size_t frequencies, int derivatives, const SumsInput& in, Sums& out);
#endif

#if defined(SWEEPBENCH_MORLET_KERNEL)
namespace {

template <int L>
struct Lanes {
  typedef double V __attribute__((vector_size(8 * L)));
  typedef std::int64_t M __attribute__((vector_size(8 * L)));
};

template <int L>
[[gnu::always_inline]] inline typename Lanes<L>::V zero_nan(typename Lanes<L>::V x,
                                                            typename Lanes<L>::M present) {
  using V = typename Lanes<L>::V;
  using M = typename Lanes<L>::M;
  return __builtin_bit_cast(V, __builtin_bit_cast(M, x) & present);
}

template <int L>
[[gnu::always_inline]] inline double lane_sum(typename Lanes<L>::V v) {
  if constexpr (L == 2) return v[0] + v[1];
  if constexpr (L == 4) return (v[0] + v[1]) + (v[2] + v[3]);
}

template <int L, std::size_t K>
struct Window {
  using V = typename Lanes<L>::V;
  double dt = 0.0;
  double inv_two_var = 0.0;  // 1 / (2 sigma^2)
  V q = {};                  // exp(-L^2 dt^2 / sigma^2)
  V step_u = {};             // L dt
  double omega[K] = {};
  V turn_r[K] = {}, turn_i[K] = {};  // exp(-j L w dt)
  // For anchoring lanes 1 .. L-1 from lane 0 (L > 2): exp(-dt^2 / sigma^2), its L-th power, and
  // exp(-j w dt) per frequency.
  double c1 = 0.0, c_lanes = 0.0;
  double rot_r[K] = {}, rot_i[K] = {};
};

template <int L, std::size_t K>
Window<L, K> window(const double* f_hz, double dt, double sigma_t_s) {
  constexpr double kLanes = L;
  Window<L, K> win;
  win.dt = dt;
  win.inv_two_var = 1.0 / (2.0 * sigma_t_s * sigma_t_s);
  win.q += __builtin_exp(-(kLanes * kLanes) * dt * dt / (sigma_t_s * sigma_t_s));
  win.step_u += kLanes * dt;
  for (std::size_t i = 0; i < K; ++i) win.omega[i] = 2.0 * 3.14159265358979323846 * f_hz[i];
  if constexpr (L == 2) {
    for (std::size_t i = 0; i < K; ++i) {
      win.turn_r[i] += __builtin_cos(kLanes * win.omega[i] * dt);
      win.turn_i[i] += -__builtin_sin(kLanes * win.omega[i] * dt);
    }
  } else {
    win.c1 = __builtin_exp(-dt * dt / (sigma_t_s * sigma_t_s));
    win.c_lanes = 1.0;
    for (int lane = 0; lane < L; ++lane) win.c_lanes *= win.c1;
    for (std::size_t i = 0; i < K; ++i) {
      win.rot_r[i] = __builtin_cos(win.omega[i] * dt);
      win.rot_i[i] = -__builtin_sin(win.omega[i] * dt);
      double tr = win.rot_r[i], ti = win.rot_i[i];  // rot^L by squaring (L a power of 2)
      for (int power = 1; power < L; power *= 2) {
        const double sq_r = tr * tr - ti * ti;
        ti = 2.0 * tr * ti;
        tr = sq_r;
      }
      win.turn_r[i] += tr;
      win.turn_i[i] += ti;
    }
  }
  return win;
}

template <int L, std::size_t K>
struct Kernel {
  using V = typename Lanes<L>::V;
  V pr[K], pi[K];  // phasor exp(-j w u) per frequency
  V g, r, u;       // Gaussian, its step, u_n
};

// The kernel exactly at samples n .. n + L - 1, u0 = t_n - b: for L = 2 each lane from its own
// exp and sincos (as the two-lane code always did), for L > 2 lane 0 so and the others from it
// by the one-sample steps (a few roundings: 3 exp and K sincos per anchor instead of L times 2
// exp and K sincos, which matter for the short windows of the scalogram and the Newton steps).
template <int L, std::size_t K>
Kernel<L, K> anchor(const Window<L, K>& win, double u0) {
  constexpr double kLanes = L;
  Kernel<L, K> k;
  if constexpr (L == 2) {
    for (int lane = 0; lane < L; ++lane) {
      const double u = u0 + lane * win.dt;
      k.g[lane] = __builtin_exp(-u * u * win.inv_two_var);
      // g_{n+L} / g_n = exp(-((u + L dt)^2 - u^2) / (2 sigma^2))
      k.r[lane] = __builtin_exp(-(2.0 * kLanes * u * win.dt + kLanes * kLanes * win.dt * win.dt) *
                                win.inv_two_var);
      k.u[lane] = u;
      for (std::size_t i = 0; i < K; ++i) {
        k.pr[i][lane] = __builtin_cos(win.omega[i] * u);
        k.pi[i][lane] = -__builtin_sin(win.omega[i] * u);
      }
    }
  } else {
    // g(u + (l+1) dt) / g(u + l dt) = e1 c1^l, and r_l / r_0 = c_lanes^l.
    double g = __builtin_exp(-u0 * u0 * win.inv_two_var);
    double e = __builtin_exp(-(2.0 * u0 * win.dt + win.dt * win.dt) * win.inv_two_var);
    double r = __builtin_exp(-(2.0 * kLanes * u0 * win.dt + kLanes * kLanes * win.dt * win.dt) *
                             win.inv_two_var);
    double pr[K], pi[K];
    for (std::size_t i = 0; i < K; ++i) {
      pr[i] = __builtin_cos(win.omega[i] * u0);
      pi[i] = -__builtin_sin(win.omega[i] * u0);
    }
    for (int lane = 0; lane < L; ++lane) {
      k.g[lane] = g;
      k.r[lane] = r;
      k.u[lane] = u0 + lane * win.dt;
      g *= e;
      e *= win.c1;
      r *= win.c_lanes;
      for (std::size_t i = 0; i < K; ++i) {
        k.pr[i][lane] = pr[i];
        k.pi[i][lane] = pi[i];
        const double next_r = pr[i] * win.rot_r[i] - pi[i] * win.rot_i[i];
        pi[i] = pr[i] * win.rot_i[i] + pi[i] * win.rot_r[i];
        pr[i] = next_r;
      }
    }
  }
  return k;
}

template <int L, std::size_t K>
struct LaneSums {
  using V = typename Lanes<L>::V;
  V s0r[K] = {}, s0i[K] = {};
  V spr[4] = {}, spi[4] = {};
  V weight = {};
};

// Adds L samples x (0 where missing; present: which are) and steps the kernel. Inlined into the
// loop so that the kernel and the sums stay in registers as far as they fit.
template <int L, std::size_t K, int P>
[[gnu::always_inline]] inline void accumulate(typename Lanes<L>::V x, typename Lanes<L>::M present,
                                              const Window<L, K>& win, Kernel<L, K>& k,
                                              LaneSums<L, K>& s) {
  using V = typename Lanes<L>::V;
  s.weight += zero_nan<L>(k.g, present);
  const V xg = x * k.g;
#if defined(__FMA__)
  // With fused multiply-adds the real factor x g u^p is carried instead of the complex term: one
  // multiplication and two fused multiply-adds per power instead of two of each, and W's own sums
  // are contracted alike whatever P is.
  s.s0r[0] += xg * k.pr[0];
  s.s0i[0] += xg * k.pi[0];
  V xgu = xg;
#pragma GCC unroll 4
  for (int p = 0; p < P; ++p) {
    xgu *= k.u;
    s.spr[p] += xgu * k.pr[0];
    s.spi[p] += xgu * k.pi[0];
  }
#else
  V tr = xg * k.pr[0], ti = xg * k.pi[0];
  s.s0r[0] += tr;
  s.s0i[0] += ti;
#pragma GCC unroll 4
  for (int p = 0; p < P; ++p) {
    tr *= k.u;
    ti *= k.u;
    s.spr[p] += tr;
    s.spi[p] += ti;
  }
#endif
  // Unrolled, so that the arrays become registers (GCC does not unroll these at -O2).
#pragma GCC unroll 4
  for (std::size_t i = 1; i < K; ++i) {
    s.s0r[i] += xg * k.pr[i];
    s.s0i[i] += xg * k.pi[i];
  }
#pragma GCC unroll 4
  for (std::size_t i = 0; i < K; ++i) {
    const V nr = k.pr[i] * win.turn_r[i] - k.pi[i] * win.turn_i[i];
    k.pi[i] = k.pr[i] * win.turn_i[i] + k.pi[i] * win.turn_r[i];
    k.pr[i] = nr;
  }
  k.g *= k.r;
  k.r *= win.q;
  k.u += win.step_u;
}

template <int L, std::size_t K, int P>
void evaluate_sums(const SumsInput& in, Sums& out) {
  using V = typename Lanes<L>::V;
  using M = typename Lanes<L>::M;
  const Window<L, K> win = window<L, K>(in.f_hz, in.dt_s, in.sigma_t_s);
  LaneSums<L, K> sums;
  constexpr std::ptrdiff_t kBlock = 128 * L;  // samples per exact anchor
  for (std::ptrdiff_t block = in.n_lo; block <= in.n_hi; block += kBlock) {
    const std::ptrdiff_t end = block + kBlock - 1 < in.n_hi ? block + kBlock - 1 : in.n_hi;
    Kernel<L, K> k = anchor<L, K>(win, in.t0_s + static_cast<double>(block) * win.dt - in.b_s);
    std::ptrdiff_t n = block;
    for (; n + (L - 1) <= end; n += L) {
      V value;
      __builtin_memcpy(&value, in.v + n, sizeof value);
      const M present = value == value;
      accumulate<L, K, P>(zero_nan<L>(value, present), present, win, k, sums);
    }
    if (n <= end) {  // the last samples: the lanes past the end are missing
      double tail[L];
      for (int lane = 0; lane < L; ++lane)
        tail[lane] = n + lane <= end ? in.v[n + lane] : __builtin_nan("");
      V value;
      __builtin_memcpy(&value, tail, sizeof value);
      const M present = value == value;
      accumulate<L, K, P>(zero_nan<L>(value, present), present, win, k, sums);
    }
  }
  for (std::size_t i = 0; i < K; ++i) {
    out.s0r[i] = lane_sum<L>(sums.s0r[i]);
    out.s0i[i] = lane_sum<L>(sums.s0i[i]);
  }
  for (int p = 0; p < P; ++p) {
    out.spr[p] = lane_sum<L>(sums.spr[p]);
    out.spi[p] = lane_sum<L>(sums.spi[p]);
  }
  out.weight = lane_sum<L>(sums.weight);
}

template <int L, int P>
void sums_for_count(std::size_t frequencies, const SumsInput& in, Sums& out) {
  switch (frequencies) {
    case 1:
      return evaluate_sums<L, 1, P>(in, out);
    case 2:
      return evaluate_sums<L, 2, P>(in, out);
    case 3:
      return evaluate_sums<L, 3, P>(in, out);
    default:
      return evaluate_sums<L, 4, P>(in, out);
  }
}

template <int L>
void sums_for(std::size_t frequencies, int derivatives, const SumsInput& in, Sums& out) {
  if (derivatives <= 0) return sums_for_count<L, 0>(frequencies, in, out);
  if (derivatives == 1) return sums_for_count<L, 1>(frequencies, in, out);
  return sums_for_count<L, 4>(frequencies, in, out);
}

}  // namespace
#endif  // SWEEPBENCH_MORLET_KERNEL

}  // namespace sweepbench::dsp::morlet_detail
