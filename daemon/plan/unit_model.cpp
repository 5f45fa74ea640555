#include "daemon/plan/unit_model.h"

#include <cmath>

#include "drivers/config_json.h"

namespace sweepbench::daemon::plan {

namespace {

using Json = nlohmann::json;
using drivers::config_json::Reader;

// Keys of a scenario the plan does not use (the test's sweep is planned).
constexpr const char* kIgnoredScenarioKeys[] = {"name", "sweep", "transports", "faults", "gpio"};

std::string prefix(const std::string& context) {
  return "unit model: " + context;
}

}  // namespace

UnitModel parse_unit_model(const Json& j, const std::string& context) {
  try {
    const Reader r(prefix(context));
    r.expect_object(
        j, "",
        {"imu", "reference", "table", "seed", "name", "sweep", "transports", "faults", "gpio"});
    UnitModel m;
    m.file = context;
    m.imu = r.expect_any_object(r.required(j, "", "imu"), "imu");
    m.reference = r.expect_any_object(r.required(j, "", "reference"), "reference");
    if (const Json* t = Reader::optional(j, "table")) m.table = r.expect_any_object(*t, "table");
    if (const Json* s = Reader::optional(j, "seed")) m.seed = r.uint64(*s, "seed");
    for (const char* key : kIgnoredScenarioKeys)
      if (j.contains(key)) m.ignored.emplace_back(key);
    const Json* quantity = Reader::optional(m.reference, "quantity");
    if (quantity == nullptr || !quantity->is_string() || quantity->get<std::string>() != "angle")
      r.fail("reference.quantity",
             "must be \"angle\": the daemon analyses the table's angle feedback");
    return m;
  } catch (const PlanError&) {
    throw;
  } catch (const std::invalid_argument& e) {
    throw PlanError(e.what());
  }
}

UnitModel load_unit_model(const std::string& file) {
  Json j;
  try {
    j = drivers::config_json::load_file("unit model", file);
  } catch (const std::invalid_argument& e) {
    throw PlanError(e.what());
  }
  return parse_unit_model(j, file);
}

void set_noise_density(UnitModel& model, double density_dps_per_rthz) {
  if (!std::isfinite(density_dps_per_rthz) || density_dps_per_rthz < 0.0)
    throw PlanError("--imu-noise-density: must be a finite number >= 0 (deg/s/sqrt(Hz))");
  double rate_hz = 2000.0;  // the scenario's default internal rate
  if (const auto it = model.imu.find("internal_rate_hz"); it != model.imu.end()) {
    if (!it->is_number() || !std::isfinite(it->get<double>()) || it->get<double>() <= 0.0)
      throw PlanError(prefix(model.file) + ": imu.internal_rate_hz: must be a number > 0");
    rate_hz = it->get<double>();
  }
  Json& noise = model.imu["noise"];
  if (noise.is_null()) noise = Json::object();
  if (!noise.is_object()) throw PlanError(prefix(model.file) + ": imu.noise: must be an object");
  noise["white_dps"] = density_dps_per_rthz * std::sqrt(rate_hz / 2.0);
}

sim::Scenario candidate_scenario(const TestConfig& test, const UnitModel& model, double duration_s,
                                 std::uint64_t seed) {
  const SweepPlan& s = test.sweep;
  Json table = model.table;
  table["amplitude"] = s.amplitude;
  table["amplitude_unit"] = s.amplitude_unit == drivers::AmplitudeUnitCode::deg ? "deg" : "deg/s";
  const Json j = {{"name", "plan"},
                  {"seed", seed},
                  {"sweep",
                   {{"kind", s.law == drivers::SweepModeCode::linear ? "linear" : "log"},
                    {"f_start_hz", s.f_start_hz},
                    {"f_end_hz", s.f_end_hz},
                    {"duration_s", duration_s},
                    {"preroll_s", s.preroll_s},
                    {"postroll_s", s.postroll_s}}},
                  {"table", table},
                  {"reference", model.reference},
                  {"imu", model.imu}};
  try {
    return sim::parse_scenario(j);
  } catch (const std::invalid_argument& e) {
    // "scenario: <path>: <problem>": a path in the model's sections is the model's; the rest is
    // the test's sweep as the model's devices see it (e.g. above the IMU's Nyquist frequency).
    std::string what = e.what();
    const std::string head = std::string(sim::kScenarioContext) + ": ";
    if (what.rfind(head, 0) == 0) what = what.substr(head.size());
    const bool model_path = what.rfind("imu", 0) == 0 || what.rfind("reference", 0) == 0 ||
                            (what.rfind("table", 0) == 0 && what.rfind("table.amplitude", 0) != 0);
    if (model_path) throw PlanError(prefix(model.file) + ": " + what);
    throw PlanError("the test's sweep (" + std::to_string(duration_s) + " s) with unit model " +
                    model.file + ": " + what);
  }
}

}  // namespace sweepbench::daemon::plan
