// The run state machine of sweepbenchd (DESIGN.md "Data flow of one test run"):
//
//   idle -> arming -> sweeping -> settling -> analysing -> done
//                \-------\----------\-----------\-----> aborted (operator abort, SIGTERM)
//                 \-------\----------\-----------\----> fault   (device error, e-stop,
//                                                       lost heartbeat, lost IMU stream)
// then back to idle for the next run. A multi-step test (axis steps) goes arming -> sweeping ->
// settling once per step; between steps it waits in arming for confirm() unless the test says
// the fixture needs none.
//
// One thread (the "recorder" entry of the thread table) owns the drivers of a run: it creates,
// configures, activates and deactivates them, drains their rings into the Recorder and into a
// live BodeAnalyzer, and commands the table. Every transition is logged (spdlog) and appended
// to the run's events.jsonl. The table is stopped on every path out of sweeping.
//
// Run directory (one step): <data_dir>/runs/<run_id>/ as daemon/recorder.h writes it, plus
// test.json, report.json, bode.csv, report.html. With several steps each step records into
// <run>/step<k>-<axis>/ (each re-analysable with `sweepbench analyze --run`), and the run's
// report files sit in <run>/.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>

#include "daemon/bench_config.h"
#include "daemon/test_config.h"

namespace sweepbench::daemon {

enum class RunState { idle, arming, sweeping, settling, analysing, done, aborted, fault };
const char* to_string(RunState state);

class RunController {
 public:
  // Receives every transition, progress tick (about 5 per second), live Bode points and the
  // final summary, as JSON objects with "event" and "run_id". Called from the run thread.
  using EventSink = std::function<void(const nlohmann::json&)>;

  RunController(BenchConfig bench, EventSink sink);
  // Aborts a run in progress and joins its thread (the table is stopped).
  ~RunController();
  RunController(const RunController&) = delete;
  RunController& operator=(const RunController&) = delete;

  // Bench self-check (before READY): connects to the table once to read its limits, and
  // streams the IMU briefly to measure its output rate. Throws std::runtime_error naming the
  // device. The results bound every test (check_against_bench).
  void self_check();
  const BenchCapabilities& capabilities() const { return capabilities_; }

  // Validates the test (parse + bench check) and starts it on the run thread. Returns the
  // run id. Throws std::invalid_argument (the config's problems, every one with its JSON path)
  // or std::runtime_error ("a run is active: <id>") without touching the table.
  std::string start(const nlohmann::json& test_json, const std::string& context);
  // Requests an abort of the active run; false when none is active.
  bool abort(const std::string& reason);
  // Releases a run waiting for the operator between steps; false when none is waiting.
  bool confirm();
  bool active() const;
  // {"state", "run_id", "elapsed_s", "total_s", "current_freq_hz", "imu_samples", ...}.
  nlohmann::json status() const;
  // Blocks until no run is active.
  void wait_idle();

  std::string runs_dir() const;

  // Recording rates when the bench does not tell (bytes of a run, for the disk check).
  static constexpr double kAssumedImuRateHz = 2000.0;
  static constexpr double kAssumedAdcRateHz = 10000.0;
  // Per step, the streams recorded beyond the sweep (settle, stream start-up): at most 5 s.
  static constexpr double kSettleBudgetS = 5.0;
  // The bytes a run records (its streams at the bench's rates, with headroom).
  std::uint64_t estimated_run_bytes(const TestConfig& test) const;

 private:
  // Why the data disk cannot take this run ("" when it can): free space below the estimated
  // recording + storage.min_free_mb + storage.reserve_mb, with the numbers.
  std::string disk_refusal(const TestConfig& test) const;
  // {"data_dir", "free_bytes", "total_bytes", "low"} for status.
  nlohmann::json disk_status() const;
  // <runs>/.reserve-<run_id>: the run's SpaceReserve (daemon/disk.h).
  std::string reserve_path(const std::string& run_id) const;
  // The run thread: run_body() inside a last-resort handler. Whatever escapes the body (an
  // exception from a report writer, an event sink, anything) ends the run as a fault with the
  // table stopped first, the reason recorded, and the controller idle for the next run.
  void run_thread(TestConfig test, std::string run_id, std::string run_dir);
  void run_body(const TestConfig& test, const std::string& run_id, const std::string& run_dir);
  void last_resort(const std::string& run_id, const std::string& run_dir, const std::string& what);

  BenchConfig bench_;
  EventSink sink_;
  BenchCapabilities capabilities_;
  double adc_rate_hz_ = kAssumedAdcRateHz;

  mutable std::mutex mutex_;
  std::condition_variable cv_;
  nlohmann::json status_;
  bool active_ = false;
  bool abort_requested_ = false;
  std::string abort_reason_;
  bool awaiting_confirm_ = false;
  bool confirmed_ = false;
  std::thread thread_;
};

}  // namespace sweepbench::daemon
