// A run's traceability (report.json "traceability", docs/daemon.md "Traceability"): where it ran
// (station, fixture), with which reference chain (the bench's calibration records, each marked
// expired or not on the run's UTC date), by whom (the control socket peer's uid and user name,
// and the name the request states), with which software (version, build id) and which configs
// (the hashes of the bench as run and of the test), under which run UUID, and the override that
// let a run with an expired calibration go ahead, if any.
//
//   "traceability": {
//     "run_uuid": "3f2b...-4...", "run_date_utc": "2026-12-17",
//     "station_id": "ST-03" | null, "fixture_id": "FX-12" | null,
//     "operator": {"uid": 1000 | null, "user": "alice" | null, "stated": "J. Doe" | null},
//     "software": {"version": "0.1.0", "build_id": "b68f8f4-dirty" | "unknown"},
//     "config_hashes": {"bench": "<16 hex>", "test": "<16 hex>"},
//     "calibrations": [{"item", "serial_number", "certificate" | null, "calibrated_on" | null,
//                       "due", "expired": bool}],
//     "override": null | {"expired_calibration": {"reason": "...",
//                                                 "expired": [{"item", "serial_number", "due"}]}}
//   }
#pragma once

#include <cstddef>
#include <cstdint>
#include <ctime>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "daemon/config/bench_config.h"
#include "daemon/config/test_config.h"

namespace sweepbench::daemon {

struct OperatorIdentity {
  std::optional<std::uint32_t> uid;  // the control socket peer's (SO_PEERCRED); none in process
  std::optional<std::string> user;   // uid's name in the password database, if it has one
  std::string stated;                // the request's "operator" ("" when not given)
};

// uid's user name from the password database (getpwuid_r); nullopt when it has none.
std::optional<std::string> user_name(std::uint32_t uid);

// A run that went ahead although calibrations were past due.
struct CalibrationOverride {
  std::string reason;                      // the request's override.expired_calibration
  std::vector<CalibrationRecord> expired;  // the records past due on the run's date
};

struct Traceability {
  std::string run_uuid;
  CalendarDate run_date;   // UTC
  std::string station_id;  // "" when the bench config has none
  std::string fixture_id;
  std::vector<CalibrationRecord> calibrations;  // the bench's, as used
  OperatorIdentity operator_identity;
  std::string bench_config_hash;  // config_hash of the bench as run (to_json)
  std::string test_config_hash;   // config_hash of the test as given
  std::optional<CalibrationOverride> calibration_override;
};

// The facts the bench, the test and the date give (no operator, no override).
Traceability make_traceability(const BenchConfig& bench, const TestConfig& test,
                               const CalendarDate& run_date, std::string run_uuid);

// report.json's "traceability" object (the shape above); null for none.
nlohmann::json traceability_json(const Traceability& trace);
nlohmann::json traceability_json(const std::optional<Traceability>& trace);

// A random (version 4) UUID, "xxxxxxxx-xxxx-4xxx-yxxx-xxxxxxxxxxxx" in lower-case hex, from
// getrandom(2) (or /dev/urandom). Throws std::runtime_error when neither gives 16 bytes.
std::string random_uuid_v4();

// The build's id: `git describe --always --dirty` of the source tree when CMake was configured
// (SWEEPBENCH_BUILD_ID), "unknown" outside a git checkout.
const char* build_id();

// The UTC calendar date of t.
CalendarDate utc_date(std::time_t t);

}  // namespace sweepbench::daemon
