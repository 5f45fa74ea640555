#include "daemon/run/run_controller.h"

#include <spdlog/spdlog.h>
#include <time.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <utility>

#include "daemon/record/disk.h"
#include "daemon/record/recorder.h"
#include "daemon/report/report.h"
#include "daemon/results/results_service.h"
#include "daemon/run/step_recording.h"
#include "daemon/session/bench_devices.h"
#include "drivers/config_json.h"
#include "drivers/threads.h"

namespace sweepbench::daemon {

namespace {

namespace fs = std::filesystem;
using drivers::RateSample;
using Clock = std::chrono::steady_clock;

std::string utc_now(const char* format) {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[64];
  std::strftime(buf, sizeof buf, format, &tm);
  return buf;
}

}  // namespace

const char* to_string(RunState state) {
  switch (state) {
    case RunState::idle:
      return "idle";
    case RunState::arming:
      return "arming";
    case RunState::sweeping:
      return "sweeping";
    case RunState::settling:
      return "settling";
    case RunState::analysing:
      return "analysing";
    case RunState::done:
      return "done";
    case RunState::aborted:
      return "aborted";
    case RunState::fault:
      return "fault";
  }
  return "unknown";
}

RunController::RunController(BenchConfig bench, EventSink sink)
    : RunController(std::move(bench), std::move(sink), nullptr) {}

RunController::RunController(BenchConfig bench, EventSink sink,
                             std::unique_ptr<DeviceFactory> factory)
    : bench_(std::move(bench)), sink_(std::move(sink)), factory_(std::move(factory)) {
  // Built here, not by the caller: the factory keeps a reference to bench_.
  if (!factory_) factory_ = std::make_unique<BenchDeviceFactory>(bench_);
  status_ = {{"state", "idle"}, {"run_id", nullptr}};
  results_ = std::make_unique<results::ResultsService>(bench_);
}

RunController::~RunController() {
  abort("daemon shutting down");
  if (thread_.joinable()) thread_.join();
}

std::string RunController::runs_dir() const {
  return (fs::path(bench_.data_dir) / "runs").string();
}

void RunController::self_check() {
  if (!bench_.table) throw std::runtime_error("bench config: no table: the daemon needs one");
  if (!bench_.adc)
    throw std::runtime_error("bench config: no adc: the analysis needs the table's angle feedback");
  {
    // The table first, alone: a daemon that died mid-sweep (kill -9, power) left it moving.
    const auto table = factory_->make_table();
    drivers::throw_if_failed(table->configure());
    drivers::throw_if_failed(table->stop());
    clear_comm_loss(*table, "start-up");
    capabilities_.table_limits = table->effective_limits();
  }
  // Then every other device as a run builds it (a missing chip, line, IIO file or IMU port is
  // a clear error now, not at the first run), streaming briefly.
  BenchSession session(bench_, *factory_, {.table = false, .adc = true, .imu_rate_hz = 0.0});
  session.configure();
  session.activate();
  std::vector<std::vector<RateSample>> got(session.imu_count());
  const SampleSink sink{[&](std::size_t imu, const RateSample* s, std::size_t n) {
                          if (got[imu].size() < 100000) got[imu].insert(got[imu].end(), s, s + n);
                        },
                        {}};
  const auto end = Clock::now() + std::chrono::milliseconds(600);
  while (Clock::now() < end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    session.drain(sink);
  }
  (void)session.teardown(sink);
  check_imu_streams(got);
  if (const double hz = session.adc()->sampling_frequency_hz(); std::isfinite(hz) && hz > 0)
    adc_rate_hz_ = hz;
  prepare_runs_dir();
  spdlog::info(
      "self-check: table limits angle {} deg, rate {} deg/s, accel {} deg/s^2, f_max {} Hz; "
      "IMU {:.1f} Hz; ADC {:.1f} Hz",
      capabilities_.table_limits.max_angle_deg, capabilities_.table_limits.max_rate_dps,
      capabilities_.table_limits.max_accel_dps2, capabilities_.table_limits.f_max_hz,
      capabilities_.imu_rate_hz.value_or(0.0), adc_rate_hz_);
}

void RunController::check_imu_streams(const std::vector<std::vector<RateSample>>& got) {
  // One IMU must stream now. Fixture positions hold the units of the day: an empty one is
  // quiet, and a run of the units present judges their own streams.
  std::vector<std::string> quiet;
  for (std::size_t i = 0; i < got.size(); ++i) {
    const auto& s = got[i];
    if (s.size() < 16) {
      quiet.push_back(bench_.imus[i].stream_name());
      continue;
    }
    const double dt_s =
        static_cast<double>(s.back().t_host_before_ns - s.front().t_host_before_ns) * 1e-9;
    const double n = static_cast<double>(s.back().counter - s.front().counter);
    if (!capabilities_.imu_rate_hz && dt_s > 0 && n > 0) capabilities_.imu_rate_hz = n / dt_s;
  }
  if (!bench_.has_positions() && !quiet.empty())
    throw std::runtime_error("imu: self-check: only " + std::to_string(got[0].size()) +
                             " samples in 0.6 s (is the IMU streaming?)");
  if (quiet.size() == got.size())
    throw std::runtime_error(
        "imus: self-check: no fixture position streams (fewer than 16 "
        "samples in 0.6 s from each): is any unit mounted and powered?");
  for (const auto& q : quiet)
    spdlog::warn(
        "self-check: {} is quiet (no unit mounted there?): a run testing it will fail "
        "its stream alone",
        q);
  for (const auto& imu : bench_.imus)
    if (!imu.position.empty()) capabilities_.positions.push_back(imu.position);
}

void RunController::prepare_runs_dir() {
  std::error_code ec;
  fs::create_directories(runs_dir(), ec);
  if (ec) throw std::runtime_error(runs_dir() + ": cannot create: " + ec.message());
  // Reserves of runs a dead daemon left behind (the files would hold their space forever).
  for (const auto& e : fs::directory_iterator(runs_dir(), ec))
    if (e.path().filename().string().rfind(".reserve-", 0) == 0) fs::remove(e.path(), ec);
}

std::string RunController::start(const nlohmann::json& test_json, const std::string& context,
                                 const RunRequestInfo& info) {
  TestConfig test = parse_test_config(test_json, context);
  const auto problems = check_against_bench(test, capabilities_);
  if (!problems.empty()) {
    std::string m = "test config: " + context + ": does not fit the bench:";
    for (const auto& p : problems) m += " " + p + ";";
    m.pop_back();
    throw std::invalid_argument(m);
  }
  std::unique_lock lock(mutex_);
  if (active_)
    throw std::runtime_error("a run is active: " + status_.value("run_id", std::string()));
  if (const std::string why = disk_refusal(test); !why.empty()) throw std::runtime_error(why);
  const CalendarDate run_date = utc_date(std::time(nullptr));
  if (const std::string why = calibration_refusal(run_date, info); !why.empty())
    throw std::runtime_error(why);
  Traceability trace = make_traceability(bench_, test, run_date, random_uuid_v4());
  trace.operator_identity = info.operator_identity;
  if (info.expired_calibration_override)
    trace.calibration_override = CalibrationOverride{*info.expired_calibration_override,
                                                     expired_calibrations(bench_, run_date)};
  if (thread_.joinable()) thread_.join();
  std::string run_id = utc_now("%Y%m%dT%H%M%SZ") + "-" + test.serial_number;
  for (int k = 2; fs::exists(fs::path(runs_dir()) / run_id); ++k)
    run_id = utc_now("%Y%m%dT%H%M%SZ") + "-" + test.serial_number + "-" + std::to_string(k);
  const std::string run_dir = (fs::path(runs_dir()) / run_id).string();
  active_ = true;
  abort_requested_ = false;
  abort_reason_.clear();
  awaiting_confirm_ = false;
  confirmed_ = false;
  status_ = {{"state", "arming"}, {"run_id", run_id}, {"run_dir", run_dir}};
  run_id_ = run_id;
  if (trace.calibration_override && !trace.calibration_override->expired.empty())
    spdlog::warn("run {}: going ahead with {} expired calibration(s), overridden: {}", run_id,
                 trace.calibration_override->expired.size(),
                 drivers::config_json::escape_bytes(trace.calibration_override->reason));
  thread_ = std::thread(&RunController::drive_run, this, std::move(test), std::move(trace), run_id,
                        run_dir);
  return run_id;
}

std::string RunController::calibration_refusal(const CalendarDate& date,
                                               const RunRequestInfo& info) const {
  if (info.expired_calibration_override) return "";
  std::string why;
  for (const auto& c : expired_calibrations(bench_, date))
    why += (why.empty() ? "" : "; ") + std::string("calibration of ") + c.item + " s/n " +
           c.serial_number + " expired on " + c.due.iso();
  if (why.empty()) return "";
  return why + " (today is " + date.iso() +
         " UTC; a run request with \"override\": {\"expired_calibration\": \"<reason>\"} "
         "goes ahead and records the reason in the report)";
}

bool RunController::abort(const std::string& reason) {
  std::lock_guard lock(mutex_);
  if (!active_) return false;
  if (!abort_requested_) {
    abort_requested_ = true;
    abort_reason_ = reason;
  }
  cv_.notify_all();
  return true;
}

bool RunController::confirm() {
  std::lock_guard lock(mutex_);
  if (!active_ || !awaiting_confirm_) return false;
  confirmed_ = true;
  cv_.notify_all();
  return true;
}

bool RunController::active() const {
  std::lock_guard lock(mutex_);
  return active_;
}

nlohmann::json RunController::status() const {
  std::lock_guard lock(mutex_);
  nlohmann::json s = status_;
  s["active"] = active_;
  s["awaiting_confirm"] = awaiting_confirm_;
  s["disk"] = disk_status();
  return s;
}

std::string RunController::reserve_path(const std::string& run_id) const {
  return (fs::path(runs_dir()) / (".reserve-" + run_id)).string();
}

std::uint64_t RunController::estimated_run_bytes(const TestConfig& test) const {
  const double seconds = test.sweep.total_s() * static_cast<double>(test.steps.size()) +
                         kSettleBudgetS * static_cast<double>(test.steps.size());
  const double bytes_per_s = capabilities_.imu_rate_hz.value_or(kAssumedImuRateHz) *
                                 static_cast<double>(kRateRecordBytes) +
                             adc_rate_hz_ * static_cast<double>(kAngleRecordBytes);
  // Block headers, events, config and report files: a few percent plus a fixed part.
  return static_cast<std::uint64_t>(seconds * bytes_per_s * 1.05) + (1u << 20);
}

std::string RunController::disk_refusal(const TestConfig& test) const {
  const auto space = disk_space(bench_.data_dir);
  if (!space) return "";  // a data_dir that cannot be stat'ed fails at arming, naming itself
  const std::uint64_t need = estimated_run_bytes(test);
  const std::uint64_t margin = bench_.storage.min_free_mb << 20;
  const std::uint64_t reserve = bench_.storage.reserve_mb << 20;
  if (space->free_bytes >= need + margin + reserve) return "";
  auto mb = [](std::uint64_t b) {
    char text[32];
    std::snprintf(text, sizeof text, "%.1f MB", static_cast<double>(b) / (1 << 20));
    return std::string(text);
  };
  return "not enough free space on data_dir " + bench_.data_dir + ": " + mb(space->free_bytes) +
         " free (" + std::to_string(space->free_bytes) + " bytes), the run needs " +
         mb(need + margin + reserve) + " (recording about " + mb(need) + " + storage.min_free_mb " +
         mb(margin) + " + storage.reserve_mb " + mb(reserve) + ")";
}

nlohmann::json RunController::disk_status() const {
  const auto space = disk_space(bench_.data_dir);
  if (!space) return {{"data_dir", bench_.data_dir}, {"free_bytes", nullptr}, {"low", true}};
  const std::uint64_t low = (bench_.storage.min_free_mb + bench_.storage.reserve_mb) << 20;
  return {{"data_dir", bench_.data_dir},
          {"free_bytes", space->free_bytes},
          {"total_bytes", space->total_bytes},
          {"low", space->free_bytes < low}};
}

void RunController::wait_idle() {
  std::unique_lock lock(mutex_);
  cv_.wait(lock, [&] { return !active_; });
}

void RunController::drive_run(TestConfig test, Traceability trace, std::string run_id,
                              std::string run_dir) {
  try {
    const std::string thread_warning = drivers::apply_thread_spec(drivers::ThreadId::recorder);
    RunMachine machine({bench_, *factory_, capabilities_, std::move(test), run_id, run_dir,
                        reserve_path(run_id), utc_now("%Y-%m-%dT%H:%M:%SZ"), std::move(trace)},
                       *this);
    if (!thread_warning.empty()) spdlog::warn("run {}: {}", run_id, thread_warning);
    while (!machine.done()) machine.step();
    finished(run_id, run_dir, machine.end());
  } catch (const std::exception& e) {
    last_resort(run_id, run_dir, e.what());
  } catch (...) {
    last_resort(run_id, run_dir, "unknown exception");
  }
}

void RunController::finished(const std::string& run_id, const std::string& run_dir,
                             const RunEnd& end) {
  // report.json is written: the run into the results index (and the fleet outbox) before
  // clients hear it finished, so `sweepbench history` after `run --wait` shows it. Never throws.
  if (results_) results_->run_ended(run_dir, runs_dir());
  {
    std::lock_guard lock(mutex_);
    status_ = {{"state", "idle"},
               {"run_id", nullptr},
               {"last_run",
                {{"run_id", run_id},
                 {"state", to_string(end.state)},
                 {"reason", end.reason},
                 {"verdict", end.verdict},
                 {"run_dir", run_dir}}}};
    active_ = false;
    awaiting_confirm_ = false;
  }
  cv_.notify_all();
  emit({{"event", "finished"},
        {"run_id", run_id},
        {"state", to_string(end.state)},
        {"reason", end.reason},
        {"verdict", end.verdict},
        {"run_dir", run_dir},
        {"summary", end.summary}});
}

void RunController::last_resort(const std::string& run_id, const std::string& run_dir,
                                const std::string& what) {
  {
    std::lock_guard lock(mutex_);
    if (!active_) {
      // The run had ended (its report written, the controller idle) when this escaped: the
      // table may belong to the next run by now, so leave it alone.
      spdlog::error("run {}: after the run ended: {}", run_id, what);
      return;
    }
  }
  const std::string reason = "internal error: " + what;
  spdlog::critical("run {}: {}; stopping the table", run_id, reason);
  // The step's devices stopped the table as they unwound; say it again on a link of our own in
  // case the escape came from where nothing had.
  try {
    const auto table = factory_->make_table();
    if (table && table->configure().ok) (void)table->stop();
  } catch (...) {
  }
  std::error_code ec;
  fs::remove(reserve_path(run_id), ec);
  try {
    if (fs::is_directory(run_dir)) {
      std::ofstream(fs::path(run_dir) / "events.jsonl", std::ios::app)
          << nlohmann::json({{"t_ns", 0}, {"event", "state"}, {"to", "fault"}, {"reason", reason}})
                 .dump()
          << "\n";
      if (!fs::exists(fs::path(run_dir) / "report.json"))
        write_short_report(run_dir, run_id, "fault", reason);
    }
  } catch (const std::exception& e) {
    spdlog::error("run {}: {}", run_id, e.what());
  }
  try {
    finished(run_id, run_dir, RunEnd{RunState::fault, reason});
  } catch (...) {
  }
}

// ---- Operator recovery: the table's state before a run, and reset -------------------------

namespace {

nlohmann::json table_state_json(const drivers::TableSnapshot& s) {
  const auto fault = drivers::table_fault_from_register(s.fault_code);
  return {{"state", s.state ? drivers::to_string(*s.state) : "unknown"},
          {"state_code", s.state_raw},
          {"fault_code", s.fault_code},
          {"fault", fault ? drivers::to_string(*fault) : "unknown"}};
}

// "fault servo_fault (fault_code 7)", "e-stopped (fault_code 6 estop)".
std::string table_state_text(const drivers::TableSnapshot& s) {
  const auto fault = drivers::table_fault_from_register(s.fault_code);
  const std::string code = "fault_code " + std::to_string(s.fault_code) + " " +
                           (fault ? drivers::to_string(*fault) : "unknown");
  if (!s.state) return "in an unknown state " + std::to_string(s.state_raw) + " (" + code + ")";
  if (*s.state == drivers::TableState::estopped) return "e-stopped (" + code + ")";
  return std::string(drivers::to_string(*s.state)) + " (" + code + ")";
}

bool needs_operator(const drivers::TableSnapshot& s) {
  if (s.state == drivers::TableState::estopped) return true;
  return s.state == drivers::TableState::fault &&
         drivers::table_fault_from_register(s.fault_code) != drivers::TableFault::comm_loss;
}

}  // namespace

std::string RunController::table_refusal() {
  if (active()) return "";  // start() refuses naming the active run
  std::unique_ptr<drivers::TableDevice> table;
  try {
    table = factory_->make_table();
  } catch (const std::exception&) {
    return "";
  }
  if (!table || !table->configure().ok) return "";
  drivers::TableSnapshot s;
  if (table->read_status(s) != drivers::IoStatus::ok || !needs_operator(s)) return "";
  const bool estopped = s.state == drivers::TableState::estopped;
  return "the table is " + table_state_text(s) + ": no run until it is cleared (" +
         (estopped ? "release the e-stop, then `sweepbench reset`"
                   : "fix the cause, then `sweepbench reset`") +
         ")";
}

nlohmann::json RunController::reset_table(const std::string& who) {
  {
    std::lock_guard lock(mutex_);
    if (active_)
      throw std::runtime_error("refused: run " + status_.value("run_id", std::string()) +
                               " is active (sweepbench abort ends it; its end stops the table)");
  }
  const auto table = factory_->make_table();
  if (!table) throw std::runtime_error("the bench has no table");
  drivers::throw_if_failed(table->configure());
  drivers::TableSnapshot before;
  if (table->read_status(before) != drivers::IoStatus::ok)
    throw std::runtime_error("cannot read the table's state: " + before.last_error);
  nlohmann::json reply = {{"before", table_state_json(before)}, {"reset_sent", false}};
  if (before.state == drivers::TableState::running)
    throw std::runtime_error(
        "the table is running (no run of this daemon drives it): nothing "
        "to reset");
  if (before.state != drivers::TableState::fault && before.state != drivers::TableState::estopped) {
    spdlog::info("reset by {}: the table is {}: nothing to reset", who, table_state_text(before));
    reply["after"] = reply["before"];
    return reply;
  }
  drivers::throw_if_failed(table->reset_fault());
  reply["reset_sent"] = true;
  drivers::TableSnapshot after = before;
  const auto deadline = Clock::now() + std::chrono::seconds(1);
  do {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (table->read_status(after) != drivers::IoStatus::ok)
      throw std::runtime_error("reset_fault sent, but the table's state cannot be read: " +
                               after.last_error);
  } while (
      (after.state == drivers::TableState::fault || after.state == drivers::TableState::estopped) &&
      Clock::now() < deadline);
  reply["after"] = table_state_json(after);
  if (after.state == drivers::TableState::fault || after.state == drivers::TableState::estopped) {
    spdlog::warn("reset by {}: the table was {}; reset_fault sent, but it is still {}", who,
                 table_state_text(before), table_state_text(after));
    throw std::runtime_error("reset_fault sent, but the table is still " + table_state_text(after) +
                             (after.state == drivers::TableState::estopped
                                  ? " (is the e-stop released?)"
                                  : " (the fault's cause may persist)"));
  }
  spdlog::warn("reset by {}: the table was {}; reset_fault sent, now {}", who,
               table_state_text(before), table_state_text(after));
  return reply;
}

// ---- RunHost -------------------------------------------------------------------------------

std::optional<std::string> RunController::abort_requested() {
  std::lock_guard lock(mutex_);
  if (!abort_requested_) return std::nullopt;
  return abort_reason_;
}

void RunController::set_awaiting_confirm(bool awaiting) {
  std::lock_guard lock(mutex_);
  awaiting_confirm_ = awaiting;
  if (awaiting) confirmed_ = false;
}

bool RunController::wait_confirmed(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return confirmed_ || abort_requested_; });
  return std::exchange(confirmed_, false);
}

void RunController::set_status(const nlohmann::json& fields) {
  std::lock_guard lock(mutex_);
  for (auto it = fields.begin(); it != fields.end(); ++it) status_[it.key()] = it.value();
}

void RunController::emit(nlohmann::json event) {
  if (!event.contains("run_id")) event["run_id"] = run_id_;
  if (sink_) sink_(event);
}

}  // namespace sweepbench::daemon
