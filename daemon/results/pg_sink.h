// The fleet database: PostgreSQL over libpq. A versioned schema (schema "sweepbench",
// migrations applied by `sweepbench db migrate`), runs keyed by their run UUID so that a second
// delivery of the same run changes nothing, and the statistics queries over every bench's
// results (`sweepbench stats --postgres`).
//
// Schema version 2 (docs/results.md "The fleet database"; 2 added runs.position):
//   sweepbench.schema_version(version PK, applied_utc)
//   sweepbench.runs(run_uuid uuid PK, run_id, bench, station_id, fixture_id, serial_number,
//                   part_number, test_name, bench_config_hash, test_config_hash,
//                   started_utc timestamptz, ended_utc, wall_s, state, verdict, reason,
//                   software_version, build_id, limits jsonb, received_utc, position)
//   sweepbench.steps(run_uuid, step, axis, sign, verdict, analysed, bandwidth_hz,
//                    phase_at_bandwidth_deg, low_frequency_gain_db, min_margin,
//                    f_hz float8[], mag_db float8[], phase_deg float8[], mag_sigma_db float8[],
//                    phase_sigma_deg float8[])                           PK (run_uuid, step)
//   sweepbench.limits(run_uuid, step, ordinal, limit_name, outcome, measured, bound, margin,
//                     sigma)                                             PK (run_uuid, step,
//                     ordinal)
// The Bode points are array columns of the step's row, not a row per point: a step's points are
// written and read together (a plot, a re-judgement), an array row costs one tuple and one index
// entry instead of hundreds, and `unnest(f_hz, mag_db, phase_deg)` gives rows when a query
// wants them.
#pragma once

#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "daemon/config/bench_config.h"
#include "daemon/results/history_index.h"
#include "daemon/results/run_record.h"
#include "daemon/results/stats.h"

struct pg_conn;
struct pg_result;

namespace sweepbench::daemon::results {

inline constexpr int kFleetSchemaVersion = 2;

// A PostgreSQL error. connection_lost: the connection is gone (server down, network, auth),
// so every delivery waits; otherwise the statement failed on a live connection.
class PgError : public std::runtime_error {
 public:
  PgError(const std::string& what, bool connection_lost)
      : std::runtime_error(what), connection_lost_(connection_lost) {}
  bool connection_lost() const { return connection_lost_; }

 private:
  bool connection_lost_;
};

// The conninfo of a sink: the config's, or the first non-empty line of conninfo_file (read now).
// Throws std::runtime_error naming the file.
std::string read_conninfo(const PostgresSinkConfig& config);

class PgConnection {
 public:
  // Connects (libpq: a conninfo string or a postgresql:// URI). Throws PgError (connection_lost)
  // with the server's message, e.g. "password authentication failed for user ...".
  explicit PgConnection(const std::string& conninfo);
  ~PgConnection();
  PgConnection(const PgConnection&) = delete;
  PgConnection& operator=(const PgConnection&) = delete;

  // A statement with text parameters (nullptr: NULL); the rows as text, NULL as nullptr-free
  // optional strings. Throws PgError naming `what`.
  struct Rows {
    std::vector<std::vector<std::optional<std::string>>> rows;
    std::string affected;  // PQcmdTuples
  };
  Rows exec(const std::string& sql, const std::vector<std::optional<std::string>>& params,
            const std::string& what);
  void exec(const std::string& sql, const std::string& what) { (void)exec(sql, {}, what); }
  bool alive() const;

 private:
  pg_conn* conn_ = nullptr;
};

// The schema version in the database: 0 when it has none yet.
int fleet_schema_version(PgConnection& db);
// Applies the migrations above the database's version, in one transaction under an advisory
// lock (several benches may migrate at once). Returns {from, to}. Throws PgError; a database
// newer than this software is an error ("schema version 3 is newer than this software's 2").
std::pair<int, int> migrate(PgConnection& db);
// Throws PgError (not connection_lost, so nothing is lost and `outbox` shows it) unless the
// database's schema is this software's: none ("run `sweepbench db migrate`") or newer.
void check_fleet_schema(PgConnection& db);

// One transaction: the run, its steps (with the Bode points) and limits; a run whose UUID is
// there already is left as it is. Returns true when inserted, false when it was there.
bool deliver(PgConnection& db, const RunRecord& run);

// The fleet's runs for `stats --postgres` (the same selection as HistoryIndex::stats_runs).
std::vector<StatsRun> fleet_stats_runs(PgConnection& db, const HistoryFilter& filter,
                                       const MetricSpec& metric);

}  // namespace sweepbench::daemon::results
