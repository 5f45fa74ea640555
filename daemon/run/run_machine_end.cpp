// The run state machine's last phases (daemon/run/run_machine.h): analyse every unit's recorded
// steps, then write the reports and end the run.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>
#include <optional>

#include "daemon/analysis/run_units.h"
#include "daemon/record/disk.h"
#include "daemon/run/run_machine.h"
#include "daemon/run/step_analysis.h"
#include "drivers/monotonic_clock.h"

namespace sweepbench::daemon {

namespace {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
}  // namespace

// ---- analyse: one recorded step per wake-up (an aborted run keeps its data, no verdict) ----

Phase RunMachine::step_analyse() {
  if (analysed_ == steps_recorded_) return Phase::report;
  std::vector<std::string> errors(units_.size());
  // The step's reference once (a unit that was not swept needs none), then the units in
  // parallel, each its own stream against it.
  std::optional<RunReference> reference;
  const bool any_swept = std::any_of(units_.begin(), units_.end(), [&](const UnitRun& u) {
    return u.fault.empty() && u.steps[analysed_].swept;
  });
  try {
    if (any_swept) reference.emplace(load_run_reference(units_[0].steps[analysed_].dir));
  } catch (const std::exception& e) {
    errors.assign(units_.size(), std::string("analysis: ") + e.what());
  }
  for_each_in_parallel(units_.size(), 0, [&](std::size_t k) {
    UnitRun& u = units_[k];
    if (!u.fault.empty() || !errors[k].empty()) return;
    try {
      analyse_step(u.test, setup_.bench.validity, u.steps[analysed_],
                   reference ? &*reference : nullptr);
    } catch (const std::exception& e) {
      errors[k] = std::string("analysis: ") + e.what();
    }
  });
  for (std::size_t k = 0; k < units_.size(); ++k) {
    if (errors[k].empty()) continue;
    if (units_.size() == 1) {
      end_as(RunState::fault, errors[k]);
      return Phase::report;
    }
    units_[k].fault = errors[k];  // that unit's alone
    spdlog::error("run {}: unit {}: {}", setup_.run_id, units_[k].spec.serial_number, errors[k]);
  }
  ++analysed_;
  return Phase::analyse;
}

// ---- report ----------------------------------------------------------------------------------

Phase RunMachine::step_report() {
  write_report();
  const RunState state = end_ ? end_->state : RunState::done;
  if (!end_) end_ = RunEnd{};
  Phase to = state == RunState::done      ? Phase::done
             : state == RunState::aborted ? Phase::aborted
                                          : Phase::fault;
  go(to);  // recorded in the last step's events.jsonl before it closes
  if (recorder_) {
    try {
      recorder_->flush();
    } catch (const std::exception& e) {
      spdlog::error("run {}: events.jsonl: {}", setup_.run_id, e.what());
    }
  }
  table_io_.detach();
  recorder_.reset();
  write_pending_events();
  return to;
}

void RunMachine::write_report() {
  const RunEnd e = end_.value_or(RunEnd{});
  const RunFacts facts{setup_.run_id,
                       to_string(e.state),
                       e.reason,
                       setup_.started_utc,
                       std::chrono::duration<double>(Clock::now() - wall0_).count(),
                       setup_.bench.name,
                       hash_,
                       setup_.traceability};
  // The space held back for this moment is the report's now.
  reserve_.release();
  const std::string& run_dir = setup_.run_dir;
  try {
    reports_json_ = run_reports(facts, setup_.test, units_);
    if (fs::exists(run_dir)) write_run_reports(reports_json_, units_, run_dir);
  } catch (const std::exception& ex) {
    spdlog::error("run {}: cannot write the report: {}", setup_.run_id, ex.what());
    const auto* disk = dynamic_cast<const DiskWriteError*>(&ex);
    const std::string why =
        disk && disk->disk_full() ? no_space_reason(setup_.bench.data_dir) : ex.what();
    if (e.state == RunState::done || e.reason.empty())
      end_ = RunEnd{RunState::fault, std::string("report: ") + why};
    auto& report = reports_json_.run;
    report["state"] = to_string(end_->state);
    report["reason"] = end_->reason;
    report["verdict"] = "error";
    // At least the verdict-free facts under the run's name: without a report.json the next
    // daemon would call this run interrupted.
    try {
      if (fs::exists(run_dir))
        write_file_atomically((fs::path(run_dir) / "report.json").string(), report.dump() + "\n");
    } catch (const std::exception& e2) {
      spdlog::error("run {}: cannot write even the short report: {}", setup_.run_id, e2.what());
    }
  }
}

void RunMachine::write_pending_events() {
  if (pending_events_.empty()) return;
  // Arming failed before any recorder existed: keep the story in the run directory anyway.
  const fs::path dir(setup_.run_dir);
  std::error_code ec;
  fs::create_directories(dir, ec);
  std::string text;
  for (auto& e : pending_events_) {
    nlohmann::json line = {{"t_ns", drivers::monotonic_ns()}, {"event", "state"}};
    line.update(e);
    text += line.dump() + "\n";
  }
  pending_events_.clear();
  try {
    write_file_atomically((dir / "events.jsonl").string(), text);
    write_file_atomically((dir / "test.json").string(), setup_.test.source.dump() + "\n");
    if (!reports_json_.run.is_null()) write_run_reports(reports_json_, units_, dir.string());
  } catch (const std::exception& e) {
    spdlog::error("run {}: {}", setup_.run_id, e.what());
  }
}

}  // namespace sweepbench::daemon
