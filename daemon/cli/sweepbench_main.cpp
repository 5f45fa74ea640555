// sweepbench: the operator's and CI's command-line tool.
//   analyze   offline Bode analysis of two recordings (DESIGN.md "Offline analysis")
//   simulate  write a simulated recording (runs benchsim's offline mode)
//   capture   record a bench's streams to a run directory (no daemon needed)
//   calibrate the bench's residual delay from a run with a reference IMU (docs/timing.md)
//   plan      the shortest sweep that meets a test's accuracy need (docs/plan.md)
//   analyze --run DIR  the same analysis on a run directory
//   history, stats, outbox, db migrate  the results index and the fleet database
//             (daemon/results/results_commands.h, docs/results.md)
// Exit status: 0 success, 2 bad input or error (for `run --wait` and `report`: 0 pass, 1 fail,
// 2 error, 3 invalid, 4 retest; daemon/cli/cli_client.h).
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "daemon/analysis/calibration.h"
#include "daemon/analysis/offline_analysis.h"
#include "daemon/analysis/run_analysis.h"
#include "daemon/analysis/run_units.h"
#include "daemon/cli/cli_client.h"
#include "daemon/cli/table_check_command.h"
#include "daemon/config/bench_config.h"
#include "daemon/plan/plan_command.h"
#include "daemon/record/disk.h"
#include "daemon/report/report.h"
#include "daemon/results/results_commands.h"
#include "daemon/session/capture.h"

namespace fs = std::filesystem;
using namespace sweepbench;

namespace {

constexpr int kExitError = 2;

// A run with several units (fixture positions), each analysed on its own thread: a line per
// unit, --json holds them all (daemon/analysis/run_units.h). Exit 2 when any unit failed.
int analyze_units(const std::string& run_dir, const std::vector<std::string>& streams,
                  const dsp::BodeOptions& options, const std::vector<double>& at_hz,
                  daemon::BandCoverage coverage, const std::string& json_path,
                  const std::string& csv_path) {
  if (!csv_path.empty())
    throw std::invalid_argument(run_dir + " holds " + std::to_string(streams.size()) +
                                " units: --csv writes one unit's table, give --position");
  const auto units = daemon::analyze_run_units(run_dir, streams, options, at_hz, coverage);
  if (!json_path.empty())
    daemon::write_file_atomically(json_path,
                                  daemon::report_json_text(daemon::units_to_json(run_dir, units)));
  bool ok = true;
  for (const auto& u : units) {
    const auto& s = u.result.summary;
    if (!u.error.empty())
      std::printf("%s: error: %s\n", u.position.c_str(), u.error.c_str());
    else if (s.bandwidth_hz)
      std::printf(
          "%s: %zu points over %.4g-%.4g Hz; -3 dB bandwidth %.4f Hz, phase there %.3f deg\n",
          u.position.c_str(), s.points.size(), s.valid_f_min_hz, s.valid_f_max_hz, *s.bandwidth_hz,
          *s.phase_at_bandwidth_deg);
    else
      std::printf("%s: %zu points over %.4g-%.4g Hz; -3 dB bandwidth not reached\n",
                  u.position.c_str(), s.points.size(), s.valid_f_min_hz, s.valid_f_max_hz);
    ok = ok && u.error.empty();
  }
  return ok ? 0 : kExitError;
}

int run_analyze(const std::string& run_dir, const std::string& position,
                const std::string& ref_path, const std::string& resp_path,
                const std::string& quantity, double f_min, double f_max,
                const std::string& json_path, const std::string& csv_path,
                const std::string& method, int points, double w0, const std::vector<double>& at_hz,
                bool require_band) {
  const auto coverage =
      require_band ? daemon::BandCoverage::require : daemon::BandCoverage::overlap;
  try {
    dsp::BodeOptions options;
    options.f_min_hz = f_min;
    options.f_max_hz = f_max;
    options.n_points = points;
    options.w0 = w0;
    options.reference =
        quantity == "angle" ? dsp::ReferenceQuantity::angle : dsp::ReferenceQuantity::rate;
    options.method = method == "paper" ? dsp::BodeMethod::paper : dsp::BodeMethod::same_instant;
    nlohmann::json run_fields;
    daemon::OfflineResult result;
    if (!run_dir.empty()) {
      const std::vector<std::string> names = position.empty()
                                                 ? daemon::run_imu_streams(run_dir)
                                                 : std::vector<std::string>{"imu-" + position};
      if (names.size() > 1)
        return analyze_units(run_dir, names, options, at_hz, coverage, json_path, csv_path);
      daemon::RunStreams streams =
          daemon::load_run_streams(run_dir, -1, names.empty() ? "imu" : names.front());
      // As the daemon did: the response times the step's mounting sign.
      for (double& v : streams.response.values) v *= streams.response_sign;
      result =
          daemon::analyze_gridded(streams.reference, streams.response, options, at_hz, coverage);
      for (const auto& note : streams.notes)
        std::fprintf(stderr, "sweepbench analyze: %s\n", note.c_str());
      run_fields = {{"run_dir", run_dir},
                    {"time_source",
                     {{"reference", streams.time_source_reference},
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
    if (!csv_path.empty())
      daemon::write_file_atomically(csv_path, daemon::bode_csv(result.summary));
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
    options.log = [](const std::string& m) {
      std::fprintf(stderr, "sweepbench capture: %s\n", m.c_str());
    };
    if (!sweep_text.empty()) {
      daemon::SweepRequest sweep;
      char tail = 0;
      if (std::sscanf(sweep_text.c_str(), "%lf,%lf,%lf%c", &sweep.f_start_hz, &sweep.f_end_hz,
                      &sweep.duration_s, &tail) != 3 ||
          !(sweep.f_start_hz > 0) || !(sweep.f_end_hz > 0) || !(sweep.duration_s > 0))
        throw std::invalid_argument("--sweep '" + sweep_text +
                                    "': expected f0,f1,T (Hz, Hz, s; all > 0)");
      sweep.amplitude_dps = amplitude_dps;
      sweep.preroll_s = preroll_s;
      sweep.postroll_s = postroll_s;
      options.sweep = sweep;
    }
    const daemon::CaptureResult r = daemon::run_capture(bench, options);
    auto by_stream = [](const daemon::CaptureResult& res) {
      nlohmann::json j = nlohmann::json::object();
      for (const auto& [name, n] : res.imu_samples_by_stream) j[name] = n;
      return j;
    };
    std::printf("%s\n", nlohmann::json({{"run_dir", out_dir},
                                        {"imu_samples", r.imu_samples},
                                        {"imu_samples_by_stream", by_stream(r)},
                                        {"imu_discarded", r.imu_discarded},
                                        {"adc_discarded", r.adc_discarded},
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
  for (const fs::path& candidate :
       {self.parent_path() / "benchsim", self.parent_path().parent_path() / "sim" / "benchsim"}) {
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
      if (!range)
        throw daemon::InputError(run_dir + ": no sweep recorded: give --f-min and --f-max");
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
        r.phase_rms_deg, r.mag_mean_db, r.time_basis.c_str(), r.setting.c_str(), r.setting_before_s,
        r.setting_after_s);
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

// The subcommands' options, each filled by CLI11 at parse time (it keeps pointers to them: they
// live in main() for the whole run). One add_* per subcommand declares its options, in the
// order `--help` shows them; one *_command runs it after the parse.

struct AnalyzeCommand {
  CLI::App* sub = nullptr;
  std::string run_dir, position, ref_path, resp_path, quantity, json_path, csv_path,
      method = "default";
  double f_min = 0.0, f_max = 0.0, w0 = 0.0;
  int points = 400;
  std::vector<double> at_hz;
  bool require_band = false;
  // Asked after the parse: required without --run, defaulted from the run with it.
  CLI::Option* ref_opt = nullptr;
  CLI::Option* resp_opt = nullptr;
  CLI::Option* quantity_opt = nullptr;
  CLI::Option* fmin_opt = nullptr;
  CLI::Option* fmax_opt = nullptr;
  CLI::Option* json_opt = nullptr;
  CLI::Option* method_opt = nullptr;
  CLI::Option* points_opt = nullptr;
};

void add_analyze(CLI::App& app, AnalyzeCommand& c) {
  auto* analyze = c.sub =
      app.add_subcommand("analyze", "Bode analysis of a reference and a response recording");
  // With --run the streams come from a run directory: --reference/--response/
  // --reference-quantity are not used; --f-min/--f-max/--points/--method default to the
  // analysis the daemon ran (the test config in the run's config.json), else to the captured
  // sweep; nothing is written unless --json/--csv say where (never into the run directory
  // unasked: its report.json is the daemon's). Without --run all are required as before
  // (checked by require_analyze_inputs, so the messages stay CLI11's).
  auto* run_opt = analyze->add_option("--run", c.run_dir, "a run directory written by `capture`");
  auto* position_opt = analyze->add_option(
      "--position", c.position,
      "with --run on a bench with fixture positions: that unit only (default: every unit)");
  position_opt->needs(run_opt);
  c.ref_opt = analyze->add_option("--reference", c.ref_path, "reference CSV (t_s,value)");
  c.resp_opt = analyze->add_option("--response", c.resp_path, "response CSV (t_s,value), deg/s");
  c.quantity_opt =
      analyze->add_option("--reference-quantity", c.quantity, "angle (deg) or rate (deg/s)")
          ->check(CLI::IsMember({"angle", "rate"}));
  c.fmin_opt = analyze->add_option("--f-min", c.f_min, "lowest analysis frequency, Hz")
                   ->check(CLI::PositiveNumber);
  c.fmax_opt = analyze->add_option("--f-max", c.f_max, "highest analysis frequency, Hz")
                   ->check(CLI::PositiveNumber);
  c.json_opt = analyze->add_option("--json", c.json_path, "output JSON");
  run_opt->excludes(c.ref_opt)->excludes(c.resp_opt)->excludes(c.quantity_opt);
  analyze->add_option("--csv", c.csv_path, "also write the Bode table as CSV");
  c.method_opt =
      analyze->add_option("--method", c.method, "default (same-instant) or paper (own maxima)")
          ->check(CLI::IsMember({"default", "paper"}));
  c.points_opt =
      analyze->add_option("--points", c.points, "number of log-spaced analysis frequencies")
          ->check(CLI::Range(2, 100000));
  analyze->add_option("--w0", c.w0,
                      "force a constant Morlet w0 (default: chirp-matched; paper: 5)");
  analyze->add_option("--at-hz", c.at_hz, "also report gain and phase at these frequencies");
  analyze->add_flag("--require-band", c.require_band,
                    "fail (exit 2) when the sweep in the data does not cover --f-min..--f-max "
                    "(default: analyse the overlap, warn, list the rest as rejected)");
}

// Without --run: the options CLI11 cannot require (--run excludes some and defaults the rest).
void require_analyze_inputs(const AnalyzeCommand& c) {
  for (auto* opt : {c.ref_opt, c.resp_opt, c.quantity_opt, c.fmin_opt, c.fmax_opt, c.json_opt})
    if (opt->count() == 0) throw CLI::RequiredError(opt->get_name());
}

// With --run: the analysis the daemon ran (the run's test config), else the recorded sweep,
// for what the command line leaves open.
void default_analyze_from_run(AnalyzeCommand& c) {
  if (const auto plan = daemon::run_test_analysis(c.run_dir)) {
    if (c.fmin_opt->count() == 0) c.f_min = plan->f_min_hz;
    if (c.fmax_opt->count() == 0) c.f_max = plan->f_max_hz;
    if (c.points_opt->count() == 0) c.points = plan->points;
    if (c.method_opt->count() == 0 && plan->method == dsp::BodeMethod::paper) c.method = "paper";
  } else if (c.fmin_opt->count() == 0 || c.fmax_opt->count() == 0) {
    const auto range = daemon::run_sweep_range(c.run_dir);
    if (!range)
      throw daemon::InputError(c.run_dir + ": no sweep recorded: give --f-min and --f-max");
    if (c.fmin_opt->count() == 0) c.f_min = range->first;
    if (c.fmax_opt->count() == 0) c.f_max = range->second;
  }
}

int analyze_command(AnalyzeCommand& c) {
  if (c.run_dir.empty())
    return run_analyze("", "", c.ref_path, c.resp_path, c.quantity, c.f_min, c.f_max, c.json_path,
                       c.csv_path, c.method, c.points, c.w0, c.at_hz, c.require_band);
  try {
    default_analyze_from_run(c);
  } catch (const daemon::InputError& e) {
    std::fprintf(stderr, "sweepbench analyze: %s\n", e.what());
    return kExitError;
  }
  return run_analyze(c.run_dir, c.position, "", "", "angle", c.f_min, c.f_max, c.json_path,
                     c.csv_path, c.method, c.points, c.w0, c.at_hz, c.require_band);
}

struct SimulateCommand {
  CLI::App* sub = nullptr;
  std::string scenario, out_dir;
};

void add_simulate(CLI::App& app, SimulateCommand& c) {
  c.sub = app.add_subcommand("simulate",
                             "write reference.csv, response.csv and truth.json from a scenario");
  c.sub->add_option("--scenario", c.scenario, "scenario JSON (sim/scenarios/)")->required();
  c.sub->add_option("--out", c.out_dir, "output directory")->required();
}

struct CaptureCommand {
  CLI::App* sub = nullptr;
  std::string bench_path, endpoints_path, out_dir, sweep_text;
  double seconds = 0.0, amplitude_dps = 10.0, preroll_s = 1.0, postroll_s = 0.5;
};

void add_capture(CLI::App& app, CaptureCommand& c) {
  auto* capture = c.sub =
      app.add_subcommand("capture", "record a bench's streams to a run directory");
  capture->add_option("--config", c.bench_path, "bench config JSON (config/benches/)")->required();
  capture->add_option("--seconds", c.seconds, "how long to record, s")
      ->required()
      ->check(CLI::PositiveNumber);
  capture->add_option("--out", c.out_dir, "run directory to create")->required();
  capture->add_option("--sweep", c.sweep_text,
                      "command a log sweep f0,f1,T over Modbus (Hz, Hz, s)");
  capture->add_option("--amplitude-dps", c.amplitude_dps, "sweep rate amplitude, deg/s")
      ->check(CLI::PositiveNumber);
  capture->add_option("--preroll-s", c.preroll_s, "sweep pre-roll, s")
      ->check(CLI::NonNegativeNumber);
  capture->add_option("--postroll-s", c.postroll_s, "sweep post-roll, s")
      ->check(CLI::NonNegativeNumber);
  capture->add_option("--endpoints", c.endpoints_path,
                      "benchsim endpoints file (overrides from_endpoints)");
}

struct CalibrateCommand {
  CLI::App* sub = nullptr;
  std::string run_dir, known = "ideal", json_path, update_bench;
  double f_min = 0.0, f_max = 0.0;
  int points = 200;
  CLI::Option* fmin_opt = nullptr;
  CLI::Option* fmax_opt = nullptr;
};

void add_calibrate(CLI::App& app, CalibrateCommand& c) {
  auto* calibrate = c.sub = app.add_subcommand(
      "calibrate",
      "measure the bench's residual delay from a run with a reference IMU of known response");
  calibrate->add_option("--run", c.run_dir, "a run directory recorded with the reference IMU")
      ->required();
  calibrate->add_option("--known", c.known,
                        "the reference IMU's response: ideal (H = 1) or a JSON table (truth.json)");
  c.fmin_opt =
      calibrate->add_option("--f-min", c.f_min, "lowest frequency, Hz")->check(CLI::PositiveNumber);
  c.fmax_opt = calibrate->add_option("--f-max", c.f_max, "highest frequency, Hz")
                   ->check(CLI::PositiveNumber);
  calibrate->add_option("--points", c.points, "analysis frequencies")
      ->check(CLI::Range(20, 100000));
  calibrate->add_option("--json", c.json_path, "write the result as JSON");
  calibrate->add_option("--update-bench", c.update_bench,
                        "rewrite this bench config with the calibrated latency (or strobe offset)");
}

// The results commands (daemon/results/results_commands.h): the bench's history index, its
// statistics, the fleet outbox and the fleet database's schema.
void add_results_source(CLI::App* sub, daemon::results::ResultsSource& s) {
  sub->add_option("--data-dir", s.data_dir,
                  "the bench's data directory (default /var/lib/sweepbench)");
  sub->add_option("--bench", s.bench_file, "a bench config: its data_dir (and results.postgres)");
}

void add_results_filter(CLI::App* sub, daemon::results::HistoryFilter& f) {
  sub->add_option("--serial", f.serial_number, "one unit's serial number");
  sub->add_option("--part", f.part_number, "a part number");
  sub->add_option("--since", f.since_utc, "runs started on or after DATE (YYYY-MM-DD, UTC)");
  sub->add_option("--verdict", f.verdict, "pass, fail, invalid, retest or error");
  sub->add_option("--station", f.station_id, "a station id");
  sub->add_option("--test", f.test_name, "a test config's name");
  sub->add_option("--axis", f.axis, "x, y or z: only that axis' steps");
  sub->add_option("--position", f.position, "a fixture position: that unit of several-unit runs");
}

CLI::App* add_history(CLI::App& app, daemon::results::HistoryOptions& o) {
  auto* sub = app.add_subcommand("history", "the bench's runs from its results index");
  add_results_source(sub, o.source);
  add_results_filter(sub, o.filter);
  sub->add_flag("--json", o.json, "print {\"runs\": [...]}");
  sub->add_flag("--rebuild", o.rebuild, "recreate the index from the run directories first");
  sub->add_flag("--requeue", o.requeue,
                "with --rebuild: queue every run for the fleet database again");
  return sub;
}

CLI::App* add_stats(CLI::App& app, daemon::results::StatsOptions& o) {
  auto* sub = app.add_subcommand("stats", "statistics of a metric: mean, sd, Cpk, yields");
  add_results_source(sub, o.source);
  add_results_filter(sub, o.filter);
  sub->add_option("--metric", o.metric,
                  "bandwidth_hz (default), phase_at_bandwidth_deg, low_frequency_gain_db");
  sub->add_flag("--json", o.json, "print {\"count\": N, ...}");
  sub->add_option("--html", o.html_path, "write a trend page (the metric per run over time)");
  sub->add_option("--postgres", o.source.postgres,
                  "the fleet database (libpq CONNINFO) instead of the bench's index");
  sub->add_flag("--by-station", o.by_station, "the statistics per station too");
  return sub;
}

struct OutboxCommand {
  daemon::results::ResultsSource source;
  bool json = false;
};

CLI::App* add_outbox(CLI::App& app, OutboxCommand& o) {
  auto* sub = app.add_subcommand("outbox", "results waiting for the fleet database, and why");
  add_results_source(sub, o.source);
  sub->add_flag("--json", o.json, "print {\"pending\": [...], \"sink\": {...}}");
  return sub;
}

CLI::App* add_db(CLI::App& app, daemon::results::ResultsSource& s, CLI::App*& migrate) {
  auto* sub = app.add_subcommand("db", "the fleet database (PostgreSQL)");
  sub->require_subcommand(1);
  migrate = sub->add_subcommand("migrate", "apply the schema migrations the database lacks");
  migrate->add_option("--postgres", s.postgres, "libpq CONNINFO (else --bench's results.postgres)");
  migrate->add_option("--bench", s.bench_file, "a bench config with results.postgres");
  return sub;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"sweepbench: frequency-response acceptance tests of IMU rate channels"};
  app.require_subcommand(1);
  AnalyzeCommand analyze;
  add_analyze(app, analyze);
  SimulateCommand simulate;
  add_simulate(app, simulate);
  CaptureCommand capture;
  add_capture(app, capture);
  CalibrateCommand calibrate;
  add_calibrate(app, calibrate);
  // The daemon client: run, status, abort, confirm, list, report (daemon/cli/cli_client.h).
  daemon::ClientCommands* client = daemon::add_client_commands(app);
  daemon::TableCheckArgs table_check;
  CLI::App* table_check_sub = app.add_subcommand(
      "table-check", "check a bench's table against docs/table-interface.md (tiny test motion)");
  table_check_sub->add_option("--bench", table_check.bench_path, "bench config JSON")->required();
  table_check_sub->add_option("--endpoints", table_check.endpoints_path,
                              "benchsim endpoints file (overrides from_endpoints)");
  table_check_sub->add_flag("--skip-estop", table_check.skip_estop,
                            "do not exercise the e-stop command");
  table_check_sub->add_flag("--json", table_check.json, "machine-readable output");
  daemon::results::HistoryOptions history;
  CLI::App* history_sub = add_history(app, history);
  daemon::results::StatsOptions stats;
  CLI::App* stats_sub = add_stats(app, stats);
  OutboxCommand outbox;
  CLI::App* outbox_sub = add_outbox(app, outbox);
  daemon::results::ResultsSource db;
  CLI::App* db_migrate = nullptr;
  add_db(app, db, db_migrate);
  daemon::plan::PlanArgs plan;
  CLI::App* plan_sub = daemon::plan::add_plan_command(app, plan);

  try {
    app.parse(argc, argv);
    if (*analyze.sub && analyze.run_dir.empty()) require_analyze_inputs(analyze);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : kExitError;
  }
  if (*analyze.sub) return analyze_command(analyze);
  if (*capture.sub)
    return run_capture_command(capture.bench_path, capture.endpoints_path, capture.seconds,
                               capture.out_dir, capture.sweep_text, capture.amplitude_dps,
                               capture.preroll_s, capture.postroll_s);
  if (*simulate.sub) return run_simulate(simulate.scenario, simulate.out_dir);
  if (*calibrate.sub)
    return run_calibrate(calibrate.run_dir, calibrate.known, calibrate.f_min, calibrate.f_max,
                         calibrate.fmin_opt->count() > 0 && calibrate.fmax_opt->count() > 0,
                         calibrate.points, calibrate.json_path, calibrate.update_bench);
  if (*history_sub) return daemon::results::history_command(history);
  if (*stats_sub) return daemon::results::stats_command(stats);
  if (*outbox_sub) return daemon::results::outbox_command(outbox.source, outbox.json);
  if (*db_migrate) return daemon::results::db_migrate_command(db);
  if (*table_check_sub) return daemon::table_check_command(table_check);
  if (*plan_sub) return daemon::plan::plan_command(plan);
  if (const int code = daemon::run_client_command(client); code >= 0) return code;
  return kExitError;
}
