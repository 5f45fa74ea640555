// sweepbench: the operator's and CI's command-line tool.
//   analyze   offline Bode analysis of two recordings (DESIGN.md "Offline analysis")
//   simulate  write a simulated recording (runs benchsim's offline mode)
//   capture   record a bench's streams to a run directory (no daemon needed)
//   calibrate the bench's residual delay from a run with a reference IMU (docs/timing.md)
//   analyze --run DIR  the same analysis on a run directory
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

#include "daemon/bench_config.h"
#include "daemon/disk.h"
#include "daemon/calibration.h"
#include "daemon/capture.h"
#include "daemon/report.h"
#include "daemon/cli_client.h"
#include "daemon/offline_analysis.h"
#include "daemon/run_analysis.h"

namespace fs = std::filesystem;
using namespace sweepbench;

namespace {

constexpr int kExitError = 2;

int run_analyze(const std::string& run_dir, const std::string& ref_path, const std::string& resp_path,
                const std::string& quantity, double f_min, double f_max,
                const std::string& json_path, const std::string& csv_path,
                const std::string& method, int points, double w0,
                const std::vector<double>& at_hz, bool require_band) {
  const auto coverage =
      require_band ? daemon::BandCoverage::require : daemon::BandCoverage::overlap;
  try {
    dsp::BodeOptions options;
    options.f_min_hz = f_min;
    options.f_max_hz = f_max;
    options.n_points = points;
    options.w0 = w0;
    options.reference = quantity == "angle" ? dsp::ReferenceQuantity::angle : dsp::ReferenceQuantity::rate;
    options.method = method == "paper" ? dsp::BodeMethod::paper : dsp::BodeMethod::same_instant;
    nlohmann::json run_fields;
    daemon::OfflineResult result;
    if (!run_dir.empty()) {
      daemon::RunStreams streams = daemon::load_run_streams(run_dir);
      // As the daemon did: the response times the step's mounting sign.
      for (double& v : streams.response.values) v *= streams.response_sign;
      result = daemon::analyze_gridded(streams.reference, streams.response, options, at_hz,
                                       coverage);
      for (const auto& note : streams.notes) std::fprintf(stderr, "sweepbench analyze: %s\n", note.c_str());
      run_fields = {{"run_dir", run_dir},
                    {"time_source", {{"reference", streams.time_source_reference},
                                     {"response", streams.time_source_response}}},
                    {"notes", streams.notes}};
    } else {
      const daemon::TimedStream ref = daemon::read_stream_csv(ref_path);
      const daemon::TimedStream resp = daemon::read_stream_csv(resp_path);
      result = daemon::analyze_recordings(ref, resp, options, at_hz, coverage);
    }
    nlohmann::json out = result_to_json(result);
    if (!run_dir.empty()) out["run"] = run_fields;
    // Arrays of numbers on one line each (the scalogram is 12 000 of them).
    const std::string json = daemon::report_json_text(out);
    if (!csv_path.empty()) daemon::write_file_atomically(csv_path, daemon::bode_csv(result.summary));
    if (!json_path.empty()) daemon::write_file_atomically(json_path, json);
    if (result.band_cut())
      std::fprintf(stderr,
                   "sweepbench analyze: warning: the sweep in the data covers %.4g-%.4g Hz: "
                   "analysed %.4g-%.4g Hz of the requested %.4g-%.4g Hz (points outside are "
                   "rejected; --require-band makes this an error)\n",
                   result.swept_f_min_hz, result.swept_f_max_hz, result.covered_f_min_hz,
                   result.covered_f_max_hz, f_min, f_max);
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
  } catch (const daemon::DiskWriteError& e) {
    std::fprintf(stderr, "sweepbench analyze: %s\n", e.what());
  }
  return kExitError;
}

int run_capture_command(const std::string& config_path, const std::string& endpoints,
                        double seconds, const std::string& out_dir, const std::string& sweep_text,
                        double amplitude_dps, double preroll_s, double postroll_s) {
  try {
    const daemon::BenchConfig bench = daemon::load_bench_config(config_path, endpoints);
    daemon::CaptureOptions options;
    options.seconds = seconds;
    options.out_dir = out_dir;
    options.log = [](const std::string& m) { std::fprintf(stderr, "sweepbench capture: %s\n", m.c_str()); };
    if (!sweep_text.empty()) {
      daemon::SweepRequest sweep;
      char tail = 0;
      if (std::sscanf(sweep_text.c_str(), "%lf,%lf,%lf%c", &sweep.f_start_hz, &sweep.f_end_hz,
                      &sweep.duration_s, &tail) != 3 ||
          !(sweep.f_start_hz > 0) || !(sweep.f_end_hz > 0) || !(sweep.duration_s > 0))
        throw std::invalid_argument("--sweep '" + sweep_text + "': expected f0,f1,T (Hz, Hz, s; all > 0)");
      sweep.amplitude_dps = amplitude_dps;
      sweep.preroll_s = preroll_s;
      sweep.postroll_s = postroll_s;
      options.sweep = sweep;
    }
    const daemon::CaptureResult r = daemon::run_capture(bench, options);
    std::printf("%s\n", nlohmann::json({{"run_dir", out_dir},
                                        {"imu_samples", r.imu_samples},
                                        {"adc_samples", r.adc_samples},
                                        {"table_used", r.table_used},
                                        {"stream_lost", r.stream_lost},
                                        {"notes", r.notes},
                                        {"cpu_user_s", r.cpu_user_s},
                                        {"cpu_system_s", r.cpu_system_s},
                                        {"wall_s", r.wall_s},
                                        {"counters", daemon::counters_json(r.counters)}})
                             .dump(1)
                             .c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sweepbench capture: %s\n", e.what());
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

int run_calibrate(const std::string& run_dir, const std::string& known, double f_min, double f_max,
                  bool f_given, int points, const std::string& json_path,
                  const std::string& update_bench) {
  try {
    const daemon::KnownResponse k =
        known == "ideal" ? daemon::ideal_response() : daemon::load_known_response(known);
    if (!f_given) {
      const auto range = daemon::run_sweep_range(run_dir);
      if (!range) throw daemon::InputError(run_dir + ": no sweep recorded: give --f-min and --f-max");
      // Inside the sweep: the ends have no full window.
      if (f_min <= 0.0) f_min = range->first * 1.5;
      if (f_max <= 0.0) f_max = range->second * 0.95;
    }
    dsp::BodeOptions options;
    options.f_min_hz = f_min;
    options.f_max_hz = f_max;
    options.n_points = points;
    options.reference = dsp::ReferenceQuantity::angle;
    const daemon::CalibrationResult r = daemon::calibrate_run(run_dir, k, options);
    std::printf(
        "residual delay %+.4f ms +- %.4f ms over %zu points %.3g-%.3g Hz (phase rms %.4f deg "
        "after the fit, mean gain error %+.4f dB, %s time basis); %s %.6f -> %.6f s\n",
        r.residual_delay_s * 1e3, r.uncertainty_s * 1e3, r.points, r.f_lo_hz, r.f_hi_hz,
        r.phase_rms_deg, r.mag_mean_db, r.time_basis.c_str(), r.setting.c_str(),
        r.setting_before_s, r.setting_after_s);
    if (!json_path.empty())
      daemon::write_file_atomically(json_path, daemon::to_json(r).dump(1) + "\n");
    if (!update_bench.empty()) {
      daemon::apply_calibration(update_bench, r);
      std::printf("%s: %s = %.6f s\n", update_bench.c_str(), r.setting.c_str(), r.setting_after_s);
    }
    return 0;
  } catch (const daemon::InputError& e) {
    std::fprintf(stderr, "sweepbench calibrate: %s\n", e.what());
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "sweepbench calibrate: %s\n", e.what());
  }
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
  // With --run the streams come from a run directory: --reference/--response/
  // --reference-quantity are not used; --f-min/--f-max/--points/--method default to the
  // analysis the daemon ran (the test config in the run's config.json), else to the captured
  // sweep; nothing is written unless --json/--csv say where (never into the run directory
  // unasked: its report.json is the daemon's). Without --run all are required as before
  // (checked below, so the messages stay CLI11's).
  std::string run_dir;
  auto* run_opt = analyze->add_option("--run", run_dir, "a run directory written by `capture`");
  auto* ref_opt = analyze->add_option("--reference", ref_path, "reference CSV (t_s,value)");
  auto* resp_opt = analyze->add_option("--response", resp_path, "response CSV (t_s,value), deg/s");
  auto* quantity_opt = analyze->add_option("--reference-quantity", quantity, "angle (deg) or rate (deg/s)")
      ->check(CLI::IsMember({"angle", "rate"}));
  auto* fmin_opt = analyze->add_option("--f-min", f_min, "lowest analysis frequency, Hz")->check(CLI::PositiveNumber);
  auto* fmax_opt = analyze->add_option("--f-max", f_max, "highest analysis frequency, Hz")->check(CLI::PositiveNumber);
  auto* json_opt = analyze->add_option("--json", json_path, "output JSON");
  run_opt->excludes(ref_opt)->excludes(resp_opt)->excludes(quantity_opt);
  analyze->add_option("--csv", csv_path, "also write the Bode table as CSV");
  auto* method_opt = analyze->add_option("--method", method, "default (same-instant) or paper (own maxima)")
      ->check(CLI::IsMember({"default", "paper"}));
  auto* points_opt = analyze->add_option("--points", points, "number of log-spaced analysis frequencies")->check(CLI::Range(2, 100000));
  analyze->add_option("--w0", w0, "force a constant Morlet w0 (default: chirp-matched; paper: 5)");
  analyze->add_option("--at-hz", at_hz, "also report gain and phase at these frequencies");
  bool require_band = false;
  analyze->add_flag("--require-band", require_band,
                    "fail (exit 2) when the sweep in the data does not cover --f-min..--f-max "
                    "(default: analyse the overlap, warn, list the rest as rejected)");

  auto* simulate = app.add_subcommand("simulate", "write reference.csv, response.csv and truth.json from a scenario");
  std::string scenario, out_dir;
  simulate->add_option("--scenario", scenario, "scenario JSON (sim/scenarios/)")->required();
  simulate->add_option("--out", out_dir, "output directory")->required();

  auto* capture = app.add_subcommand("capture", "record a bench's streams to a run directory");
  std::string bench_path, endpoints_path, capture_out, sweep_text;
  double seconds = 0.0, amplitude_dps = 10.0, preroll_s = 1.0, postroll_s = 0.5;
  capture->add_option("--config", bench_path, "bench config JSON (config/benches/)")->required();
  capture->add_option("--seconds", seconds, "how long to record, s")->required()->check(CLI::PositiveNumber);
  capture->add_option("--out", capture_out, "run directory to create")->required();
  capture->add_option("--sweep", sweep_text, "command a log sweep f0,f1,T over Modbus (Hz, Hz, s)");
  capture->add_option("--amplitude-dps", amplitude_dps, "sweep rate amplitude, deg/s")->check(CLI::PositiveNumber);
  capture->add_option("--preroll-s", preroll_s, "sweep pre-roll, s")->check(CLI::NonNegativeNumber);
  capture->add_option("--postroll-s", postroll_s, "sweep post-roll, s")->check(CLI::NonNegativeNumber);
  capture->add_option("--endpoints", endpoints_path, "benchsim endpoints file (overrides from_endpoints)");

  auto* calibrate = app.add_subcommand(
      "calibrate", "measure the bench's residual delay from a run with a reference IMU of known response");
  std::string cal_run, cal_known = "ideal", cal_json, cal_update;
  double cal_f_min = 0.0, cal_f_max = 0.0;
  int cal_points = 200;
  calibrate->add_option("--run", cal_run, "a run directory recorded with the reference IMU")->required();
  calibrate->add_option("--known", cal_known,
                        "the reference IMU's response: ideal (H = 1) or a JSON table (truth.json)");
  auto* cal_fmin = calibrate->add_option("--f-min", cal_f_min, "lowest frequency, Hz")->check(CLI::PositiveNumber);
  auto* cal_fmax = calibrate->add_option("--f-max", cal_f_max, "highest frequency, Hz")->check(CLI::PositiveNumber);
  calibrate->add_option("--points", cal_points, "analysis frequencies")->check(CLI::Range(20, 100000));
  calibrate->add_option("--json", cal_json, "write the result as JSON");
  calibrate->add_option("--update-bench", cal_update,
                        "rewrite this bench config with the calibrated latency (or strobe offset)");

  // The daemon client: run, status, abort, confirm, list, report (daemon/cli_client.h).
  daemon::ClientCommands* client = daemon::add_client_commands(app);

  try {
    app.parse(argc, argv);
    if (*analyze && run_dir.empty()) {
      for (auto* opt : {ref_opt, resp_opt, quantity_opt, fmin_opt, fmax_opt, json_opt})
        if (opt->count() == 0) throw CLI::RequiredError(opt->get_name());
    }
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : kExitError;
  }
  if (*analyze && !run_dir.empty()) {
    try {
      if (const auto plan = daemon::run_test_analysis(run_dir)) {
        if (fmin_opt->count() == 0) f_min = plan->f_min_hz;
        if (fmax_opt->count() == 0) f_max = plan->f_max_hz;
        if (points_opt->count() == 0) points = plan->points;
        if (method_opt->count() == 0 && plan->method == dsp::BodeMethod::paper) method = "paper";
      } else if (fmin_opt->count() == 0 || fmax_opt->count() == 0) {
        const auto range = daemon::run_sweep_range(run_dir);
        if (!range) throw daemon::InputError(run_dir + ": no sweep recorded: give --f-min and --f-max");
        if (fmin_opt->count() == 0) f_min = range->first;
        if (fmax_opt->count() == 0) f_max = range->second;
      }
    } catch (const daemon::InputError& e) {
      std::fprintf(stderr, "sweepbench analyze: %s\n", e.what());
      return kExitError;
    }
    return run_analyze(run_dir, "", "", "angle", f_min, f_max, json_path, csv_path, method,
                       points, w0, at_hz, require_band);
  }
  if (*analyze)
    return run_analyze("", ref_path, resp_path, quantity, f_min, f_max, json_path, csv_path, method,
                       points, w0, at_hz, require_band);
  if (*capture)
    return run_capture_command(bench_path, endpoints_path, seconds, capture_out, sweep_text,
                               amplitude_dps, preroll_s, postroll_s);
  if (*simulate) return run_simulate(scenario, out_dir);
  if (*calibrate)
    return run_calibrate(cal_run, cal_known, cal_f_min, cal_f_max,
                         cal_fmin->count() > 0 && cal_fmax->count() > 0, cal_points, cal_json,
                         cal_update);
  if (const int code = daemon::run_client_command(client); code >= 0) return code;
  return kExitError;
}
