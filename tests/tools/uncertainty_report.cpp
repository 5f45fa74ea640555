// The Monte Carlo check of the analysis' uncertainty at a size CI cannot afford: every noisy
// scenario of the accuracy suite (tests/support/uncertainty_check.h), N seeds each, and the
// fixed-window (w0 = 12) same-instant comparator on the same recordings.
//   build/tests/uncertainty_report --seeds 200
#include <CLI/CLI.hpp>
#include <cstdio>
#include <string>

#include "tests/support/uncertainty_check.h"

int main(int argc, char** argv) {
  CLI::App app{"Monte Carlo check of the Bode points' own sigma against exact truth"};
  int seeds = 50;
  double w0 = 0.0;
  bool comparator = false;
  bool plain = false;
  std::string only;
  app.add_option("--seeds", seeds, "recordings per scenario")->check(CLI::Range(1, 100000));
  app.add_option("--w0", w0, "force a constant w0 (0: the analyser's own windows)");
  app.add_flag("--comparator", comparator, "also run the fixed w0 = 12 same-instant ratio");
  app.add_flag("--plain", plain, "no envelope correction (the plain same-instant ratio)");
  app.add_option("--only", only, "only the scenarios whose label contains this");
  std::string scenario_file;
  double min_coverage = 0.995;
  app.add_option("--min-coverage", min_coverage, "window weight a point needs inside the record");
  app.add_option("--scenario", scenario_file, "a file of sim/scenarios/ instead of the noisy set");
  CLI11_PARSE(app, argc, argv);
  using namespace sweepbench;
  std::vector<accuracy::NoisyScenario> scenarios = accuracy::noisy_scenarios();
  if (!scenario_file.empty()) scenarios = {{scenario_file, scenario_file, nlohmann::json::object()}};
  for (const auto& sc : scenarios) {
    if (!only.empty() && sc.label.find(only) == std::string::npos) continue;
    dsp::BodeOptions o;
    o.w0 = w0;
    o.envelope_correction = !plain;
    o.min_coverage = min_coverage;
    std::printf("%s", accuracy::format_sigma_stats(sc.label, accuracy::monte_carlo(sc, o, seeds)).c_str());
    if (comparator) {
      std::printf("%s", accuracy::format_sigma_stats("  (fixed w0 = 12)",
                                                     accuracy::monte_carlo(sc, accuracy::fixed_window_comparator(), seeds))
                            .c_str());
    }
    std::fflush(stdout);
  }
}
