// Statistics of a metric over runs, the same for the bench's index and the fleet database:
// count, mean, standard deviation, min/max, Cpk against the test's limits, and the yields.
//
// Definitions (docs/results.md "Statistics"):
//   values        the metric of every step of the runs (a step without it, e.g. a bandwidth not
//                 reached inside the band or a step not analysed, is counted in `missing`)
//   sd            the sample standard deviation (n - 1)
//   cpk           min((USL - mean) / 3 sd, (mean - LSL) / 3 sd) over the limits the test has
//                 (one-sided with one limit); null without a limit, with fewer than 2 values or
//                 sd = 0. The limits are the most recent run's; `limits_vary` says whether the
//                 runs' limits differ.
//   units         distinct serial numbers among the runs
//   yield         units whose last run passed / units
//   first_pass_yield  units whose first run passed / units
//   retests_per_unit  (runs - units) / units
// A run's order is its start time, then its run id. Every run counts, an aborted one too
// (verdict "error"): a unit that needed another run was not a first pass.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace sweepbench::daemon::results {

// The metrics `stats --metric` offers, and which limits of a test bound them.
struct MetricSpec {
  const char* name;       // the step's field (report.json steps[])
  const char* lower_key;  // test.limits key of the lower specification limit, or nullptr
  const char* upper_key;
};
inline constexpr MetricSpec kMetrics[] = {
    {"bandwidth_hz", "min_bandwidth_hz", "max_bandwidth_hz"},
    {"phase_at_bandwidth_deg", "phase_at_bandwidth_min_deg", "phase_at_bandwidth_max_deg"},
    {"low_frequency_gain_db", nullptr, nullptr},
};
// nullptr for an unknown name.
const MetricSpec* find_metric(const std::string& name);
// "bandwidth_hz, phase_at_bandwidth_deg, low_frequency_gain_db"
std::string metric_names();

struct StatsRun {
  std::string run_id, serial_number, station_id, started_utc, verdict;
  std::vector<double> values;  // the metric of each step that has it
  int missing = 0;             // steps without it
  std::optional<double> lsl, usl;
};

struct StatsResult {
  std::string metric;
  int count = 0, missing = 0, runs = 0, units = 0;
  std::optional<double> mean, sd, min, max, lsl, usl, cpk;
  bool limits_vary = false;
  std::optional<double> yield, first_pass_yield, retests_per_unit;
};

StatsResult compute_stats(const std::string& metric, std::vector<StatsRun> runs);
// {"count", "metric", "mean", "sd", "min", "max", "lsl", "usl", "cpk", "limits_vary", "missing",
//  "runs", "units", "yield", "first_pass_yield", "retests_per_unit"} (null where undefined).
nlohmann::json to_json(const StatsResult& s);

}  // namespace sweepbench::daemon::results
