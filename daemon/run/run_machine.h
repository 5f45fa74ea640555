// One daemon run as an explicit state machine (docs/daemon.md "Run states"). The run thread calls
// step() until done(); each call is one bounded wake-up of the current phase (PX4's driver
// model: one step per wake-up, never a wait without a bound):
//
//   phase         public state  one step is                              next
//   confirm       arming        between steps: wait <= 50 ms for the     arm | report (abort)
//                               operator's confirm (step 0: none)
//   arm           arming        build and configure the step's devices,  stream_start | report
//                               open its recorder: nothing moves
//   stream_start  arming        activate (first), then one 50 ms settle  rest | sweep |
//                               window; when settled, start the rest     settle
//                               (sweep.rest_s > 0) or the sweep
//   rest          arming        sleep 5 ms, drain, check every abort     rest | sweep | settle
//                               source; after rest_s judge the unit at
//                               rest, then start the sweep (or skip it:
//                               the unit failed at rest)
//   sweep         sweeping      sleep 5 ms, drain, check every abort     sweep | settle
//                               source, publish progress (5 per s)
//   settle        settling      stop the table (first), drain 10 ms      settle | confirm (next
//                               until the table is at rest (0.2-5 s);    step) | analyse |
//                               then tear down and close the step        report
//   analyse       analysing     analyse one recorded step                analyse | report
//   report        (unchanged)   write report.json and the report files   done | aborted | fault
//
// Every allowed transition is in kTransitions; go() refuses any other (a logic error ends the
// run as a fault with the table stopped). Abort sources, each explicit in interruption(): the
// operator's abort (and SIGTERM, which aborts), the e-stop input, a lost IMU stream, the table
// driver's abort (heartbeat, link), the table reporting fault or e-stopped, a sweep past its
// time, the data disk. Every path out of stream_start and sweep goes through settle, which
// stops the table whatever happened; arm moves nothing.
//
// Several units (test config `units`, daemon/run/unit_runs.h): every phase serves them all on
// the one table; each unit has its own stream, rest judgement, analysis and report, and a unit
// whose stream is lost ends alone as a fault (event "unit_fault") while the sweep goes on for
// the others. Only the loss of every unit's stream is the run's fault.
//
// Public state changes (RunState) are logged, appended to the step's events.jsonl
// ({"event":"state","from","to","step","reason"}) and sent to the host.
#pragma once

#include <chrono>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "daemon/config/bench_config.h"
#include "daemon/config/test_config.h"
#include "daemon/record/disk.h"
#include "daemon/record/recorder.h"
#include "daemon/report/report.h"
#include "daemon/run/run_state.h"
#include "daemon/run/step_recording.h"
#include "daemon/run/table_io_log.h"
#include "daemon/run/unit_runs.h"
#include "daemon/session/bench_session.h"

namespace sweepbench::daemon {

enum class Phase {
  confirm,
  arm,
  stream_start,
  rest,
  sweep,
  settle,
  analyse,
  report,
  done,
  aborted,
  fault
};
const char* to_string(Phase phase);
// The state a client sees in a phase; nullopt for report (the state before it stays).
std::optional<RunState> public_state(Phase phase);

struct Transition {
  Phase from;
  Phase to;
};
inline constexpr Transition kTransitions[] = {
    {Phase::confirm, Phase::arm},         {Phase::confirm, Phase::report},
    {Phase::arm, Phase::stream_start},    {Phase::arm, Phase::report},
    {Phase::stream_start, Phase::rest},   {Phase::stream_start, Phase::sweep},
    {Phase::stream_start, Phase::settle}, {Phase::rest, Phase::sweep},
    {Phase::rest, Phase::settle},         {Phase::sweep, Phase::settle},
    {Phase::settle, Phase::confirm},      {Phase::settle, Phase::analyse},
    {Phase::settle, Phase::report},       {Phase::analyse, Phase::report},
    {Phase::report, Phase::done},         {Phase::report, Phase::aborted},
    {Phase::report, Phase::fault},
};
constexpr bool allowed(Phase from, Phase to) {
  for (const auto& t : kTransitions)
    if (t.from == from && t.to == to) return true;
  return false;
}

// What the machine needs of the controller that runs it (thread-safe; called from the run
// thread).
class RunHost {
 public:
  virtual ~RunHost() = default;
  // The operator's abort (or SIGTERM's) and its reason, if one was requested.
  virtual std::optional<std::string> abort_requested() = 0;
  // Says the run waits for confirm() (true) or no longer (false).
  virtual void set_awaiting_confirm(bool awaiting) = 0;
  // Waits up to `timeout` for confirm() or an abort; true once confirmed (and clears it).
  virtual bool wait_confirmed(std::chrono::milliseconds timeout) = 0;
  // Merges fields into the status.
  virtual void set_status(const nlohmann::json& fields) = 0;
  // An event for subscribers ("run_id" is added).
  virtual void emit(nlohmann::json event) = 0;
};

// Everything a run is started with.
struct RunSetup {
  const BenchConfig& bench;
  DeviceFactory& factory;
  BenchCapabilities capabilities;
  TestConfig test;
  std::string run_id;
  std::string run_dir;
  std::string reserve_path;   // the run's SpaceReserve (daemon/record/disk.h)
  std::string started_utc;    // "2026-12-17T06:40:22Z"
  Traceability traceability;  // report.json "traceability" (daemon/report/traceability.h)
};

// How the run ended.
struct RunEnd {
  RunState state = RunState::done;  // done, aborted or fault
  std::string reason;
  std::string verdict = "error";
  nlohmann::json summary = nlohmann::json::object();
};

class RunMachine {
 public:
  RunMachine(RunSetup setup, RunHost& host);
  ~RunMachine();

  // One wake-up of the current phase, then the transition it asks for.
  void step();
  bool done() const;
  Phase phase() const { return phase_; }
  // After done().
  RunEnd end() const;

  // Sweeping's wake-up period, settling's bounds.
  static constexpr std::chrono::milliseconds kSweepTick{5};
  static constexpr std::chrono::milliseconds kSettleMin{200};
  static constexpr std::chrono::milliseconds kSettleMax{5000};
  static constexpr std::chrono::milliseconds kProgressPeriod{200};

 private:
  Phase step_confirm();
  Phase step_arm();
  Phase step_stream_start();
  Phase step_rest();
  Phase start_sweep();
  Phase step_sweep();
  Phase step_settle();
  Phase step_analyse();
  Phase step_report();

  void go(Phase to);
  void record_state(RunState from, RunState to, const std::string& why);
  // Ends the step (or the run) as `state`: the first end wins.
  void end_as(RunState state, std::string reason);
  // The first abort source that fired ("" when none), ending the step as aborted or fault.
  bool interrupted();
  // stream_start, rest, sweep: an exception there goes through settle (the table may move).
  bool live_phase() const {
    return phase_ == Phase::stream_start || phase_ == Phase::rest || phase_ == Phase::sweep;
  }
  bool sweep_finished_or_failed();
  void open_recorder();
  void close_step();
  // Units whose stream the recording lost since the last call end alone (several units).
  void mark_lost_units();
  // The rest window's judgement of every unit; false when no unit is left to sweep.
  bool judge_rest();
  void publish_progress(const drivers::TableSnapshot& snap);
  void publish_live();
  std::string step_dir() const;
  void write_report();
  void write_pending_events();

  RunSetup setup_;
  RunHost& host_;
  const bool multi_;
  const std::string hash_;
  const std::chrono::steady_clock::time_point wall0_;
  Phase phase_ = Phase::confirm;
  RunState public_ = RunState::arming;
  std::size_t step_index_ = 0;
  std::optional<RunEnd> end_;    // set when the step (and so the run) ends early
  std::size_t analysed_ = 0;  // steps analysed (of every unit)
  std::size_t steps_recorded_ = 0;
  TableIoLog table_io_;
  SpaceReserve reserve_;
  std::vector<UnitRun> units_;   // each unit's steps; one for a test of one unit
  const BenchConfig run_bench_;  // bench_for_units
  UnitsDeviceFactory run_factory_;
  std::unique_ptr<Recorder> recorder_;          // the current (or last) step's
  std::vector<nlohmann::json> pending_events_;  // state events before the step's recorder exists
  std::unique_ptr<StepRecording> recording_;    // arm .. settle
  bool swept_ = true;                           // the step being recorded sweeps
  bool confirm_announced_ = false;
  bool activated_ = false;
  bool stop_sent_ = false;
  bool seen_running_ = false;
  std::chrono::steady_clock::time_point phase_start_;
  std::chrono::steady_clock::time_point next_progress_;
  RunReports reports_json_;
};

}  // namespace sweepbench::daemon
