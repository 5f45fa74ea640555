// The units of a run recorded on a bench with fixture positions (bench config `imus`): each
// IMU stream ("imu-<position>") analysed against the one shared reference, units in parallel
// on up to `threads` threads (each unit's analysis is independent; the reference is read and
// gridded once for all, load_run_reference). One unit's bad stream is that unit's error, never
// the others'; a bad reference is every unit's.
#pragma once

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "daemon/analysis/offline_analysis.h"
#include "daemon/analysis/run_analysis.h"

namespace sweepbench::daemon {

// work(0) .. work(n - 1), each once, on up to `threads` threads (0: one per hardware thread),
// the calling thread among them; returns when all are done. work must not throw.
void for_each_in_parallel(std::size_t n, std::size_t threads,
                          const std::function<void(std::size_t)>& work);

struct UnitAnalysis {
  std::string stream;    // "imu-P1"
  std::string position;  // "P1" ("" for a run's single "imu")
  OfflineResult result;  // empty when `error` is set
  std::string error;     // the InputError's message, or ""
  std::string time_source_response;
  std::string time_source_reference;
  std::vector<std::string> notes;
};

// Each stream of `streams` (names from run_imu_streams) analysed as `sweepbench analyze --run`
// analyses one: the response times its recorded mounting sign. Results in `streams` order.
// threads: 0 = one per hardware thread.
std::vector<UnitAnalysis> analyze_run_units(const std::string& run_dir,
                                            const std::vector<std::string>& streams,
                                            const dsp::BodeOptions& options,
                                            const std::vector<double>& at_hz, BandCoverage coverage,
                                            std::size_t threads = 0);

// {"run": {"run_dir"}, "units": [{"stream", "position", "error" | result_to_json(result) with
// "run": {"time_source", "notes"}}, ...]}: what `sweepbench analyze --run --json` writes for a
// run with several units.
nlohmann::json units_to_json(const std::string& run_dir, const std::vector<UnitAnalysis>& units);

}  // namespace sweepbench::daemon
