#include "daemon/plan/plan_command.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "daemon/record/csv_stream.h"
#include "daemon/record/disk.h"

namespace sweepbench::daemon::plan {

namespace {

constexpr int kExitNone = 1;
constexpr int kExitError = 2;

// Stand-ins for the addresses a bench config may take from benchsim's endpoints file: the plan
// connects to nothing, so the bench's own endpoints file is not needed.
constexpr const char* kPlaceholderEndpoints =
    R"({"imu_serial_pty": "/dev/null", "imu_can_interface": "can0",
        "imu_can_socket": "/dev/null", "iio_dir": "/dev/null", "iio_device": "/dev/null",
        "modbus_tcp": {"host": "127.0.0.1", "port": 502}, "gpio_socket": "/dev/null"})";

}  // namespace

BenchConfig load_bench_for_plan(const std::string& bench_path, const std::string& endpoints_path) {
  if (!endpoints_path.empty()) return load_bench_config(bench_path, endpoints_path);
  char tmpl[] = "/tmp/sweepbench-plan-endpoints-XXXXXX";
  const int fd = mkstemp(tmpl);
  if (fd < 0) throw std::runtime_error("cannot create a temporary file in /tmp");
  close(fd);
  {
    std::ofstream out(tmpl);
    out << kPlaceholderEndpoints;
  }
  try {
    BenchConfig b = load_bench_config(bench_path, tmpl);
    std::filesystem::remove(tmpl);
    return b;
  } catch (...) {
    std::filesystem::remove(tmpl);
    throw;
  }
}

namespace {

PlanInputs load_inputs(const PlanArgs& a) {
  const TestConfig test = load_test_config(a.test_path);
  const BenchConfig bench = load_bench_for_plan(a.bench_path, a.endpoints_path);
  if (a.unit_model_path.empty())
    throw PlanError(
        "no unit model: give --unit-model M.json (a scenario's imu and reference sections). The "
        "bench config " +
        a.bench_path +
        " holds neither the IMU's channel model nor its noise, "
        "and plan reads no rest measurement; a noise density measured at rest can be given with "
        "--imu-noise-density, on top of a unit model's chain");
  UnitModel model = load_unit_model(a.unit_model_path);
  if (a.noise_density_opt && a.noise_density_opt->count() > 0)
    set_noise_density(model, a.noise_density_dps_per_rthz);
  return make_inputs(test, bench, model);
}

PlanOptions options_of(const PlanArgs& a) {
  PlanOptions o;
  o.max_sigma_fraction = a.max_sigma_fraction;
  o.validity_headroom = a.validity_headroom;
  o.min_duration_s = a.min_duration_s;
  o.recordings = a.recordings;
  if (a.seed_opt && a.seed_opt->count() > 0) o.seed = a.seed;
  return o;
}

}  // namespace

CLI::App* add_plan_command(CLI::App& app, PlanArgs& a) {
  CLI::App* sub = app.add_subcommand(
      "plan",
      "predict each limit's sigma for the test's sweep and shorter ones; propose the "
      "shortest that meets the spec (docs/plan.md)");
  sub->add_option("test", a.test_path, "test config JSON (config/tests/)")->required();
  sub->add_option("--bench", a.bench_path, "bench config JSON (config/benches/)")->required();
  sub->add_option("--unit-model", a.unit_model_path,
                  "the IMU's chain and noise and the reference: a scenario's imu and reference "
                  "sections (a scenario file serves)");
  sub->add_option("--endpoints", a.endpoints_path,
                  "benchsim endpoints file for the bench config (addresses are not used)");
  sub->add_option("--max-sigma-fraction", a.max_sigma_fraction,
                  "each limit's sigma must be at most this fraction of its tolerance (0.1)");
  sub->add_option("--validity-headroom", a.validity_headroom,
                  "each validity check must pass with this fraction of its limit to spare "
                  "(0.25): the synthetic table is not the bench's");
  sub->add_option("--min-duration-s", a.min_duration_s, "the shortest sweep tried, s (1)");
  a.noise_density_opt = sub->add_option(
      "--imu-noise-density", a.noise_density_dps_per_rthz,
      "the unit's noise density at rest, deg/s/sqrt(Hz): replaces the model's white noise");
  sub->add_option("--recordings", a.recordings,
                  "synthetic recordings per candidate, each must meet the spec (5)");
  a.seed_opt = sub->add_option("--seed", a.seed, "noise seed (default: the unit model's)");
  sub->add_option("--json", a.json_path, "write every candidate, limit and assumption as JSON");
  return sub;
}

int plan_command(const PlanArgs& a) {
  try {
    const PlanInputs in = load_inputs(a);
    const PlanResult r = plan_sweep(in, options_of(a));
    if (!a.json_path.empty())
      write_file_atomically(a.json_path, plan_to_json(r, in, a).dump(2) + "\n");
    std::fputs(plan_text(r, in).c_str(), stdout);
    return r.proposal ? 0 : kExitNone;
  } catch (const std::invalid_argument& e) {  // PlanError, the configs' errors
    std::fprintf(stderr, "sweepbench plan: %s\n", e.what());
  } catch (const InputError& e) {
    std::fprintf(stderr, "sweepbench plan: %s\n", e.what());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sweepbench plan: %s\n", e.what());
  }
  return kExitError;
}

}  // namespace sweepbench::daemon::plan
