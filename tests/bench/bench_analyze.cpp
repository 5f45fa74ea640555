// The offline analysis on the paper's case (sim/scenarios/paper.json: 248 s with pre/post-roll,
// 496k reference samples at 2 kHz, 99k response samples at 400 Hz, 400 Bode points), and the same
// Bode points computed the naive way for the ratio: a full scalogram per channel (FFT
// convolution at each of the 400 scales, every sample), then each scale's maximum (the paper's
// reading). The naive way never stores the matrix (it would be 400 x 496k complex = 3.2 GB); it
// only does the work.
//
//   build/tests/bench_analyze                    (all)
//   /usr/bin/time -v build/daemon/sweepbench analyze ...   (peak RSS: see BENCHMARKS.md)
#include <benchmark/benchmark.h>
#include <fftw3.h>

#include <cmath>
#include <complex>
#include <filesystem>
#include <numbers>
#include <vector>

#include "daemon/record/csv_stream.h"
#include "daemon/analysis/offline_analysis.h"
#include "sim/recording.h"
#include "sim/scenario.h"

using namespace sweepbench;
namespace fs = std::filesystem;

namespace {

const fs::path& PaperFiles() {
  static const fs::path dir = [] {
    const fs::path d = fs::temp_directory_path() / "sweepbench-bench-paper";
    if (!fs::exists(d / "reference.csv")) {
      fs::create_directories(d);
      const auto sc = sim::load_scenario(std::string(SWEEPBENCH_SOURCE_DIR) + "/sim/scenarios/paper.json");
      sim::write_recording_csv(sim::simulate_recording(sc), d);
    }
    return d;
  }();
  return dir;
}

void BM_AnalyzePaperCaseFromCsv(benchmark::State& state) {
  const fs::path dir = PaperFiles();
  dsp::BodeOptions o{.f_min_hz = 1.0, .f_max_hz = 180.0};
  std::size_t points = 0;
  for (auto _ : state) {
    const auto ref = daemon::read_stream_csv((dir / "reference.csv").string());
    const auto resp = daemon::read_stream_csv((dir / "response.csv").string());
    const auto result = daemon::analyze_recordings(ref, resp, o);
    const std::string json = daemon::result_to_json(result).dump();
    benchmark::DoNotOptimize(json.data());
    points = result.summary.points.size();
  }
  state.counters["points"] = static_cast<double>(points);
}
BENCHMARK(BM_AnalyzePaperCaseFromCsv)->Unit(benchmark::kMillisecond)->MinTime(3.0)->UseRealTime();

void BM_AnalyzePaperCaseInMemory(benchmark::State& state) {
  const fs::path dir = PaperFiles();
  const auto ref = daemon::read_stream_csv((dir / "reference.csv").string());
  const auto resp = daemon::read_stream_csv((dir / "response.csv").string());
  dsp::BodeOptions o{.f_min_hz = 1.0, .f_max_hz = 180.0};
  for (auto _ : state) {
    auto result = daemon::analyze_recordings(ref, resp, o);
    benchmark::DoNotOptimize(result.summary.points.data());
  }
}
BENCHMARK(BM_AnalyzePaperCaseInMemory)->Unit(benchmark::kMillisecond)->MinTime(3.0)->UseRealTime();

void BM_CsvParsePaperCase(benchmark::State& state) {
  const fs::path dir = PaperFiles();
  for (auto _ : state) {
    auto ref = daemon::read_stream_csv((dir / "reference.csv").string());
    auto resp = daemon::read_stream_csv((dir / "response.csv").string());
    benchmark::DoNotOptimize(ref.t_s.data());
    benchmark::DoNotOptimize(resp.t_s.data());
  }
}
BENCHMARK(BM_CsvParsePaperCase)->Unit(benchmark::kMillisecond)->MinTime(2.0)->UseRealTime();

// The clock models and gridding of both streams (dsp/clock_index_inference.h, fit_clock): the
// part of BM_AnalyzePaperCaseInMemory before the Bode points.
void BM_GridStreamsPaperCase(benchmark::State& state) {
  const fs::path dir = PaperFiles();
  const auto ref = daemon::read_stream_csv((dir / "reference.csv").string());
  const auto resp = daemon::read_stream_csv((dir / "response.csv").string());
  for (auto _ : state) {
    auto a = daemon::grid_stream(ref);
    auto b = daemon::grid_stream(resp);
    benchmark::DoNotOptimize(a.values.data());
    benchmark::DoNotOptimize(b.values.data());
  }
}
BENCHMARK(BM_GridStreamsPaperCase)->Unit(benchmark::kMillisecond)->MinTime(2.0)->UseRealTime();

// The naive way: per channel, one forward FFT, then per scale the Morlet's spectrum times the
// signal's and an inverse FFT of the whole record, and the maximum of |W| over time.
struct NaiveRow {
  double max_abs = 0.0;
  std::complex<double> at_max;
};

std::vector<NaiveRow> NaiveScalogramMaxima(const std::vector<double>& x, double fs_hz,
                                           const std::vector<double>& f_hz, double w0) {
  std::size_t n = 1;
  while (n < x.size()) n <<= 1;
  auto* in = fftw_alloc_complex(n);
  auto* spec = fftw_alloc_complex(n);
  auto* row = fftw_alloc_complex(n);
  fftw_plan fwd = fftw_plan_dft_1d(static_cast<int>(n), in, spec, FFTW_FORWARD, FFTW_ESTIMATE);
  fftw_plan inv = fftw_plan_dft_1d(static_cast<int>(n), row, row, FFTW_BACKWARD, FFTW_ESTIMATE);
  for (std::size_t i = 0; i < n; ++i) {
    in[i][0] = i < x.size() ? x[i] : 0.0;
    in[i][1] = 0.0;
  }
  fftw_execute(fwd);
  std::vector<NaiveRow> out;
  for (double f : f_hz) {
    const double sigma_f = f / w0;
    for (std::size_t k = 0; k < n; ++k) {
      const double fk = (k <= n / 2 ? double(k) : double(k) - double(n)) * fs_hz / double(n);
      // Analytic Morlet: one-sided Gaussian around f (amplitude-normalised as dsp/morlet.h).
      const double g = fk > 0.0 ? 2.0 * std::exp(-0.5 * std::pow((fk - f) / sigma_f, 2)) : 0.0;
      row[k][0] = spec[k][0] * g / double(n);
      row[k][1] = spec[k][1] * g / double(n);
    }
    fftw_execute(inv);
    NaiveRow best;
    for (std::size_t i = 0; i < x.size(); ++i) {
      const std::complex<double> w(row[i][0], row[i][1]);
      if (std::abs(w) > best.max_abs) best = {std::abs(w), w};
    }
    out.push_back(best);
  }
  fftw_destroy_plan(fwd);
  fftw_destroy_plan(inv);
  fftw_free(in);
  fftw_free(spec);
  fftw_free(row);
  return out;
}

void BM_NaiveFullScalogramPaperCase(benchmark::State& state) {
  const fs::path dir = PaperFiles();
  const auto ref = daemon::read_stream_csv((dir / "reference.csv").string());
  const auto resp = daemon::read_stream_csv((dir / "response.csv").string());
  std::vector<double> f(400);
  for (std::size_t i = 0; i < f.size(); ++i) f[i] = std::pow(180.0, double(i) / 399.0);
  for (auto _ : state) {
    const auto a = NaiveScalogramMaxima(ref.value, 2000.0, f, 5.0);
    const auto b = NaiveScalogramMaxima(resp.value, 400.0, f, 5.0);
    double s = 0.0;
    for (std::size_t i = 0; i < f.size(); ++i) s += b[i].max_abs / a[i].max_abs;
    benchmark::DoNotOptimize(s);
  }
}
BENCHMARK(BM_NaiveFullScalogramPaperCase)->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
