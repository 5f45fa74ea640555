// accuracy_report: the main job's comparison of `sweepbench analyze` results with the exact
// truth of the scenario they were simulated from, printed like PAPER.md's Table 1.
//   accuracy_report --scenario sim/scenarios/paper.json --result analysis.json
//                   [--paper-result analysis-paper.json] [--f-lo 1.2 --f-hi 171]
//                   [--imu-only] [--json errors.json]
// --imu-only compares with the IMU channel alone (no transport latency, no reference delay):
// what a strobe-timed or calibrated bench should report. --json writes the errors.
// Exit 0 when the default method meets the accuracy suite's bounds, 1 otherwise, 2 on bad input.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <fstream>
#include <iostream>

#include "sim/scenario.h"
#include "tests/support/accuracy_check.h"

using namespace sweepbench;

int main(int argc, char** argv) {
  CLI::App app{"compare analyze results with a scenario's exact truth"};
  std::string scenario_path, result_path, paper_path;
  double f_lo = 1.2, f_hi = 171.0;
  app.add_option("--scenario", scenario_path)->required();
  app.add_option("--result", result_path, "sweepbench analyze --json output (default method)")->required();
  app.add_option("--paper-result", paper_path, "the same with --method paper");
  app.add_option("--f-lo", f_lo);
  app.add_option("--f-hi", f_hi);
  bool imu_only = false;
  std::string json_path;
  app.add_flag("--imu-only", imu_only, "truth of the IMU alone (no latency, no reference delay)");
  app.add_option("--json", json_path, "write the errors as JSON");
  CLI11_PARSE(app, argc, argv);
  try {
    const sim::Scenario scenario = sim::load_scenario(scenario_path);
    const sim::Truth whole = accuracy::truth_of(scenario);
    const sim::Truth truth =
        imu_only ? sim::Truth(whole.imu_chain(), 0.0, 0.0, whole.reference_quantity(),
                              whole.f_min_hz(), whole.f_max_hz())
                 : whole;
    auto load = [](const std::string& path) {
      std::ifstream in(path);
      if (!in) throw std::runtime_error(path + ": cannot open");
      return accuracy::summary_from_json(nlohmann::json::parse(in));
    };
    const dsp::BodeSummary ours = load(result_path);
    std::optional<dsp::BodeSummary> paper;
    if (!paper_path.empty()) paper = load(paper_path);
    std::printf("Scenario %s: %s\n\n", scenario.name.c_str(), scenario.sweep.describe().c_str());
    std::printf("%s\n", accuracy::format_table1(ours, paper ? &*paper : nullptr, truth).c_str());
    std::printf("truth = the whole chain a user receives (model x 5-sample average x timestamp "
                "convention); the paper's columns are its own model and estimate (PAPER.md).\n\n");
    const auto r = accuracy::compare_with_truth(ours, truth, f_lo, f_hi);
    if (!json_path.empty()) {
      auto opt = [](const std::optional<double>& v) {
        return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
      };
      const bool bw = r.bandwidth_hz && r.true_bandwidth_hz;
      std::ofstream(json_path) << nlohmann::json{
          {"max_mag_error_db", r.max_mag_error_db},
          {"max_phase_error_deg", r.max_phase_error_deg},
          {"bandwidth_hz", opt(r.bandwidth_hz)},
          {"true_bandwidth_hz", opt(r.true_bandwidth_hz)},
          {"bandwidth_error_percent", bw ? nlohmann::json(r.bandwidth_error_percent()) : nullptr},
          {"phase_at_bandwidth_error_deg",
           bw ? nlohmann::json(r.phase_at_bandwidth_error_deg()) : nullptr},
          {"imu_only", imu_only}}.dump(1)
                                << "\n";
    }
    std::printf("%s", accuracy::format_summary("default (same-instant) method, 1.2-171 Hz", r).c_str());
    if (paper) {
      const auto rp = accuracy::compare_with_truth(*paper, truth, f_lo, f_hi);
      std::printf("%s", accuracy::format_summary("paper method (own maxima, w0 = 5), 1.2-171 Hz", rp).c_str());
      std::printf("  the paper itself: bandwidth error 2.701 %%, phase error 5.929 %% (-40.544 vs "
                  "-41.3002 deg), -13.08 %% at 167.9 Hz\n");
    }
    const bool pass = r.max_mag_error_db <= 0.01 && r.max_phase_error_deg <= 0.1 &&
                      std::abs(r.bandwidth_error_percent()) <= 0.05 &&
                      std::abs(r.phase_at_bandwidth_error_deg()) <= 0.1;
    std::printf("\nbounds (0.01 dB, 0.1 deg, 0.05 %% bandwidth, 0.1 deg at bandwidth): %s\n",
                pass ? "MET" : "NOT MET");
    return pass ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "accuracy_report: %s\n", e.what());
    return 2;
  }
}
