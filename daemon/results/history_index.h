// The bench's results index: <data_dir>/results.sqlite (SQLite 3, WAL), one row per run, per
// step and per judged limit, with the facts a query needs, and the outbox of results waiting
// for the fleet database (daemon/results/outbox_sender.h). The run directories stay the source
// of truth: rebuild() recreates the rows from them.
//
// Schema (user_version 2; docs/results.md "The bench's index"):
//   runs(run_id PK, run_uuid, run_dir, bench, station_id, fixture_id, serial_number,
//        part_number, test_name, bench_config_hash, test_config_hash, started_utc, ended_utc,
//        wall_s, state, verdict, reason, software_version, build_id, limits_json, position)
//   steps(run_id, step, axis, sign, verdict, analysed, bandwidth_hz, phase_at_bandwidth_deg,
//         low_frequency_gain_db, min_margin)                       PK (run_id, step)
//   limits(run_id, step, ordinal, limit_name, outcome, measured, bound, margin, sigma)
//   outbox(run_uuid PK, run_id, queued_utc, payload, attempts, last_attempt_utc,
//          next_attempt_utc, last_error)
//   sink_status(id = 1, last_attempt_utc, last_success_utc, last_error, delivered)
// A run's rows and its outbox entry are written in one transaction (record()); a several-unit
// run is one row per unit ("<run_id>/<serial>", run_record.h read_run_results), all of its units
// in one transaction. Version 1 (no position) is migrated in place when opened read-write
// (ALTER TABLE runs ADD COLUMN position TEXT); read-only, a version 1 file is read as it is (no
// positions).
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "daemon/results/run_record.h"
#include "daemon/results/sqlite_db.h"
#include "daemon/results/stats.h"

namespace sweepbench::daemon::results {

inline constexpr int kIndexSchemaVersion = 2;
// The oldest schema this software reads (read-only; read-write migrates it).
inline constexpr int kIndexOldestReadableVersion = 1;

// What `history` and `stats` select. Empty fields select everything.
struct HistoryFilter {
  std::string serial_number, part_number, verdict, station_id, test_name, axis;
  std::string position;   // a unit's fixture position (several-unit runs)
  std::string since_utc;  // "YYYY-MM-DDTHH:MM:SSZ": runs started at or after
};

// "2026-12-01" or "2026-12-01T08:00:00Z" -> "2026-12-01T00:00:00Z"; throws
// std::invalid_argument naming `option` otherwise.
std::string normalize_since(const std::string& text, const std::string& option);
// Throws std::invalid_argument unless `verdict` is pass, fail, invalid, retest or error.
void check_verdict(const std::string& verdict, const std::string& option);

// One pending outbox entry (payload: the RunRecord's JSON text).
struct OutboxEntry {
  std::string run_uuid, run_id, queued_utc, last_attempt_utc, next_attempt_utc, last_error;
  int attempts = 0;
  std::string payload;  // filled by due(), not by pending()
};

struct RebuildResult {
  int indexed = 0;                  // records: one per run, one per unit of a several-unit run
  int skipped_unfinished = 0;       // run directories without report.json
  std::vector<std::string> errors;  // run directories that could not be read, with why
};

class HistoryIndex {
 public:
  // <data_dir>/results.sqlite
  static std::string file_in(const std::string& data_dir);
  // read_write creates the file and the schema; read_only needs the file (a clear error names
  // it and says how to create it). Throws std::runtime_error; a schema newer than this
  // software's too.
  HistoryIndex(const std::string& file, SqliteDb::Mode mode);

  // The run's rows (replacing those of the same run id) and, with `queue` and a run UUID, its
  // outbox entry (kept if one is pending already), in one transaction.
  void record(const RunRecord& run, bool queue);
  // The same for several records (a several-unit run's units), all in one transaction.
  void record(const std::vector<RunRecord>& runs, bool queue);
  // Run directories under `runs_dir` with a report.json that the index does not hold yet
  // (a daemon killed between the report and the index), recorded as above (read_run_results;
  // a several-unit run is held when a row of any of its units is). `except`: a directory name
  // to leave out (the run just recorded).
  RebuildResult catch_up(const std::string& runs_dir, bool queue, const std::string& except = "");
  // Every run's rows recreated from `runs_dir` in one transaction. The outbox is kept;
  // `requeue` queues every run with a UUID again (the fleet database ignores duplicates).
  RebuildResult rebuild(const std::string& runs_dir, bool requeue);

  // Runs in start order (steps and limits filled, no Bode points).
  std::vector<RunRecord> runs(const HistoryFilter& filter);
  // The runs selected, with the metric of their steps (filter.axis: only that axis).
  std::vector<StatsRun> stats_runs(const HistoryFilter& filter, const MetricSpec& metric);

  // The outbox: every pending entry (oldest first); the next `limit` to send (with payload,
  // fewest attempts first, so an entry the server keeps refusing does not hold up the others;
  // when to send is the sender's, next_attempt_utc only shows its plan); acknowledgement (the
  // entry is removed); a failed attempt.
  std::vector<OutboxEntry> pending();
  std::vector<OutboxEntry> due(int limit);
  void delivered(const std::string& run_uuid, const std::string& now_utc);
  void attempt_failed(const std::string& run_uuid, const std::string& error,
                      const std::string& now_utc, const std::string& next_attempt_utc);
  // Every pending entry due now (a daemon start: the server may be back).
  void make_all_due();
  // The sink's last attempt, success and error (a failed connection has no entry to blame).
  void sink_attempt(const std::string& now_utc, const std::string& error);
  nlohmann::json sink_status();

  SqliteDb& db() { return *db_; }

 private:
  void create_schema();
  void insert_run(const RunRecord& run);
  std::string run_columns() const;
  int version_ = kIndexSchemaVersion;
  void queue(const RunRecord& run, bool replace);
  std::unique_ptr<SqliteDb> db_;
};

}  // namespace sweepbench::daemon::results
