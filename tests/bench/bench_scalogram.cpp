// The report's scalogram (dsp/scalogram.h) on the paper's case: the response of
// sim/scenarios/paper.json (99,201 samples at 400 Hz over 248 s) on its clock-model grid, the
// analysis band 1-180 Hz, 200 x 60 cells, as daemon/analysis/offline_analysis.cpp computes it after the
// Bode analysis; and the same span at 2 kHz (a synthetic log sweep), to show the cost does not
// grow with the input rate beyond the pyramid's filtering.
//
//   build/tests/bench_scalogram
#include <benchmark/benchmark.h>

#include <cmath>
#include <numbers>
#include <vector>

#include "daemon/analysis/offline_analysis.h"
#include "dsp/scalogram.h"
#include "sim/recording.h"
#include "sim/scenario.h"

using namespace sweepbench;

namespace {

const daemon::GriddedStream& PaperResponse() {
  static const daemon::GriddedStream response = [] {
    const auto sc =
        sim::load_scenario(std::string(SWEEPBENCH_SOURCE_DIR) + "/sim/scenarios/paper.json");
    const auto rec = sim::simulate_recording(sc);
    daemon::TimedStream s;
    s.path = "response";
    for (const auto& v : rec.response) {
      s.t_s.push_back(v.t_s);
      s.value.push_back(v.value);
    }
    return daemon::grid_stream(s);
  }();
  return response;
}

void BM_ScalogramPaperCase(benchmark::State& state) {
  const auto& r = PaperResponse();
  dsp::ScalogramOptions o;
  o.f_min_hz = 1.0;
  o.f_max_hz = 180.0;
  for (auto _ : state) {
    auto s = dsp::compute_scalogram(r.grid, r.values, o);
    benchmark::DoNotOptimize(s.magnitude.data());
  }
  state.counters["samples"] = static_cast<double>(r.values.size());
}
BENCHMARK(BM_ScalogramPaperCase)->Unit(benchmark::kMillisecond)->MinTime(2.0)->UseRealTime();

void BM_ScalogramPaperSpanAt2kHz(benchmark::State& state) {
  const double fs = 2000.0, k = std::log(180.0) / 240.0;
  std::vector<double> x(static_cast<std::size_t>(248.0 * fs));
  for (std::size_t n = 0; n < x.size(); ++n) {
    const double t = static_cast<double>(n) / fs - 6.0;
    if (t > 0.0 && t < 240.0) x[n] = 10.0 * std::sin(2 * std::numbers::pi * std::expm1(k * t) / k);
  }
  dsp::ScalogramOptions o;
  o.f_min_hz = 1.0;
  o.f_max_hz = 180.0;
  for (auto _ : state) {
    auto s = dsp::compute_scalogram({-6.0, 1.0 / fs}, x, o);
    benchmark::DoNotOptimize(s.magnitude.data());
  }
  state.counters["samples"] = static_cast<double>(x.size());
}
BENCHMARK(BM_ScalogramPaperSpanAt2kHz)->Unit(benchmark::kMillisecond)->MinTime(2.0)->UseRealTime();

// The JSON for report.json (rounding, dB) of the paper case's scalogram.
void BM_ScalogramJsonPaperCase(benchmark::State& state) {
  const auto& r = PaperResponse();
  dsp::ScalogramOptions o;
  o.f_min_hz = 1.0;
  o.f_max_hz = 180.0;
  const auto s = dsp::compute_scalogram(r.grid, r.values, o);
  for (auto _ : state) {
    auto j = daemon::scalogram_json(s);
    benchmark::DoNotOptimize(j.size());
  }
}
BENCHMARK(BM_ScalogramJsonPaperCase)->Unit(benchmark::kMillisecond)->MinTime(1.0)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
