#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <numbers>
#include <vector>

#include "dsp/morlet.h"

using namespace sweepbench::dsp;

namespace {
constexpr double kPi = std::numbers::pi;

std::vector<double> Tone(double fs_hz, double seconds, double f_hz, double amplitude,
                         double phase_rad) {
  std::vector<double> x(static_cast<std::size_t>(fs_hz * seconds));
  for (std::size_t n = 0; n < x.size(); ++n)
    x[n] = amplitude * std::cos(2 * kPi * f_hz * static_cast<double>(n) / fs_hz + phase_rad);
  return x;
}
}  // namespace

TEST(Morlet, PureToneGivesItsAmplitudeAndPhaseAtItsFrequency) {
  const double fs = 400.0;
  // Up to 141 Hz at 400 Hz sampling; nearer Nyquist the image at fs - f leaks in (see the header).
  for (double f : {1.0, 17.3, 141.0}) {
    const auto x = Tone(fs, 40.0, f, 3.5, 0.7);
    const UniformView v{0.0, 1.0 / fs, x};
    const double b = 20.0;
    const auto c = morlet_coefficient(v, f, b, morlet_sigma_t_s(20.0, f));
    // W = A exp(j (2 pi f b + p)).
    EXPECT_NEAR(std::abs(c.w), 3.5, 3.5e-8) << f;  // 6-sigma support: 2e-9 of the area left out
    const double expected = std::remainder(2 * kPi * f * b + 0.7, 2 * kPi);
    EXPECT_NEAR(std::remainder(std::arg(c.w) - expected, 2 * kPi), 0.0, 1e-8) << f;
    EXPECT_NEAR(c.coverage, 1.0, 1e-8);
    // The phase derivative is the tone's angular frequency.
    EXPECT_NEAR(std::imag(c.dw_db / c.w) / (2 * kPi), f, 1e-9 * f);
  }
}

TEST(Morlet, OffFrequencyWeightIsTheWaveletsGaussianSpectrum) {
  // Reading a tone at f' != f gives exp(-(w0 (f - f')/f')^2 / 2) * A: the scale-frequency relation.
  const double fs = 2000.0, f = 50.0, w0 = 10.0;
  const auto x = Tone(fs, 20.0, f, 1.0, 0.0);
  const UniformView v{0.0, 1.0 / fs, x};
  const double f_read = 55.0;
  const double sigma = morlet_sigma_t_s(w0, f_read);
  const auto c = morlet_coefficient(v, f_read, 10.0, sigma);
  const double sigma_f = 1.0 / (2 * kPi * sigma);
  EXPECT_NEAR(std::abs(c.w), std::exp(-0.5 * std::pow((f - f_read) / sigma_f, 2)), 1e-9);
}

TEST(Morlet, PaperNormalisationIsUnitEnergy) {
  // sum |psi(n/a)|^2 / (a sqrt(pi)) = 1 for the paper's normalisation; ours rescales it.
  const double dt = 1.0 / 2000.0, sigma = 0.05;
  const double a = sigma / dt;
  double energy = 0.0;
  for (int n = -20000; n <= 20000; ++n) energy += std::exp(-std::pow(n / a, 2));
  EXPECT_NEAR(energy / (a * std::sqrt(kPi)), 1.0, 1e-12);
  // And the factor relating the two: W_paper = factor * W_ours on the same sum.
  const double ours_per_sum = 2.0 * dt / (std::sqrt(2 * kPi) * sigma);
  const double paper_per_sum = 1.0 / std::sqrt(a * std::sqrt(kPi));
  EXPECT_NEAR(paper_normalisation_factor(sigma, dt), paper_per_sum / ours_per_sum, 1e-12);
}

TEST(Morlet, DerivativeOfAngleCoefficientIsTheRateCoefficient) {
  // angle(t) = a(t) sin(phi(t)) with a slowly varying amplitude and frequency; rate = exact
  // derivative.
  const double fs = 2000.0;
  std::vector<double> angle, rate;
  for (int n = 0; n < 40000; ++n) {
    const double t = n / fs;
    const double amp = 1.0 + 0.05 * t, damp = 0.05;
    const double phi = 2 * kPi * (10.0 * t + 0.5 * 0.8 * t * t), dphi = 2 * kPi * (10.0 + 0.8 * t);
    angle.push_back(amp * std::sin(phi));
    rate.push_back(damp * std::sin(phi) + amp * dphi * std::cos(phi));
  }
  const UniformView va{0.0, 1.0 / fs, angle}, vr{0.0, 1.0 / fs, rate};
  for (double b : {5.0, 10.0, 15.0}) {
    const double f = 10.0 + 0.8 * b;
    const double sigma = morlet_sigma_t_s(20.0, f);
    const auto ca = morlet_coefficient(va, f, b, sigma);
    const auto cr = morlet_coefficient(vr, f, b, sigma);
    EXPECT_LT(std::abs(ca.dw_db - cr.w) / std::abs(cr.w), 1e-7) << b;
    // j*2*pi*f would be off by the amplitude-change term; dW/db is not.
  }
}

TEST(Morlet, MultiFrequencyPassEqualsSingleEvaluations) {
  const auto x = Tone(400.0, 10.0, 30.0, 1.0, 0.3);
  const UniformView v{0.5, 1.0 / 400.0, x};
  const std::vector<double> f{30.0, 36.0, 24.0};
  std::vector<MorletCoefficient> out(3);
  morlet_coefficients(v, f, 5.0, 0.1, out);
  for (std::size_t i = 0; i < f.size(); ++i) {
    const auto single = morlet_coefficient(v, f[i], 5.0, 0.1);
    EXPECT_NEAR(std::abs(out[i].w - single.w), 0.0, 1e-12);
    if (i == 0) {
      EXPECT_NEAR(std::abs(out[i].dw_db - single.dw_db), 0.0, 1e-9);
    }
  }
}

TEST(Morlet, MissingSamplesAndRecordEndsReduceCoverage) {
  auto x = Tone(400.0, 10.0, 30.0, 1.0, 0.3);
  const UniformView v{0.0, 1.0 / 400.0, x};
  // Half the window plus the sample at b itself: 0.5 + 0.5 * dt / (sqrt(2 pi) sigma).
  EXPECT_NEAR(morlet_coefficient(v, 30.0, 0.0, 0.1).coverage,
              0.5 + 0.5 * (1.0 / 400.0) / (std::sqrt(2 * kPi) * 0.1), 1e-6);
  for (std::size_t n = 1990; n < 2010; ++n) x[n] = std::nan("");
  const UniformView holes{0.0, 1.0 / 400.0, x};
  const auto c = morlet_coefficient(holes, 30.0, 5.0, 0.1);
  EXPECT_LT(c.coverage, 0.9);
  EXPECT_GT(c.coverage, 0.1);
  EXPECT_TRUE(std::isfinite(std::abs(c.w)));
}

namespace {
// The coefficient and its b-derivatives summed the slow way: exp, cos and sin at every sample,
// in long double (dsp/morlet.h's formula; the derivatives from u^p sums, as the header states).
MorletCoefficient DirectSums(const UniformView& x, double f_hz, double b_s, double sigma_t_s) {
  const long double w = 2.0L * kPi * f_hz, iv = 1.0L / (sigma_t_s * sigma_t_s);
  // sum x k a^p (the p-th derivative's kernel before its -iv terms), and sum x k u^p
  std::complex<long double> a[5] = {};
  std::complex<long double> s[5] = {};
  long double present = 0.0L;
  // The samples within 6 sigma, chosen as the implementation does (a sample exactly at the edge
  // weighs 1.5e-8: it must be the same one).
  const double n_centre = (b_s - x.t0_s) / x.dt_s,
               n_half = kMorletSupportSigmas * sigma_t_s / x.dt_s;
  const double n_lo = std::max(std::ceil(n_centre - n_half), 0.0);
  const double n_hi =
      std::min(std::floor(n_centre + n_half), static_cast<double>(x.value.size()) - 1);
  for (auto n = static_cast<std::size_t>(n_lo); static_cast<double>(n) <= n_hi; ++n) {
    const long double u = x.t0_s + static_cast<long double>(n) * x.dt_s - b_s;
    if (std::isnan(x.value[n])) continue;
    const long double g = std::exp(-u * u / (2.0L * sigma_t_s * sigma_t_s));
    present += g;
    std::complex<long double> k = x.value[n] * g * std::polar(1.0L, -w * u);
    for (auto& sp : s) {
      sp += k;
      k *= u;
    }
  }
  const std::complex<long double> jw(0.0L, w);
  const long double norm = 2.0L * x.dt_s / (std::sqrt(2.0L * kPi) * sigma_t_s);
  // a = u iv + jw: sum a^p by the binomial expansion in the u^p sums.
  const int binomial[5][5] = {{1}, {1, 1}, {1, 2, 1}, {1, 3, 3, 1}, {1, 4, 6, 4, 1}};
  for (int p = 0; p < 5; ++p)
    for (int m = 0; m <= p; ++m)
      a[p] += static_cast<long double>(binomial[p][m]) * std::pow(iv, static_cast<long double>(m)) *
              std::pow(jw, p - m) * s[m];
  MorletCoefficient c;
  auto to_double = [&](std::complex<long double> z) {
    return std::complex<double>(static_cast<double>(norm * z.real()),
                                static_cast<double>(norm * z.imag()));
  };
  c.w = to_double(a[0]);
  c.dw_db = to_double(a[1]);
  c.d2w_db2 = to_double(a[2] - iv * a[0]);
  c.d3w_db3 = to_double(a[3] - 3.0L * iv * a[1]);
  c.d4w_db4 = to_double(a[4] - 6.0L * iv * a[2] + 3.0L * iv * iv * a[0]);
  c.coverage = static_cast<double>(present * x.dt_s / (std::sqrt(2.0L * kPi) * sigma_t_s));
  return c;
}
}  // namespace

// The recurrences and the lane sums (both inner loops: 2 samples per step, and 4 where this CPU
// has AVX2 and FMA) agree with the direct sums to rounding error, relative to the size each
// quantity has for a unit tone (|W| ~ amplitude, each b-derivative one more factor of
// w + 1/sigma), for windows inside the data, cut by either end, sample counts of every remainder
// modulo 4, missing samples, and all four probe counts.
TEST(Morlet, RecurrencesMatchDirectSums) {
  std::vector<double> x(4001);
  for (std::size_t n = 0; n < x.size(); ++n)
    x[n] = std::cos(0.37 * static_cast<double>(n)) + 0.3 * std::sin(1.9 * static_cast<double>(n));
  for (std::size_t n = 1500; n < 1507; ++n) x[n] = std::nan("");
  const UniformView v{0.25, 1.0 / 400.0, x};
  std::vector<int> lanes{2};
  if (morlet_detail::four_lanes_available()) lanes.push_back(4);
  for (const int lane_count : lanes) {
    for (const double b : {0.3, 4.0, 5.2, 5.2025, 5.205, 5.2075, 10.2}) {
      for (const double sigma : {0.01, 0.0337, 0.2}) {
        const double f[4] = {23.5, 30.0, 17.0, 101.0};
        for (std::size_t count = 1; count <= 4; ++count) {
          MorletCoefficient out[4];
          morlet_detail::evaluate_with_lanes(lane_count, v, std::span<const double>(f, count), b,
                                             sigma, std::span<MorletCoefficient>(out, count));
          for (std::size_t i = 0; i < count; ++i) {
            const MorletCoefficient ref = DirectSums(v, f[i], b, sigma);
            const double scale = 2.0 * kPi * f[i] + 1.0 / sigma;
            EXPECT_NEAR(std::abs(out[i].w - ref.w), 0.0, 1e-12)
                << lane_count << " " << b << " " << sigma << " " << i;
            EXPECT_NEAR(out[i].coverage, ref.coverage, 1e-12);
            if (i > 0) continue;
            EXPECT_NEAR(std::abs(out[0].dw_db - ref.dw_db) / scale, 0.0, 1e-12);
            EXPECT_NEAR(std::abs(out[0].d2w_db2 - ref.d2w_db2) / std::pow(scale, 2), 0.0, 1e-12);
            EXPECT_NEAR(std::abs(out[0].d3w_db3 - ref.d3w_db3) / std::pow(scale, 3), 0.0, 1e-12);
            EXPECT_NEAR(std::abs(out[0].d4w_db4 - ref.d4w_db4) / std::pow(scale, 4), 0.0, 1e-12);
          }
        }
      }
    }
  }
}

// Asking for fewer b-derivatives leaves W (and the first derivative, when asked for) the same to
// rounding (a compiler may contract the sums into fused multiply-adds differently), and the
// derivatives not asked for at 0.
TEST(Morlet, FewerDerivativesLeaveTheCoefficientUnchanged) {
  std::vector<double> x(3001);
  for (std::size_t n = 0; n < x.size(); ++n) x[n] = std::sin(0.21 * static_cast<double>(n));
  x[1234] = std::nan("");
  const UniformView v{0.0, 1.0 / 500.0, x};
  for (const double b : {0.05, 2.5, 3.1, 5.97}) {
    const MorletCoefficient all = morlet_coefficient(v, 16.7, b, 0.09);
    const MorletCoefficient first = morlet_coefficient(v, 16.7, b, 0.09, kMorletSupportSigmas, 1);
    const MorletCoefficient none = morlet_coefficient(v, 16.7, b, 0.09, kMorletSupportSigmas, 0);
    const double tolerance = 1e-14 * std::abs(all.w);
    EXPECT_NEAR(std::abs(first.w - all.w), 0.0, tolerance) << b;
    EXPECT_NEAR(std::abs(none.w - all.w), 0.0, tolerance) << b;
    EXPECT_NEAR(std::abs(first.dw_db - all.dw_db), 0.0, tolerance * 2.0 * kPi * 16.7 * 10.0) << b;
    EXPECT_EQ(none.coverage, all.coverage) << b;
    EXPECT_NE(all.d2w_db2, std::complex<double>(0.0, 0.0)) << b;
    EXPECT_EQ(first.d2w_db2, std::complex<double>(0.0, 0.0)) << b;
    EXPECT_EQ(first.d4w_db4, std::complex<double>(0.0, 0.0)) << b;
    EXPECT_EQ(none.dw_db, std::complex<double>(0.0, 0.0)) << b;
    MorletCoefficient same;
    const double f = 16.7;
    morlet_detail::evaluate_with_lanes(morlet_detail::four_lanes_available() ? 4 : 2, v,
                                       std::span<const double>(&f, 1), b, 0.09,
                                       std::span<MorletCoefficient>(&same, 1));
    EXPECT_EQ(same.w, all.w) << b;
    EXPECT_EQ(same.d4w_db4, all.d4w_db4) << b;
  }
}
