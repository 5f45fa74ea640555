// `sweepbench plan TEST.json --bench BENCH.json --unit-model M.json`: the CLI side of the
// planner (planner.h). Prints a table per candidate and the proposal, writes --json FILE.
// Exit status: 0 a duration meets the spec (the proposal), 1 none does (not even the test's
// own), 2 bad input (each error names its file and JSON path).
#pragma once

#include <CLI/CLI.hpp>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "daemon/plan/planner.h"

namespace sweepbench::daemon::plan {

struct PlanArgs {
  std::string test_path;
  std::string bench_path;
  std::string endpoints_path;  // a benchsim endpoints file (addresses are not used)
  std::string unit_model_path;
  std::string json_path;
  double max_sigma_fraction = 0.1;
  double validity_headroom = kDefaultValidityHeadroom;
  double min_duration_s = 1.0;
  double noise_density_dps_per_rthz = 0.0;
  int recordings = 5;
  std::uint64_t seed = 0;
  CLI::Option* noise_density_opt = nullptr;
  CLI::Option* seed_opt = nullptr;
};

// A bench config for planning: its device addresses are not used, so without endpoints_path
// placeholders stand in for its from_endpoints file (which need not exist).
BenchConfig load_bench_for_plan(const std::string& bench_path,
                                const std::string& endpoints_path = "");

CLI::App* add_plan_command(CLI::App& app, PlanArgs& args);
int plan_command(const PlanArgs& args);

// The result as `--json` writes it (docs/plan.md "Output").
nlohmann::json plan_to_json(const PlanResult& result, const PlanInputs& in, const PlanArgs& args);
// The table printed on stdout.
std::string plan_text(const PlanResult& result, const PlanInputs& in);

}  // namespace sweepbench::daemon::plan
