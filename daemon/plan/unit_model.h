// The unit under test as `sweepbench plan` models it (docs/plan.md "The unit model"): the IMU's
// nominal chain and noise and the bench's reference channel, in the scenario file's own format
// (docs/scenario.md), so a scenario can serve as a unit model as it is.
//
//   {"imu": {...},        required: a scenario "imu" section (model, rates, average, noise, ...)
//    "reference": {...},  required: a scenario "reference" section; "quantity" must be "angle"
//                         (the daemon analyses the table's angle feedback)
//    "table": {...},      optional: a scenario "table" section (ramp, servo lag, limits); its
//                         amplitude is replaced by the test's
//    "seed": N}           optional: the synthetic recordings' noise seed (default 1)
// A whole scenario file is accepted: its "name", "sweep", "transports", "faults" and "gpio" are
// ignored (the test's sweep is planned), and each ignored key is listed in `ignored`.
// Errors are PlanError "unit model: <file>: <json.path>: <problem>".
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "daemon/config/test_config.h"
#include "sim/scenario.h"

namespace sweepbench::daemon::plan {

// Bad input to the planner: one line naming the file and the JSON path.
class PlanError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

struct UnitModel {
  std::string file;  // where it was read from ("" in memory); names it in messages
  nlohmann::json imu = nlohmann::json::object();
  nlohmann::json reference = nlohmann::json::object();
  nlohmann::json table = nlohmann::json::object();
  std::uint64_t seed = 1;
  std::vector<std::string> ignored;  // top-level keys of a scenario that the plan does not use
};

// context: the file name (or "request") for messages.
UnitModel parse_unit_model(const nlohmann::json& j, const std::string& context);
UnitModel load_unit_model(const std::string& file);

// The unit's noise as measured at rest, one-sided density in deg/s/sqrt(Hz) (report.json's
// rest noise_density_dps_per_rthz): sets imu.noise.white_dps to density * sqrt(fs_int / 2),
// the per-internal-sample rms whose output has that density (docs/scenario.md "imu"); the
// random walk and drift of the model stay. Throws PlanError for a density that is not a finite
// number >= 0 or an internal rate that is not a finite number > 0.
void set_noise_density(UnitModel& model, double density_dps_per_rthz);

// The scenario of one synthetic recording: the test's sweep law, band, pre/post-roll and
// amplitude with the given sweep duration, the unit model's table, reference and IMU, the
// given noise seed. Throws PlanError naming the unit model's JSON path (or the test's sweep)
// when sim::parse_scenario rejects it.
sim::Scenario candidate_scenario(const TestConfig& test, const UnitModel& model, double duration_s,
                                 std::uint64_t seed);

}  // namespace sweepbench::daemon::plan
