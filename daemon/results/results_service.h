// What the daemon does with a finished run beyond its run directory: the bench's results index
// (<data_dir>/results.sqlite) and, with results.postgres in the bench config, the outbox to the
// fleet database and its sender thread. RunController (daemon/run/run_controller.h) owns one
// and calls run_ended() once the run's report.json is written.
#pragma once

#include <memory>
#include <mutex>
#include <string>

#include "daemon/config/bench_config.h"

namespace sweepbench::daemon::results {

class HistoryIndex;
class OutboxSender;

class ResultsService {
 public:
  // Starts the sender when the bench has results.postgres (it opens the index itself and
  // delivers what a previous daemon left in the outbox). No other I/O here.
  explicit ResultsService(const BenchConfig& bench);
  ~ResultsService();
  ResultsService(const ResultsService&) = delete;
  ResultsService& operator=(const ResultsService&) = delete;

  // The run's rows (from <run_dir>/report.json) and, with a fleet database, its outbox entry,
  // in one SQLite transaction; a several-unit run (report.json "units") is a record per unit,
  // from units/<serial>/report.json, each queued under its own run UUID, all in that one
  // transaction, a unit report that cannot be read logged naming its file; then any run directory
  // under runs_dir the index does not hold yet (a daemon that died before indexing), each the same
  // way. Takes milliseconds and never waits for the fleet database. Never throws: a failure is
  // logged and `sweepbench history
  // --rebuild` recovers it from the run directories.
  void run_ended(const std::string& run_dir, const std::string& runs_dir);

  // Daemon start-up, after the runs a dead daemon left were marked interrupted and before this
  // bench's ResultsService exists (so its sender finds them queued and delivers them at once):
  // every run directory under runs_dir with a report.json the index does not hold, indexed and
  // queued as run_ended does (the same code), each run in one transaction. Returns how many
  // records were added (a several-unit run: one per unit); never throws (logged, as run_ended).
  static int index_runs_left(const BenchConfig& bench, const std::string& runs_dir);

  bool has_sink() const { return sender_ != nullptr; }

 private:
  std::string index_file_;
  std::mutex mutex_;  // run_ended is called from the run thread; one at a time
  std::unique_ptr<HistoryIndex> index_;
  std::unique_ptr<OutboxSender> sender_;
};

}  // namespace sweepbench::daemon::results
