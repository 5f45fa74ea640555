// The clock models (dsp/clock_model.h) on a long stream: 500k samples at 400 Hz (21 min)
// stamped near 1.7e9 s, the inputs of tests/dsp/test_clock_model.cpp's long-stream tests, which
// check the results; here only the cost is measured. fit_clock with the symmetric model (1 ms
// RMS Gaussian jitter, as strobe and IIO stamps) and with the one-sided model (exponential
// delays, mean 1 ms, as arrival times); infer_sample_indices on +-40 % uniform jitter with 50 ppm
// drift and +-5 ppm wander, 0.1 % of the samples lost (a CSV stream without counters).
//
//   build/tests/bench_clock_fit
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <numbers>
#include <random>
#include <vector>

#include "dsp/clock_model.h"

using namespace sweepbench;

namespace {

constexpr std::size_t kSamples = 500000;
constexpr double kPeriodS = 2.5e-3;
constexpr double kT0S = 1.7e9;

struct Stream {
  std::vector<double> index;
  std::vector<double> t_s;
};

template <typename Delay>
Stream make_stream(std::mt19937_64& rng, Delay delay_s) {
  Stream s;
  s.index.resize(kSamples);
  s.t_s.resize(kSamples);
  for (std::size_t i = 0; i < kSamples; ++i) {
    s.index[i] = static_cast<double>(i);
    s.t_s[i] = kT0S + kPeriodS * static_cast<double>(i) + delay_s(rng);
  }
  return s;
}

const Stream& SymmetricStream() {
  static const Stream s = [] {
    std::mt19937_64 rng(18);
    std::normal_distribution<double> jitter(0.0, 1e-3);
    return make_stream(rng, [&](std::mt19937_64& g) { return jitter(g); });
  }();
  return s;
}

const Stream& OneSidedStream() {
  static const Stream s = [] {
    std::mt19937_64 rng(19);
    std::exponential_distribution<double> delay(1.0 / 1e-3);
    return make_stream(rng, [&](std::mt19937_64& g) { return delay(g); });
  }();
  return s;
}

const std::vector<double>& LossyArrivalTimes() {
  static const std::vector<double> t = [] {
    std::mt19937_64 rng(23);
    std::bernoulli_distribution drop(0.001);
    std::uniform_real_distribution<double> jitter(-0.4 * kPeriodS, 0.4 * kPeriodS);
    const double period = kPeriodS * (1 + 50e-6);
    const double wander_period_s = 1250.0;
    const double phase_amplitude_s = 5e-6 * wander_period_s / (2 * std::numbers::pi);
    std::vector<double> out;
    for (std::size_t k = 0; k < kSamples; ++k) {
      if (drop(rng)) continue;
      const double ideal = kT0S + period * static_cast<double>(k);
      const double wander_s =
          phase_amplitude_s * std::sin(2 * std::numbers::pi * (ideal - kT0S) / wander_period_s);
      out.push_back(ideal + wander_s + jitter(rng));
    }
    return out;
  }();
  return t;
}

void BM_FitClock500kSymmetric(benchmark::State& state) {
  const Stream& s = SymmetricStream();
  for (auto _ : state) {
    const dsp::ClockFit fit = dsp::fit_clock(s.index, s.t_s);
    benchmark::DoNotOptimize(fit.period_s);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(kSamples));
}
BENCHMARK(BM_FitClock500kSymmetric)->Unit(benchmark::kMillisecond)->MinTime(2.0);

void BM_FitClock500kOneSided(benchmark::State& state) {
  const Stream& s = OneSidedStream();
  dsp::ClockFitOptions options;
  options.delay_model = dsp::DelayModel::one_sided;
  for (auto _ : state) {
    const dsp::ClockFit fit = dsp::fit_clock(s.index, s.t_s, options);
    benchmark::DoNotOptimize(fit.period_s);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(kSamples));
}
BENCHMARK(BM_FitClock500kOneSided)->Unit(benchmark::kMillisecond)->MinTime(2.0);

void BM_InferSampleIndices500k(benchmark::State& state) {
  const std::vector<double>& t = LossyArrivalTimes();
  for (auto _ : state) {
    const dsp::InferredIndex inferred = dsp::infer_sample_indices(t);
    benchmark::DoNotOptimize(inferred.index.data());
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(t.size()));
}
BENCHMARK(BM_InferSampleIndices500k)->Unit(benchmark::kMillisecond)->MinTime(2.0);

}  // namespace

BENCHMARK_MAIN();
