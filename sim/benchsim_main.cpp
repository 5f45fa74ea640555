// benchsim: the simulated bench (DESIGN.md "Simulator"; docs/benchsim.md).
//
//   benchsim --scenario FILE.json --offline-out DIR
//       Writes DIR/reference.csv, DIR/response.csv and DIR/truth.json (the recording the bench
//       would capture, and its exact truth) without opening any device; prints one line.
//
// Exit status: 0 success, 2 bad scenario or arguments (one-line error naming the field or
// file), 1 failure while running (e.g. the output directory cannot be written).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <stdexcept>
#include <string>

#include "sim/recording.h"
#include "sim/scenario.h"

namespace {

namespace fs = std::filesystem;

int run_offline(const sweepbench::sim::Scenario& scenario, const fs::path& out_dir) {
  const sweepbench::sim::Recording recording = sweepbench::sim::simulate_recording(scenario);
  sweepbench::sim::write_recording_csv(recording, out_dir);
  std::printf(
      "benchsim: wrote %s (%zu samples), %s (%zu samples), %s for scenario '%s'\n",
      (out_dir / "reference.csv").c_str(), recording.reference.size(),
      (out_dir / "response.csv").c_str(), recording.response.size(),
      (out_dir / "truth.json").c_str(), scenario.name.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"benchsim: a simulated vibration table, angle ADC, IMU and GPIO lines"};
  std::string scenario_path;
  std::string offline_out;
  app.add_option("--scenario", scenario_path, "scenario JSON (sim/scenarios/)")->required();
  app.add_option("--offline-out", offline_out,
                 "write reference.csv, response.csv and truth.json to this directory and exit");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : 2;
  }

  sweepbench::sim::Scenario scenario;
  try {
    scenario = sweepbench::sim::load_scenario(scenario_path);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "benchsim: %s\n", e.what());
    return 2;
  }

  try {
    if (!offline_out.empty()) return run_offline(scenario, offline_out);
    std::fprintf(stderr, "benchsim: nothing to do: give --offline-out DIR\n");
    return 2;
  } catch (const std::invalid_argument& e) {
    // The simulators validate what the parser lets through (a ScenarioError is one of these):
    // still a bad scenario, so the same exit status.
    std::fprintf(stderr, "benchsim: %s: %s\n", scenario_path.c_str(), e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "benchsim: %s\n", e.what());
    return 1;
  }
}
