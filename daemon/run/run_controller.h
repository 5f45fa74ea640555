// sweepbenchd's runs: the API the control socket calls (start, abort, confirm, status), the
// bench self-check, and the run thread (the "recorder" entry of the thread table) that drives
// one RunMachine (daemon/run/run_machine.h: the states, their steps, every abort path) from
// arming to its end, then back to idle for the next run. The table is stopped on every path
// out of sweeping; whatever escapes the machine ends the run as a fault with the table stopped
// on a link of its own (last_resort).
//
// Run directory (one step): <data_dir>/runs/<run_id>/ as daemon/record/recorder.h writes it,
// plus test.json, report.json, bode.csv, report.html. With several steps each step records into
// <run>/step<k>-<axis>/ (each re-analysable with `sweepbench analyze --run`), and the run's
// report files sit in <run>/.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>

#include "daemon/config/bench_config.h"
#include "daemon/config/test_config.h"
#include "daemon/report/traceability.h"
#include "daemon/run/run_machine.h"
#include "daemon/run/run_state.h"
#include "daemon/session/bench_session.h"

namespace sweepbench::daemon {

namespace results {
class ResultsService;  // daemon/results/results_service.h
}

// What a run request says beyond its test: who runs it, and whether it goes ahead with a
// calibration past due (the reason). From the control socket (daemon/service/control_request.h).
struct RunRequestInfo {
  OperatorIdentity operator_identity;
  std::optional<std::string> expired_calibration_override;
};

class RunController final : private RunHost {
 public:
  // Receives every transition, progress tick (about 5 per second), live Bode points and the
  // final summary, as JSON objects with "event" and "run_id". Called from the run thread.
  using EventSink = std::function<void(const nlohmann::json&)>;

  // The bench's real drivers (session/bench_devices.h).
  RunController(BenchConfig bench, EventSink sink);
  // The devices from `factory` (tests: in-process twins, tests/support/device_twins.h).
  RunController(BenchConfig bench, EventSink sink, std::unique_ptr<DeviceFactory> factory);
  // Aborts a run in progress and joins its thread (the table is stopped).
  ~RunController();
  RunController(const RunController&) = delete;
  RunController& operator=(const RunController&) = delete;

  // Bench self-check (before READY): connects to the table once, stops it (a daemon that died
  // mid-sweep left it moving) and reads its limits; then configures every other device and
  // streams briefly to measure the IMU's output rate. Throws std::runtime_error naming the
  // device. The results bound every test (check_against_bench).
  void self_check();
  const BenchCapabilities& capabilities() const { return capabilities_; }

  // Validates the test (parse + bench check) and starts it on the run thread. Returns the
  // run id. Throws std::invalid_argument (the config's problems, every one with its JSON path)
  // or std::runtime_error ("a run is active: <id>", the disk, a calibration past due on the
  // run's UTC date without info.expired_calibration_override) without creating the run
  // directory or touching the table.
  std::string start(const nlohmann::json& test_json, const std::string& context,
                    const RunRequestInfo& info);
  std::string start(const nlohmann::json& test_json, const std::string& context) {
    return start(test_json, context, RunRequestInfo{});
  }
  // Requests an abort of the active run; false when none is active.
  bool abort(const std::string& reason);
  // Releases a run waiting for the operator between steps; false when none is waiting.
  bool confirm();
  // Operator recovery (docs/daemon.md "Operator recovery"), both on a table link of their own
  // and only while no run is active:
  // Why a run must not start now because of the table's state ("" when it may): the table in
  // fault (other than comm_loss, which arming clears) or e-stopped, named with its fault code
  // and what clears it. A table that cannot be reached gives "" (arming names the problem).
  std::string table_refusal();
  // `sweepbench reset`: sends reset_fault to a table in fault or e-stopped and waits (up to
  // 1 s) for it to leave that state; logged with `who`. Returns {"before": {...}, "after":
  // {...}, "reset_sent": bool} (each {"state", "fault_code", "fault"}). Throws
  // std::runtime_error while a run is active, when the table cannot be reached, when it is
  // running, or when it is still faulted or e-stopped after the reset (naming the state).
  nlohmann::json reset_table(const std::string& who);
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
  // Why the bench's calibrations forbid a run on `date` ("" when they do not): every record past
  // due, "calibration of <item> s/n <serial> expired on <due>", unless overridden.
  std::string calibration_refusal(const CalendarDate& date, const RunRequestInfo& info) const;
  // {"data_dir", "free_bytes", "total_bytes", "low"} for status.
  nlohmann::json disk_status() const;
  // Creates <data_dir>/runs/ and removes the space reserves a dead daemon left there.
  void check_imu_streams(const std::vector<std::vector<drivers::RateSample>>& got);
  void prepare_runs_dir();
  // <runs>/.reserve-<run_id>: the run's SpaceReserve (daemon/record/disk.h).
  std::string reserve_path(const std::string& run_id) const;
  // The run thread: the machine stepped to its end inside a last-resort handler. Whatever
  // escapes (an exception from a report writer, an event sink, anything) ends the run as a
  // fault with the table stopped first, the reason recorded, and the controller idle.
  void drive_run(TestConfig test, Traceability trace, std::string run_id, std::string run_dir);
  void last_resort(const std::string& run_id, const std::string& run_dir, const std::string& what);
  // The run is over: status idle with its last_run, subscribers told.
  void finished(const std::string& run_id, const std::string& run_dir, const RunEnd& end);

  // RunHost (the machine's side of the controller).
  std::optional<std::string> abort_requested() override;
  void set_awaiting_confirm(bool awaiting) override;
  bool wait_confirmed(std::chrono::milliseconds timeout) override;
  void set_status(const nlohmann::json& fields) override;
  void emit(nlohmann::json event) override;

  BenchConfig bench_;
  EventSink sink_;
  std::unique_ptr<DeviceFactory> factory_;
  std::string run_id_;  // of the active run (for emit)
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
  // The results index and the fleet outbox: told in finished() (docs/results.md).
  std::unique_ptr<results::ResultsService> results_;
};

}  // namespace sweepbench::daemon
