// sweepbench: the operator's and CI's command-line tool.
//   analyze   offline Bode analysis of two recordings (DESIGN.md "Offline analysis")
//   simulate  write a simulated recording (runs benchsim's offline mode)
// Exit status: 0 success, 2 bad input or error (for `run`: 0 pass, 1 fail, 2 error).
#include <CLI/CLI.hpp>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <string>
#include <unistd.h>
#include <vector>

#include "daemon/offline_analysis.h"

namespace fs = std::filesystem;
using namespace sweepbench;

namespace {

constexpr int kExitError = 2;

int run_analyze(const std::string& ref_path, const std::string& resp_path,
                const std::string& quantity, double f_min, double f_max,
                const std::string& json_path, const std::string& csv_path,
                const std::string& method, int points, double w0,
                const std::vector<double>& at_hz) {
  try {
    dsp::BodeOptions options;
    options.f_min_hz = f_min;
    options.f_max_hz = f_max;
    options.n_points = points;
    options.w0 = w0;
    options.reference = quantity == "angle" ? dsp::ReferenceQuantity::angle : dsp::ReferenceQuantity::rate;
    options.method = method == "paper" ? dsp::BodeMethod::paper : dsp::BodeMethod::same_instant;
    const daemon::TimedStream ref = daemon::read_stream_csv(ref_path);
    const daemon::TimedStream resp = daemon::read_stream_csv(resp_path);
    const daemon::OfflineResult result = daemon::analyze_recordings(ref, resp, options, at_hz);
    const std::string json = result_to_json(result).dump(1) + "\n";
    if (!csv_path.empty()) daemon::write_file_atomically(csv_path, daemon::bode_csv(result.summary));
    daemon::write_file_atomically(json_path, json);
    const auto& s = result.summary;
    std::printf("%zu points over %.4g-%.4g Hz (%zu rejected); ", s.points.size(), s.valid_f_min_hz,
                s.valid_f_max_hz, s.rejected.size());
    if (s.bandwidth_hz)
      std::printf("-3 dB bandwidth %.4f Hz, phase there %.3f deg\n", *s.bandwidth_hz,
                  *s.phase_at_bandwidth_deg);
    else
      std::printf("-3 dB bandwidth not reached\n");
    return 0;
  } catch (const daemon::InputError& e) {
    std::fprintf(stderr, "sweepbench analyze: %s\n", e.what());
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "sweepbench analyze: %s\n", e.what());
  }
  return kExitError;
}

// benchsim beside this binary (installed layout) or in the build tree's sim/ folder.
std::string find_benchsim() {
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  for (const fs::path& candidate : {self.parent_path() / "benchsim",
                                    self.parent_path().parent_path() / "sim" / "benchsim"}) {
    if (!ec && fs::exists(candidate)) return candidate.string();
  }
  return "benchsim";  // from PATH
}

int run_simulate(const std::string& scenario, const std::string& out_dir) {
  const std::string benchsim = find_benchsim();
  std::vector<std::string> args{benchsim, "--scenario", scenario, "--offline-out", out_dir};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  ::execvp(argv[0], argv.data());
  std::fprintf(stderr, "sweepbench simulate: cannot run %s: %s\n", benchsim.c_str(),
               std::strerror(errno));
  return kExitError;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"sweepbench: frequency-response acceptance tests of IMU rate channels"};
  app.require_subcommand(1);

  auto* analyze = app.add_subcommand("analyze", "Bode analysis of a reference and a response recording");
  std::string ref_path, resp_path, quantity, json_path, csv_path, method = "default";
  double f_min = 0.0, f_max = 0.0, w0 = 0.0;
  int points = 400;
  std::vector<double> at_hz;
  analyze->add_option("--reference", ref_path, "reference CSV (t_s,value)")->required();
  analyze->add_option("--response", resp_path, "response CSV (t_s,value), deg/s")->required();
  analyze->add_option("--reference-quantity", quantity, "angle (deg) or rate (deg/s)")
      ->required()->check(CLI::IsMember({"angle", "rate"}));
  analyze->add_option("--f-min", f_min, "lowest analysis frequency, Hz")->required()->check(CLI::PositiveNumber);
  analyze->add_option("--f-max", f_max, "highest analysis frequency, Hz")->required()->check(CLI::PositiveNumber);
  analyze->add_option("--json", json_path, "output JSON")->required();
  analyze->add_option("--csv", csv_path, "also write the Bode table as CSV");
  analyze->add_option("--method", method, "default (same-instant) or paper (own maxima)")
      ->check(CLI::IsMember({"default", "paper"}));
  analyze->add_option("--points", points, "number of log-spaced analysis frequencies")->check(CLI::Range(2, 100000));
  analyze->add_option("--w0", w0, "force a constant Morlet w0 (default: chirp-matched; paper: 5)");
  analyze->add_option("--at-hz", at_hz, "also report gain and phase at these frequencies");

  auto* simulate = app.add_subcommand("simulate", "write reference.csv, response.csv and truth.json from a scenario");
  std::string scenario, out_dir;
  simulate->add_option("--scenario", scenario, "scenario JSON (sim/scenarios/)")->required();
  simulate->add_option("--out", out_dir, "output directory")->required();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : kExitError;
  }
  if (*analyze)
    return run_analyze(ref_path, resp_path, quantity, f_min, f_max, json_path, csv_path, method,
                       points, w0, at_hz);
  if (*simulate) return run_simulate(scenario, out_dir);
  return kExitError;
}
