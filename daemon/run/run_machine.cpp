#include "daemon/run/run_machine.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>
#include <stdexcept>
#include <thread>

#include "daemon/run/step_analysis.h"
#include "daemon/session/bench_devices.h"
#include "drivers/monotonic_clock.h"

namespace sweepbench::daemon {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// "fault_code 8 (comm_loss)": a table fault register in words.
std::string fault_text(std::uint16_t code) {
  const auto f = drivers::table_fault_from_register(code);
  return "fault_code " + std::to_string(code) +
         (f ? std::string(" (") + drivers::to_string(*f) + ")" : "");
}

// Samples lost on the way, whatever the device calls them (every IMU's and the ADC's).
std::uint64_t drops(const nlohmann::json& counters) {
  std::uint64_t n = 0;
  for (const auto& [device, c] : counters.items()) {
    if (device != "adc" && device.rfind("imu", 0) != 0) continue;
    for (const char* name : {"lost_samples", "overruns"}) n += c.value(name, std::uint64_t{0});
  }
  return n;
}

// A unit's share of the session's counters: its own IMU's as "imu", and the shared devices'.
nlohmann::json unit_counters(const nlohmann::json& counters, const std::string& stream) {
  nlohmann::json out = nlohmann::json::object();
  for (const auto& [device, c] : counters.items()) {
    if (device == stream)
      out["imu"] = c;
    else if (device.rfind("imu", 0) != 0)
      out[device] = c;
  }
  return out;
}

nlohmann::json point_json(const LivePoint& p) {
  return {{"f_hz", p.f_hz},
          {"mag_db", p.mag_db},
          {"phase_deg", p.phase_deg},
          {"snr_db", p.snr_db},
          {"valid", p.valid}};
}

nlohmann::json sweep_json(const SweepPlan& sw) {
  return {
      {"kind", sw.law == drivers::SweepModeCode::linear ? "linear" : "log"},
      {"f_start_hz", sw.f_start_hz},
      {"f_end_hz", sw.f_end_hz},
      {"duration_s", sw.duration_s},
      {"amplitude", sw.amplitude},
      {"amplitude_unit", sw.amplitude_unit == drivers::AmplitudeUnitCode::deg ? "deg" : "deg/s"},
      {"preroll_s", sw.preroll_s},
      {"postroll_s", sw.postroll_s},
      {"commanded", true}};
}

}  // namespace

RunMachine::RunMachine(RunSetup setup, RunHost& host)
    : setup_(std::move(setup)),
      host_(host),
      multi_(setup_.test.steps.size() > 1),
      hash_(config_hash(setup_.test.source)),
      wall0_(Clock::now()),
      table_io_(setup_.run_id),
      // Space for the report files, held from now until they are written (daemon/record/disk.h).
      reserve_(setup_.reserve_path, setup_.bench.storage.reserve_mb << 20),
      units_(make_unit_runs(setup_.test, setup_.run_dir, setup_.traceability.run_uuid)),
      run_bench_(bench_for_units(setup_.bench, units_)),
      run_factory_(setup_.factory, setup_.bench, units_) {
  const auto& test = setup_.test;
  spdlog::info("run {}: {} ({} {}), {} step(s), config {}", setup_.run_id, test.name,
               test.part_number, test.serial_number, test.steps.size(), hash_);
  record_state(RunState::idle, RunState::arming, "");
  nlohmann::json serials = nlohmann::json::array();
  for (const auto& u : units_) serials.push_back(u.spec.serial_number);
  host_.set_status({{"total_s", test.sweep.total_s() * static_cast<double>(test.steps.size())},
                    {"steps", test.steps.size()},
                    {"serial_number", test.serial_number},
                    {"units", serials}});
  phase_start_ = Clock::now();
}

RunMachine::~RunMachine() = default;

bool RunMachine::done() const {
  return phase_ == Phase::done || phase_ == Phase::aborted || phase_ == Phase::fault;
}

RunEnd RunMachine::end() const {
  RunEnd e = end_.value_or(RunEnd{});
  e.verdict = reports_json_.run.value("verdict", "error");
  e.summary = reports_json_.run.value("summary", nlohmann::json::object());
  return e;
}

void RunMachine::step() {
  Phase next = phase_;
  try {
    switch (phase_) {
      case Phase::confirm:
        next = step_confirm();
        break;
      case Phase::arm:
        next = step_arm();
        break;
      case Phase::stream_start:
        next = step_stream_start();
        break;
      case Phase::rest:
        next = step_rest();
        break;
      case Phase::sweep:
        next = step_sweep();
        break;
      case Phase::settle:
        next = step_settle();
        break;
      case Phase::analyse:
        next = step_analyse();
        break;
      case Phase::report:
        next = step_report();
        break;
      case Phase::done:
      case Phase::aborted:
      case Phase::fault:
        return;
    }
  } catch (const DiskWriteError& e) {
    // The run directory could not be written (at arming, or between steps).
    end_as(RunState::fault, e.disk_full() ? no_space_reason(setup_.bench.data_dir) : e.what());
    next = live_phase() ? Phase::settle : Phase::report;
  } catch (const std::exception& e) {
    // A device, the recorder: in the live phases the table is stopped in settle; before them
    // nothing moved.
    if (const auto why = host_.abort_requested())
      end_as(RunState::aborted, *why);
    else
      end_as(RunState::fault, e.what());
    next = live_phase() ? Phase::settle : Phase::report;
  }
  if (next != phase_) go(next);
}

void RunMachine::go(Phase to) {
  if (!allowed(phase_, to))
    throw std::logic_error(std::string("run state machine: no transition ") + to_string(phase_) +
                           " -> " + to_string(to));
  spdlog::debug("run {}: phase {} -> {}", setup_.run_id, to_string(phase_), to_string(to));
  phase_ = to;
  phase_start_ = Clock::now();
  const auto pub = public_state(to);
  if (!pub || *pub == public_) return;
  std::string why;
  if (to == Phase::confirm)
    why = "next step";
  else if (end_ && (*pub == RunState::settling || done()))
    why = end_->reason;
  record_state(public_, *pub, why);
  public_ = *pub;
}

void RunMachine::record_state(RunState from, RunState to, const std::string& why) {
  spdlog::info("run {}: {} -> {}{}{}", setup_.run_id, to_string(from), to_string(to),
               why.empty() ? "" : ": ", why);
  nlohmann::json fields = {
      {"from", to_string(from)}, {"to", to_string(to)}, {"step", step_index_}, {"reason", why}};
  if (recorder_)
    recorder_->event("state", fields);
  else
    pending_events_.push_back(fields);
  host_.set_status({{"state", to_string(to)}, {"step", step_index_}, {"reason", why}});
  nlohmann::json e = fields;
  e["event"] = "state";
  host_.emit(std::move(e));
}

void RunMachine::end_as(RunState state, std::string reason) {
  if (!end_) end_ = RunEnd{state, std::move(reason)};
}

std::string RunMachine::step_dir() const {
  if (!multi_) return setup_.run_dir;
  const auto& step = setup_.test.steps[step_index_];
  return (fs::path(setup_.run_dir) /
          ("step" + std::to_string(step_index_ + 1) + "-" + axis_name(step.axis)))
      .string();
}

// ---- confirm: between steps, the operator remounts the unit ------------------------------

Phase RunMachine::step_confirm() {
  if (const auto why = host_.abort_requested()) {
    end_as(RunState::aborted, *why);
    return Phase::report;
  }
  if (step_index_ == 0 || !setup_.test.confirm_between_steps) return Phase::arm;
  const auto& step = setup_.test.steps[step_index_];
  if (!confirm_announced_) {
    confirm_announced_ = true;
    host_.set_awaiting_confirm(true);
    host_.emit({{"event", "awaiting_confirm"},
                {"step", step_index_},
                {"axis", axis_name(step.axis)},
                {"sign", step.sign}});
    spdlog::info("run {}: waiting for confirmation: mount axis {} sign {:+d}", setup_.run_id,
                 axis_name(step.axis), step.sign);
  }
  if (!host_.wait_confirmed(std::chrono::milliseconds(50))) return Phase::confirm;
  host_.set_awaiting_confirm(false);
  confirm_announced_ = false;
  return Phase::arm;
}

// ---- arm: everything configured and checked before anything moves ------------------------

Phase RunMachine::step_arm() {
  if (multi_ && step_index_ == 0) fs::create_directories(setup_.run_dir);
  for (UnitRun& u : units_) {
    u.current = StepReport{};
    u.current.step = setup_.test.steps[step_index_];
    u.current.dir = step_dir();
    u.current.stream = u.stream;
  }
  swept_ = true;
  activated_ = stop_sent_ = seen_running_ = false;
  recording_ = std::make_unique<StepRecording>(run_bench_, run_factory_,
                                               setup_.capabilities.imu_rate_hz.value_or(0.0),
                                               table_io_, setup_.run_id);
  recording_->configure();
  BenchCapabilities caps = setup_.capabilities;
  caps.table_limits = recording_->table().effective_limits();
  const auto problems = check_against_bench(setup_.test, caps);
  if (!problems.empty())
    throw std::invalid_argument("test config: the table's limits changed: " + problems.front());
  open_recorder();
  recording_->attach(*recorder_, bode_options(setup_.test.analysis),
                     setup_.test.steps[step_index_]);
  return Phase::stream_start;
}

void RunMachine::open_recorder() {
  const auto& step = setup_.test.steps[step_index_];
  auto& session = recording_->session();
  std::vector<Recorder::StreamInfo> streams;
  for (const ImuConfig& imu : run_bench_.imus)
    streams.push_back(
        {imu.stream_name(), RecordKind::rate,
         imu_stream_description(run_bench_, imu, step.axis, step.sign, session.strobed())});
  streams.push_back(
      {"adc", RecordKind::angle, adc_stream_description(setup_.bench, *session.adc())});
  const nlohmann::json capture = {{"seconds", setup_.test.sweep.total_s()},
                                  {"started_monotonic_ns", drivers::monotonic_ns()},
                                  {"sweep", sweep_json(setup_.test.sweep)}};
  // The previous step's recorder stays open only until this one starts.
  table_io_.detach();
  recorder_.reset();
  recorder_ = std::make_unique<Recorder>(
      step_dir(),
      nlohmann::json{
          {"bench", to_json(setup_.bench)},
          {"capture", capture},
          {"test", setup_.test.source},
          {"run_id", setup_.run_id},
          {"run_uuid", setup_.traceability.run_uuid},
          {"step", {{"index", step_index_}, {"axis", axis_name(step.axis)}, {"sign", step.sign}}},
          {"config_hash", hash_},
          {"software_version", SWEEPBENCH_VERSION},
          // For a short report should the run never write its own (report.h).
          {"traceability", traceability_json(setup_.traceability)}},
      streams);
  for (auto& e : pending_events_) recorder_->event("state", e);
  pending_events_.clear();
  table_io_.attach(recorder_.get());
  if (step_index_ == 0)
    write_file_atomically((fs::path(setup_.run_dir) / "test.json").string(),
                          setup_.test.source.dump() + "\n");
}

// ---- stream_start: activate, settle the streams, start the sweep -------------------------

Phase RunMachine::step_stream_start() {
  auto& session = recording_->session();
  if (!activated_) {
    activated_ = true;
    session.activate();
    return Phase::stream_start;
  }
  if (interrupted()) return Phase::settle;
  if (!session.settle_window()) return Phase::stream_start;
  if (session.settle_timed_out())
    spdlog::warn("run {}: the streams did not settle to their rates within 3 s", setup_.run_id);
  recorder_->event("streams_live", {{"imu_discarded", session.imu_discarded()},
                                    {"adc_discarded", session.adc_discarded()}});
  if (setup_.test.sweep.rest_s > 0.0) {
    recording_->start_rest();
    recorder_->event("rest_started", {{"rest_s", setup_.test.sweep.rest_s}});
    return Phase::rest;
  }
  return start_sweep();
}

// ---- rest: the unit still, before its sweep -----------------------------------------------

Phase RunMachine::step_rest() {
  std::this_thread::sleep_for(kSweepTick);
  recording_->drain();
  recording_->watch_disk();
  if (interrupted()) return Phase::settle;
  if (std::chrono::duration<double>(Clock::now() - phase_start_).count() < setup_.test.sweep.rest_s)
    return Phase::rest;
  if (!judge_rest()) {
    spdlog::warn("run {}: step {}: every unit failed at rest: the sweep is skipped", setup_.run_id,
                 step_index_);
    swept_ = false;
    recorder_->event(
        "sweep_skipped",
        {{"reason", units_.size() == 1 ? "the unit failed at rest" : "every unit failed at rest"}});
    return Phase::settle;
  }
  return start_sweep();
}

bool RunMachine::judge_rest() {
  const bool several = units_.size() > 1;
  bool any_sweeps = false;
  for (std::size_t k = 0; k < units_.size(); ++k) {
    UnitRun& u = units_[k];
    if (!u.fault.empty()) continue;
    nlohmann::json rest = analyse_rest_window(u.test, recording_->take_rest(k), u.current);
    if (several) rest["position"] = u.spec.position;
    recorder_->event("rest", rest);
    nlohmann::json event = rest;
    event["event"] = "rest";
    event["step"] = step_index_;
    host_.emit(std::move(event));
    const auto& failed = rest["failed"];
    if (!failed.empty() && !setup_.test.sweep.sweep_after_rest_failure) {
      spdlog::warn("run {}: step {}: unit {} failed at rest ({}): it is not swept", setup_.run_id,
                   step_index_, u.spec.serial_number, failed.front().get<std::string>());
      u.current.swept = false;
    } else {
      any_sweeps = true;
    }
  }
  return any_sweeps;
}

Phase RunMachine::start_sweep() {
  drivers::throw_if_failed(recording_->table().start_sweep(setup_.test.sweep.command()));
  recorder_->event("sweep_started", sweep_json(setup_.test.sweep));
  next_progress_ = Clock::now();
  return Phase::sweep;
}

// ---- sweep ---------------------------------------------------------------------------------

Phase RunMachine::step_sweep() {
  std::this_thread::sleep_for(kSweepTick);
  recording_->drain();
  recording_->watch_disk();
  if (interrupted() || sweep_finished_or_failed()) return Phase::settle;
  if (Clock::now() >= next_progress_) {
    next_progress_ += kProgressPeriod;
    publish_live();
    publish_progress(recording_->table().snapshot());
  }
  return Phase::sweep;
}

bool RunMachine::interrupted() {
  auto stop_for = [&](RunState state, const std::string& why) {
    recording_->stop_table(why);
    end_as(state, why);
    return true;
  };
  if (!recording_->disk_problem().empty())
    return stop_for(RunState::fault, recording_->disk_problem());
  if (const auto why = host_.abort_requested()) return stop_for(RunState::aborted, *why);
  if (const auto* estop = recording_->session().estop(); estop && estop->trips() > 0) {
    // The guard has already sent the table's e-stop from the GPIO thread.
    recorder_->event("estop", {{"edge_to_callback_ns", estop->last_delivery_ns()},
                               {"edge_to_table_ack_ns", estop->last_ack_ns()},
                               {"failures", estop->failures()},
                               {"error", estop->last_error()}});
    recording_->stop_table("e-stop");
    end_as(RunState::aborted, "e-stop pressed");
    return true;
  }
  mark_lost_units();
  if (const std::string f = recording_->fault(); !f.empty()) return stop_for(RunState::fault, f);
  return false;
}

void RunMachine::mark_lost_units() {
  if (units_.size() < 2) return;  // one unit: its lost stream is the run's fault
  const auto lost = recording_->lost_streams();
  for (std::size_t k = 0; k < units_.size() && k < lost.size(); ++k) {
    UnitRun& u = units_[k];
    if (lost[k].empty() || !u.fault.empty()) continue;
    u.fault = "IMU stream lost: " + lost[k];
    spdlog::warn("run {}: unit {} at {}: {}; the sweep goes on for the others", setup_.run_id,
                 u.spec.serial_number, u.spec.position, u.fault);
    const nlohmann::json fields = {{"step", step_index_},
                                   {"position", u.spec.position},
                                   {"serial_number", u.spec.serial_number},
                                   {"reason", u.fault}};
    recorder_->event("unit_fault", fields);
    nlohmann::json e = fields;
    e["event"] = "unit_fault";
    host_.emit(std::move(e));
  }
}

bool RunMachine::sweep_finished_or_failed() {
  const drivers::TableSnapshot snap = recording_->table().snapshot();
  if (snap.state == drivers::TableState::running) seen_running_ = true;
  if (snap.state == drivers::TableState::fault || snap.state == drivers::TableState::estopped) {
    const std::string f = std::string("table ") + drivers::to_string(*snap.state) + " (" +
                          fault_text(snap.fault_code) + ")";
    recording_->stop_table(f);
    end_as(RunState::fault, f);
    return true;
  }
  if (seen_running_ &&
      (snap.state == drivers::TableState::done || snap.state == drivers::TableState::idle))
    return true;
  const double timeout_s = setup_.test.sweep.total_s() + 5.0;  // the table says done long before
  if (std::chrono::duration<double>(Clock::now() - phase_start_).count() > timeout_s) {
    (void)recording_->table().stop();
    end_as(RunState::fault,
           "table did not finish the sweep within " + std::to_string(timeout_s) + " s");
    return true;
  }
  return false;
}

void RunMachine::publish_progress(const drivers::TableSnapshot& snap) {
  const double sweep_s = setup_.test.sweep.total_s();
  const double elapsed_s = std::chrono::duration<double>(Clock::now() - phase_start_).count();
  auto& session = recording_->session();
  const auto bw = recording_->live().bandwidth_hz();
  const nlohmann::json progress = {
      {"step", step_index_},
      {"elapsed_s", static_cast<double>(step_index_) * sweep_s + elapsed_s},
      {"total_s", sweep_s * static_cast<double>(setup_.test.steps.size())},
      {"current_freq_hz", snap.current_freq_hz},
      {"imu_samples", session.imu_samples()},
      {"adc_samples", session.adc_samples()},
      {"drops", drops(session.counters())},
      {"live_points", recording_->live().points()},
      {"live_bandwidth_hz", bw ? nlohmann::json(*bw) : nlohmann::json()}};
  host_.set_status(progress);
  nlohmann::json e = progress;
  e["event"] = "progress";
  e["state"] = to_string(public_);
  host_.emit(std::move(e));
}

void RunMachine::publish_live() {
  const auto points = recording_->live().take();
  if (points.empty()) return;
  nlohmann::json arr = nlohmann::json::array();
  for (const auto& p : points) arr.push_back(point_json(p));
  host_.emit({{"event", "bode_points"}, {"step", step_index_}, {"points", arr}});
}

// ---- settle: the table stopped whatever happened, the streams' tails recorded until it is at
// rest (a stop ramps down: the run is not over while the table moves) ---------------------

Phase RunMachine::step_settle() {
  if (!stop_sent_) {
    stop_sent_ = true;
    (void)recording_->table().stop();
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(10));
  recording_->drain();
  const auto settled = Clock::now() - phase_start_;
  const bool moving = recording_->table().snapshot().state == drivers::TableState::running;
  if (settled < kSettleMin || (moving && settled < kSettleMax)) return Phase::settle;
  if (moving) {
    const double after_s = std::chrono::duration<double>(settled).count();
    spdlog::warn("run {}: the table still reports running {} s after the stop", setup_.run_id,
                 after_s);
    recorder_->event("table_not_at_rest", {{"after_s", after_s}});
  }
  close_step();
  if (end_) return Phase::report;
  if (++step_index_ < setup_.test.steps.size()) return Phase::confirm;
  return Phase::analyse;
}

void RunMachine::close_step() {
  const nlohmann::json counters = recording_->finish();
  mark_lost_units();
  publish_live();
  auto& session = recording_->session();
  nlohmann::json imu_samples = nlohmann::json::object();
  for (std::size_t k = 0; k < units_.size(); ++k) {
    StepReport& r = units_[k].current;
    r.swept = r.swept && swept_;
    r.counters = units_.size() == 1 ? counters : unit_counters(counters, units_[k].stream);
    r.imu_samples = session.imu_samples(k);
    r.adc_samples = session.adc_samples();
    imu_samples[units_[k].stream] = r.imu_samples;
  }
  recorder_->event(
      "step_end",
      {{"step", step_index_},
       {"imu_samples", units_.size() == 1 ? nlohmann::json(session.imu_samples()) : imu_samples},
       {"adc_samples", session.adc_samples()},
       {"counters", counters}});
  recording_->flush();
  if (!recording_->disk_problem().empty()) end_as(RunState::fault, recording_->disk_problem());
  recording_.reset();
  for (UnitRun& u : units_) u.steps.push_back(std::move(u.current));
  ++steps_recorded_;
}

}  // namespace sweepbench::daemon
