#include "daemon/results/pg_sink.h"

#include <libpq-fe.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>

namespace sweepbench::daemon::results {

namespace {

using Param = std::optional<std::string>;

// Migration k (1-based) takes the schema from version k - 1 to k.
const char* const kMigrations[] = {
    R"sql(
CREATE SCHEMA IF NOT EXISTS sweepbench;
CREATE TABLE sweepbench.runs(
  run_uuid uuid PRIMARY KEY, run_id text NOT NULL, bench text, station_id text, fixture_id text,
  serial_number text NOT NULL, part_number text, test_name text, bench_config_hash text,
  test_config_hash text, started_utc timestamptz, ended_utc timestamptz,
  wall_s double precision, state text, verdict text, reason text, software_version text,
  build_id text, limits jsonb NOT NULL DEFAULT '{}',
  received_utc timestamptz NOT NULL DEFAULT now());
CREATE INDEX runs_by_part ON sweepbench.runs(part_number, started_utc);
CREATE INDEX runs_by_serial ON sweepbench.runs(serial_number, started_utc);
CREATE INDEX runs_by_station ON sweepbench.runs(station_id, started_utc);
CREATE TABLE sweepbench.steps(
  run_uuid uuid NOT NULL REFERENCES sweepbench.runs ON DELETE CASCADE, step integer NOT NULL,
  axis text, sign integer, verdict text, analysed boolean, bandwidth_hz double precision,
  phase_at_bandwidth_deg double precision, low_frequency_gain_db double precision,
  min_margin double precision, f_hz double precision[], mag_db double precision[],
  phase_deg double precision[], mag_sigma_db double precision[],
  phase_sigma_deg double precision[], PRIMARY KEY(run_uuid, step));
CREATE TABLE sweepbench.limits(
  run_uuid uuid NOT NULL, step integer NOT NULL, ordinal integer NOT NULL,
  limit_name text NOT NULL, outcome text, measured double precision, bound double precision,
  margin double precision, sigma double precision, PRIMARY KEY(run_uuid, step, ordinal),
  FOREIGN KEY(run_uuid, step) REFERENCES sweepbench.steps ON DELETE CASCADE);
)sql",
    // 2: a unit's fixture position (several units tested in one sweep); NULL for one-unit runs.
    R"sql(
ALTER TABLE sweepbench.runs ADD COLUMN position text;
)sql",
};
constexpr int kMigrationCount = static_cast<int>(std::size(kMigrations));
static_assert(kMigrationCount == kFleetSchemaVersion);

// An advisory lock key of our own ("swbench" in ASCII).
constexpr const char* kMigrateLock = "SELECT pg_advisory_xact_lock(1937203813)";

std::string message_of(const char* m) {
  std::string s = m ? m : "";
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  for (char& c : s)
    if (c == '\n') c = ' ';
  return s;
}

Param number(const std::optional<double>& x) {
  if (!x || !std::isfinite(*x)) return std::nullopt;
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", *x);
  return std::string(buf);
}

Param text_or_null(const std::string& s) {
  return s.empty() ? Param() : Param(s);
}

// A float8[] literal: {1.5,NULL,...}.
std::string array_literal(const std::vector<double>& v) {
  std::string out = "{";
  char buf[40];
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (i) out += ",";
    if (std::isfinite(v[i])) {
      std::snprintf(buf, sizeof buf, "%.17g", v[i]);
      out += buf;
    } else {
      out += "NULL";
    }
  }
  return out + "}";
}

void rollback(PgConnection& db) {
  try {
    if (db.alive()) db.exec("ROLLBACK", "roll back");
  } catch (...) {
  }
}

void insert_steps(PgConnection& db, const RunRecord& run) {
  for (const auto& s : run.steps) {
    db.exec(
        "INSERT INTO sweepbench.steps VALUES ($1,$2,$3,$4,$5,$6,$7,$8,$9,$10,$11,$12,$13,$14,"
        "$15)",
        {run.run_uuid, std::to_string(s.index), text_or_null(s.axis), std::to_string(s.sign),
         text_or_null(s.verdict), s.analysed ? "true" : "false", number(s.bandwidth_hz),
         number(s.phase_at_bandwidth_deg), number(s.low_frequency_gain_db), number(s.min_margin),
         array_literal(s.points.f_hz), array_literal(s.points.mag_db),
         array_literal(s.points.phase_deg), array_literal(s.points.mag_sigma_db),
         array_literal(s.points.phase_sigma_deg)},
        "insert step " + std::to_string(s.index) + " of run " + run.run_id);
    for (std::size_t k = 0; k < s.limits.size(); ++k) {
      const auto& l = s.limits[k];
      db.exec("INSERT INTO sweepbench.limits VALUES ($1,$2,$3,$4,$5,$6,$7,$8,$9)",
              {run.run_uuid, std::to_string(s.index), std::to_string(k), l.limit,
               text_or_null(l.outcome), number(l.measured), number(l.bound), number(l.margin),
               number(l.sigma)},
              "insert the limits of run " + run.run_id);
    }
  }
}

}  // namespace

std::string read_conninfo(const PostgresSinkConfig& config) {
  if (config.conninfo_file.empty()) return config.conninfo;
  std::ifstream in(config.conninfo_file);
  if (!in) throw std::runtime_error(config.conninfo_file + ": cannot read the conninfo file");
  std::string line;
  while (std::getline(in, line)) {
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
    if (!line.empty() && line[0] != '#') return line;
  }
  throw std::runtime_error(config.conninfo_file + ": holds no conninfo");
}

PgConnection::PgConnection(const std::string& conninfo) {
  conn_ = PQconnectdb(conninfo.c_str());
  if (!conn_) throw PgError("postgres: out of memory", true);
  if (PQstatus(conn_) != CONNECTION_OK) {
    const std::string why = message_of(PQerrorMessage(conn_));
    PQfinish(conn_);
    conn_ = nullptr;
    throw PgError("postgres: cannot connect: " + why, true);
  }
  // Numbers and times in one known form, whatever the server's defaults.
  exec("SET TIME ZONE 'UTC'", "set the time zone");
  exec("SET extra_float_digits = 3", "set the float format");
  exec("SET client_min_messages = warning", "quiet the notices");  // "already exists, skipping"
}

PgConnection::~PgConnection() {
  PQfinish(conn_);
}

bool PgConnection::alive() const {
  return conn_ && PQstatus(conn_) == CONNECTION_OK;
}

PgConnection::Rows PgConnection::exec(const std::string& sql, const std::vector<Param>& params,
                                      const std::string& what) {
  std::vector<const char*> values;
  for (const auto& p : params) values.push_back(p ? p->c_str() : nullptr);
  // Without parameters the simple protocol, which also takes several statements (a migration).
  PGresult* res = values.empty() ? PQexec(conn_, sql.c_str())
                                 : PQexecParams(conn_, sql.c_str(), static_cast<int>(values.size()),
                                                nullptr, values.data(), nullptr, nullptr, 0);
  const auto status = res ? PQresultStatus(res) : PGRES_FATAL_ERROR;
  if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK) {
    const std::string why = message_of(res ? PQresultErrorMessage(res) : PQerrorMessage(conn_));
    PQclear(res);
    throw PgError("postgres: " + what + ": " + (why.empty() ? "failed" : why), !alive());
  }
  Rows out;
  out.affected = PQcmdTuples(res);
  for (int r = 0; r < PQntuples(res); ++r) {
    std::vector<Param> row;
    for (int c = 0; c < PQnfields(res); ++c)
      row.push_back(PQgetisnull(res, r, c) ? Param() : Param(PQgetvalue(res, r, c)));
    out.rows.push_back(std::move(row));
  }
  PQclear(res);
  return out;
}

int fleet_schema_version(PgConnection& db) {
  const auto t = db.exec("SELECT to_regclass('sweepbench.schema_version') IS NOT NULL", {},
                         "look for the schema");
  if (t.rows.empty() || t.rows[0][0] != "t") return 0;
  const auto v = db.exec("SELECT coalesce(max(version), 0) FROM sweepbench.schema_version", {},
                         "read the schema version");
  return v.rows.empty() || !v.rows[0][0] ? 0 : std::stoi(*v.rows[0][0]);
}

std::pair<int, int> migrate(PgConnection& db) {
  db.exec("BEGIN", "begin the migration");
  try {
    db.exec(kMigrateLock, "lock the migration");
    db.exec("CREATE SCHEMA IF NOT EXISTS sweepbench", "create schema sweepbench");
    db.exec(
        "CREATE TABLE IF NOT EXISTS sweepbench.schema_version(version integer PRIMARY KEY, "
        "applied_utc timestamptz NOT NULL DEFAULT now())",
        "create the schema version table");
    const int from = fleet_schema_version(db);
    if (from > kFleetSchemaVersion)
      throw PgError("postgres: the fleet database's schema version " + std::to_string(from) +
                        " is newer than this software's " + std::to_string(kFleetSchemaVersion) +
                        " (upgrade sweepbench)",
                    false);
    for (int k = from + 1; k <= kFleetSchemaVersion; ++k) {
      db.exec(kMigrations[k - 1], "migration " + std::to_string(k));
      db.exec("INSERT INTO sweepbench.schema_version(version) VALUES ($1)", {std::to_string(k)},
              "record schema version " + std::to_string(k));
    }
    db.exec("COMMIT", "commit the migration");
    return {from, kFleetSchemaVersion};
  } catch (...) {
    rollback(db);
    throw;
  }
}

void check_fleet_schema(PgConnection& db) {
  const int v = fleet_schema_version(db);
  if (v == kFleetSchemaVersion) return;
  if (v == 0)
    throw PgError(
        "postgres: the fleet database has no sweepbench schema (run `sweepbench db "
        "migrate`)",
        false);
  if (v > kFleetSchemaVersion)
    throw PgError("postgres: the fleet database's schema version " + std::to_string(v) +
                      " is newer than this software's " + std::to_string(kFleetSchemaVersion) +
                      " (upgrade sweepbench on this bench)",
                  false);
  throw PgError("postgres: the fleet database's schema version " + std::to_string(v) +
                    " is older than this software's " + std::to_string(kFleetSchemaVersion) +
                    " (run `sweepbench db migrate`)",
                false);
}

bool deliver(PgConnection& db, const RunRecord& run) {
  if (run.run_uuid.empty()) throw PgError("run " + run.run_id + ": no run UUID", false);
  db.exec("BEGIN", "begin delivery of run " + run.run_id);
  try {
    const auto ins = db.exec(
        "INSERT INTO sweepbench.runs(run_uuid, run_id, bench, station_id, fixture_id, "
        "serial_number, part_number, test_name, bench_config_hash, test_config_hash, "
        "started_utc, ended_utc, wall_s, state, verdict, reason, software_version, build_id, "
        "limits, position) VALUES ($1,$2,$3,$4,$5,$6,$7,$8,$9,$10,$11,$12,$13,$14,$15,$16,$17,"
        "$18,$19,$20) ON CONFLICT (run_uuid) DO NOTHING",
        {run.run_uuid,
         run.run_id,
         text_or_null(run.bench),
         text_or_null(run.station_id),
         text_or_null(run.fixture_id),
         run.serial_number,
         text_or_null(run.part_number),
         text_or_null(run.test_name),
         text_or_null(run.bench_config_hash),
         text_or_null(run.test_config_hash),
         text_or_null(run.started_utc),
         text_or_null(run.ended_utc),
         number(run.wall_s),
         text_or_null(run.state),
         text_or_null(run.verdict),
         run.reason,
         text_or_null(run.software_version),
         text_or_null(run.build_id),
         run.limits.dump(),
         text_or_null(run.position)},
        "insert run " + run.run_id);
    const bool inserted = ins.affected == "1";
    if (inserted) insert_steps(db, run);
    db.exec("COMMIT", "commit run " + run.run_id);
    return inserted;
  } catch (...) {
    rollback(db);
    throw;
  }
}

std::vector<StatsRun> fleet_stats_runs(PgConnection& db, const HistoryFilter& f,
                                       const MetricSpec& metric) {
  std::string sql =
      std::string(
          "SELECT r.run_uuid, r.run_id, r.serial_number, coalesce(r.station_id, ''), "
          "to_char(r.started_utc AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS\"Z\"'), "
          "coalesce(r.verdict, ''), r.limits::text, s.axis, s.") +
      metric.name +
      " FROM sweepbench.runs r LEFT JOIN sweepbench.steps s ON s.run_uuid = r.run_uuid WHERE true";
  std::vector<Param> params;
  const auto add = [&](const char* column, const std::string& value, const char* op = "=") {
    if (value.empty()) return;
    params.push_back(value);
    sql += std::string(" AND ") + column + " " + op + " $" + std::to_string(params.size());
  };
  add("r.serial_number", f.serial_number);
  add("r.part_number", f.part_number);
  add("r.position", f.position);
  add("r.verdict", f.verdict);
  add("r.station_id", f.station_id);
  add("r.test_name", f.test_name);
  add("r.started_utc", f.since_utc, ">=");
  if (!f.axis.empty()) {
    params.push_back(f.axis);
    sql +=
        " AND EXISTS (SELECT 1 FROM sweepbench.steps x WHERE x.run_uuid = r.run_uuid AND "
        "x.axis = $" +
        std::to_string(params.size()) + ")";
  }
  sql += " ORDER BY r.started_utc, r.run_id, s.step";
  const auto rows = db.exec(sql, params, "select the fleet's runs");
  std::vector<StatsRun> out;
  std::map<std::string, std::size_t> at;
  for (const auto& row : rows.rows) {
    auto [it, fresh] = at.try_emplace(row[0].value_or(""), out.size());
    if (fresh) {
      StatsRun s{row[1].value_or(""),
                 row[2].value_or(""),
                 row[3].value_or(""),
                 row[4].value_or(""),
                 row[5].value_or(""),
                 {},
                 0,
                 {},
                 {}};
      const auto limits = nlohmann::json::parse(row[6].value_or("{}"), nullptr, false);
      const auto limit = [&](const char* key) -> std::optional<double> {
        if (!key || !limits.is_object() || !limits.contains(key) || !limits[key].is_number())
          return std::nullopt;
        return limits[key].get<double>();
      };
      s.lsl = limit(metric.lower_key);
      s.usl = limit(metric.upper_key);
      out.push_back(std::move(s));
    }
    if (!row[7]) continue;  // a run without steps
    if (!f.axis.empty() && row[7] != f.axis) continue;
    if (row[8])
      out[it->second].values.push_back(std::stod(*row[8]));
    else
      ++out[it->second].missing;
  }
  return out;
}

}  // namespace sweepbench::daemon::results
