#include "daemon/results/history_index.h"

#include <algorithm>
#include <ctime>
#include <filesystem>
#include <map>
#include <stdexcept>

namespace sweepbench::daemon::results {

namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS runs(
  run_id TEXT PRIMARY KEY, run_uuid TEXT, run_dir TEXT NOT NULL, bench TEXT, station_id TEXT,
  fixture_id TEXT, serial_number TEXT NOT NULL, part_number TEXT, test_name TEXT,
  bench_config_hash TEXT, test_config_hash TEXT, started_utc TEXT, ended_utc TEXT, wall_s REAL,
  state TEXT, verdict TEXT, reason TEXT, software_version TEXT, build_id TEXT,
  limits_json TEXT NOT NULL, position TEXT);
CREATE INDEX IF NOT EXISTS runs_by_serial ON runs(serial_number, started_utc);
CREATE INDEX IF NOT EXISTS runs_by_part ON runs(part_number, started_utc);
CREATE TABLE IF NOT EXISTS steps(
  run_id TEXT NOT NULL REFERENCES runs(run_id) ON DELETE CASCADE, step INTEGER NOT NULL,
  axis TEXT, sign INTEGER, verdict TEXT, analysed INTEGER, bandwidth_hz REAL,
  phase_at_bandwidth_deg REAL, low_frequency_gain_db REAL, min_margin REAL,
  PRIMARY KEY(run_id, step));
CREATE TABLE IF NOT EXISTS limits(
  run_id TEXT NOT NULL, step INTEGER NOT NULL, ordinal INTEGER NOT NULL, limit_name TEXT NOT NULL,
  outcome TEXT, measured REAL, bound REAL, margin REAL, sigma REAL,
  PRIMARY KEY(run_id, step, ordinal),
  FOREIGN KEY(run_id, step) REFERENCES steps(run_id, step) ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS outbox(
  run_uuid TEXT PRIMARY KEY, run_id TEXT NOT NULL, queued_utc TEXT NOT NULL, payload TEXT NOT NULL,
  attempts INTEGER NOT NULL DEFAULT 0, last_attempt_utc TEXT, next_attempt_utc TEXT,
  last_error TEXT);
CREATE TABLE IF NOT EXISTS sink_status(
  id INTEGER PRIMARY KEY CHECK (id = 1), last_attempt_utc TEXT, last_success_utc TEXT,
  last_error TEXT, delivered INTEGER NOT NULL DEFAULT 0);
INSERT OR IGNORE INTO sink_status(id) VALUES (1);
)sql";

// Migration k takes the schema from version k - 1 to k (version 1 is kSchema without position;
// a new position column goes last, as in kSchema, so both files have the same column order).
constexpr const char* kMigrateTo2 = "ALTER TABLE runs ADD COLUMN position TEXT";

std::string now_utc() {
  return utc_text(static_cast<double>(std::time(nullptr)));
}

// " AND ..." clauses and their values, in order.
struct Where {
  std::string sql;
  std::vector<std::string> values;
  void add(const std::string& column, const std::string& value, const char* op = "=") {
    if (value.empty()) return;
    sql += " AND " + column + " " + op + " ?";
    values.push_back(value);
  }
  void bind(SqliteStatement& s) const {
    for (std::size_t i = 0; i < values.size(); ++i) s.bind(static_cast<int>(i) + 1, values[i]);
  }
};

Where run_where(const HistoryFilter& f, const std::string& position_column) {
  Where w;
  w.add(position_column, f.position);
  w.add("r.serial_number", f.serial_number);
  w.add("r.part_number", f.part_number);
  w.add("r.verdict", f.verdict);
  w.add("r.station_id", f.station_id);
  w.add("r.test_name", f.test_name);
  w.add("r.started_utc", f.since_utc, ">=");
  return w;
}

constexpr const char* kRunColumns =
    "r.run_id, r.run_uuid, r.run_dir, r.bench, r.station_id, r.fixture_id, r.serial_number, "
    "r.part_number, r.test_name, r.bench_config_hash, r.test_config_hash, r.started_utc, "
    "r.ended_utc, r.wall_s, r.state, r.verdict, r.reason, r.software_version, r.build_id, "
    "r.limits_json, ";

RunRecord run_from_row(const SqliteStatement& s, const std::string& file) {
  RunRecord r;
  std::string* texts[] = {&r.run_id,     &r.run_uuid,          &r.run_dir,          &r.bench,
                          &r.station_id, &r.fixture_id,        &r.serial_number,    &r.part_number,
                          &r.test_name,  &r.bench_config_hash, &r.test_config_hash, &r.started_utc,
                          &r.ended_utc};
  for (int i = 0; i < 13; ++i) *texts[i] = s.text(i);
  r.wall_s = s.real(13);
  r.state = s.text(14);
  r.verdict = s.text(15);
  r.reason = s.text(16);
  r.software_version = s.text(17);
  r.build_id = s.text(18);
  r.position = s.text(20);
  try {
    r.limits = Json::parse(s.text(19));
  } catch (const Json::exception& e) {
    throw std::runtime_error(file + ": runs row " + r.run_id + ": limits_json: " + e.what());
  }
  return r;
}

}  // namespace

std::string normalize_since(const std::string& text, const std::string& option) {
  const auto t = parse_utc_seconds(text);
  if (!t)
    throw std::invalid_argument(option + ": '" + text +
                                "' is not a date YYYY-MM-DD or a UTC time YYYY-MM-DDTHH:MM:SSZ");
  return utc_text(*t);
}

void check_verdict(const std::string& verdict, const std::string& option) {
  for (const char* v : {"pass", "fail", "invalid", "retest", "error"})
    if (verdict == v) return;
  throw std::invalid_argument(option + ": '" + verdict +
                              "' is not a verdict (pass, fail, invalid, retest, error)");
}

std::string HistoryIndex::file_in(const std::string& data_dir) {
  return (fs::path(data_dir) / "results.sqlite").string();
}

HistoryIndex::HistoryIndex(const std::string& file, SqliteDb::Mode mode) {
  if (mode == SqliteDb::Mode::read_only && !fs::exists(file))
    throw std::runtime_error(file +
                             ": no results index (the daemon creates it when a run ends; "
                             "`sweepbench history --rebuild` creates it from the run "
                             "directories)");
  db_ = std::make_unique<SqliteDb>(file, mode);
  const std::int64_t version = db_->user_version();
  version_ = static_cast<int>(version);
  if (version > kIndexSchemaVersion)
    throw std::runtime_error(file + ": results index schema version " + std::to_string(version) +
                             " is newer than this software's " +
                             std::to_string(kIndexSchemaVersion) + " (upgrade sweepbench)");
  if (mode == SqliteDb::Mode::read_write)
    create_schema();
  else if (version < kIndexOldestReadableVersion)
    throw std::runtime_error(file + ": results index schema version " + std::to_string(version) +
                             ", expected " + std::to_string(kIndexOldestReadableVersion) + " to " +
                             std::to_string(kIndexSchemaVersion));
}

void HistoryIndex::create_schema() {
  if (db_->user_version() == kIndexSchemaVersion) return;
  SqliteTransaction tx(*db_);
  // Again under the write lock: another writer (the sender's connection) may have done it.
  const std::int64_t version = db_->user_version();
  if (version == 0) db_->exec(kSchema, "create the schema");
  if (version == 1) db_->exec(kMigrateTo2, "migrate the schema from version 1 to 2");
  if (version < kIndexSchemaVersion)
    db_->exec("PRAGMA user_version=" + std::to_string(kIndexSchemaVersion),
              "set the schema version");
  tx.commit();
  version_ = kIndexSchemaVersion;
}

// The runs columns a select reads (kRunColumns, then the position or NULL in a version 1 file).
std::string HistoryIndex::run_columns() const {
  return std::string(kRunColumns) + (version_ >= 2 ? "r.position" : "NULL");
}

void HistoryIndex::insert_run(const RunRecord& r) {
  SqliteStatement del(*db_, "DELETE FROM runs WHERE run_id = ?", "replace run " + r.run_id);
  del.bind(1, r.run_id).step();
  SqliteStatement ins(*db_,
                      "INSERT INTO runs(run_id, run_uuid, run_dir, bench, station_id, fixture_id, "
                      "serial_number, part_number, test_name, bench_config_hash, test_config_hash, "
                      "started_utc, ended_utc, wall_s, state, verdict, reason, software_version, "
                      "build_id, limits_json, position) "
                      "VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                      "insert run " + r.run_id);
  const std::string texts[] = {r.run_id,     r.run_uuid,          r.run_dir,          r.bench,
                               r.station_id, r.fixture_id,        r.serial_number,    r.part_number,
                               r.test_name,  r.bench_config_hash, r.test_config_hash, r.started_utc,
                               r.ended_utc};
  for (int i = 0; i < 13; ++i) {
    // "" is stored as NULL where it means "not given", so filters and NULL checks agree.
    if (texts[i].empty() && i != 2 && i != 6)
      ins.bind_null(i + 1);
    else
      ins.bind(i + 1, texts[i]);
  }
  ins.bind(14, r.wall_s).bind(15, r.state).bind(16, r.verdict).bind(17, r.reason);
  ins.bind(18, r.software_version).bind(19, r.build_id).bind(20, r.limits.dump());
  if (r.position.empty())
    ins.bind_null(21);
  else
    ins.bind(21, r.position);
  ins.step();
  SqliteStatement step(*db_, "INSERT INTO steps VALUES (?,?,?,?,?,?,?,?,?,?)",
                       "insert the steps of run " + r.run_id);
  SqliteStatement limit(*db_, "INSERT INTO limits VALUES (?,?,?,?,?,?,?,?,?)",
                        "insert the limits of run " + r.run_id);
  for (const auto& s : r.steps) {
    step.reset();
    step.bind(1, r.run_id).bind(2, std::int64_t{s.index}).bind(3, s.axis);
    step.bind(4, std::int64_t{s.sign}).bind(5, s.verdict).bind(6, std::int64_t{s.analysed});
    step.bind(7, s.bandwidth_hz).bind(8, s.phase_at_bandwidth_deg);
    step.bind(9, s.low_frequency_gain_db).bind(10, s.min_margin);
    step.step();
    for (std::size_t k = 0; k < s.limits.size(); ++k) {
      const auto& l = s.limits[k];
      limit.reset();
      limit.bind(1, r.run_id).bind(2, std::int64_t{s.index});
      limit.bind(3, static_cast<std::int64_t>(k)).bind(4, l.limit).bind(5, l.outcome);
      limit.bind(6, l.measured).bind(7, l.bound).bind(8, l.margin).bind(9, l.sigma);
      limit.step();
    }
  }
}

void HistoryIndex::queue(const RunRecord& r, bool replace) {
  if (r.run_uuid.empty()) return;  // nothing to key it by: stays on the bench
  SqliteStatement s(*db_,
                    std::string("INSERT OR ") + (replace ? "REPLACE" : "IGNORE") +
                        " INTO outbox(run_uuid, run_id, queued_utc, payload) VALUES (?,?,?,?)",
                    "queue run " + r.run_id);
  s.bind(1, r.run_uuid).bind(2, r.run_id).bind(3, now_utc()).bind(4, to_json(r).dump()).step();
}

void HistoryIndex::record(const RunRecord& run, bool queue_it) {
  record(std::vector<RunRecord>{run}, queue_it);
}

void HistoryIndex::record(const std::vector<RunRecord>& runs, bool queue_it) {
  SqliteTransaction tx(*db_);
  for (const auto& run : runs) {
    insert_run(run);
    if (queue_it) queue(run, false);
  }
  tx.commit();
}

RebuildResult HistoryIndex::catch_up(const std::string& runs_dir, bool queue_it,
                                     const std::string& except) {
  RebuildResult out;
  std::error_code ec;
  if (!fs::is_directory(runs_dir, ec)) return out;
  std::vector<std::string> known;  // run directory names: a unit's "<run_id>/<serial>" is its run's
  {
    SqliteStatement s(*db_, "SELECT run_id FROM runs", "list the indexed runs");
    while (s.step()) {
      const std::string id = s.text(0);
      known.push_back(id.substr(0, id.find('/')));
    }
  }
  std::sort(known.begin(), known.end());
  for (const auto& e : fs::directory_iterator(runs_dir, ec)) {
    const std::string id = e.path().filename().string();
    if (!e.is_directory() || id.starts_with(".") || id == except) continue;
    if (std::binary_search(known.begin(), known.end(), id)) continue;
    if (!fs::exists(e.path() / "report.json")) {
      ++out.skipped_unfinished;
      continue;
    }
    try {
      const RunDirResults read = read_run_results(e.path().string());
      if (!read.records.empty()) record(read.records, queue_it);
      out.indexed += static_cast<int>(read.records.size());
      out.errors.insert(out.errors.end(), read.errors.begin(), read.errors.end());
    } catch (const std::exception& ex) {
      out.errors.push_back(ex.what());
    }
  }
  return out;
}

RebuildResult HistoryIndex::rebuild(const std::string& runs_dir, bool requeue) {
  RebuildResult out;
  std::error_code ec;
  std::vector<fs::path> dirs;
  for (const auto& e : fs::directory_iterator(runs_dir, ec))
    if (e.is_directory() && !e.path().filename().string().starts_with("."))
      dirs.push_back(e.path());
  if (ec) throw std::runtime_error(runs_dir + ": cannot list: " + ec.message());
  std::sort(dirs.begin(), dirs.end());
  SqliteTransaction tx(*db_);
  db_->exec("DELETE FROM runs", "clear the runs");
  for (const auto& d : dirs) {
    if (!fs::exists(d / "report.json")) {
      ++out.skipped_unfinished;
      continue;
    }
    try {
      const RunDirResults read = read_run_results(d.string());
      for (const auto& r : read.records) {
        insert_run(r);
        if (requeue) queue(r, false);
      }
      out.indexed += static_cast<int>(read.records.size());
      out.errors.insert(out.errors.end(), read.errors.begin(), read.errors.end());
    } catch (const std::exception& ex) {
      out.errors.push_back(ex.what());
    }
  }
  tx.commit();
  return out;
}

std::vector<RunRecord> HistoryIndex::runs(const HistoryFilter& filter) {
  Where w = run_where(filter, version_ >= 2 ? "r.position" : "NULL");
  std::string where = " FROM runs r WHERE 1=1" + w.sql;
  if (!filter.axis.empty()) {
    where += " AND EXISTS (SELECT 1 FROM steps s WHERE s.run_id = r.run_id AND s.axis = ?)";
    w.values.push_back(filter.axis);
  }
  // The steps and limits of the selected runs only.
  const std::string selected = " WHERE run_id IN (SELECT r.run_id" + where + ")";
  const std::string sql = "SELECT " + run_columns() + where + " ORDER BY r.started_utc, r.run_id";
  SqliteStatement s(*db_, sql, "select runs");
  w.bind(s);
  std::vector<RunRecord> out;
  std::map<std::string, std::size_t> at;
  while (s.step()) {
    out.push_back(run_from_row(s, db_->file()));
    at[out.back().run_id] = out.size() - 1;
  }
  SqliteStatement st(*db_,
                     "SELECT run_id, step, axis, sign, verdict, analysed, bandwidth_hz, "
                     "phase_at_bandwidth_deg, low_frequency_gain_db, min_margin FROM steps" +
                         selected + " ORDER BY run_id, step",
                     "select steps");
  w.bind(st);
  while (st.step()) {
    const auto it = at.find(st.text(0));
    if (it == at.end()) continue;
    StepRecord x;
    x.index = static_cast<int>(st.integer(1));
    x.axis = st.text(2);
    x.sign = static_cast<int>(st.integer(3));
    x.verdict = st.text(4);
    x.analysed = st.integer(5) != 0;
    x.bandwidth_hz = st.real(6);
    x.phase_at_bandwidth_deg = st.real(7);
    x.low_frequency_gain_db = st.real(8);
    x.min_margin = st.real(9);
    out[it->second].steps.push_back(std::move(x));
  }
  SqliteStatement lt(*db_,
                     "SELECT run_id, step, limit_name, outcome, measured, bound, margin, sigma "
                     "FROM limits" +
                         selected + " ORDER BY run_id, step, ordinal",
                     "select limits");
  w.bind(lt);
  while (lt.step()) {
    const auto it = at.find(lt.text(0));
    if (it == at.end()) continue;
    for (auto& x : out[it->second].steps)
      if (x.index == lt.integer(1))
        x.limits.push_back(
            {lt.text(2), lt.text(3), lt.real(4), lt.real(5), lt.real(6), lt.real(7)});
  }
  return out;
}

std::vector<StatsRun> HistoryIndex::stats_runs(const HistoryFilter& filter,
                                               const MetricSpec& metric) {
  std::vector<StatsRun> out;
  for (const auto& r : runs(filter)) {
    StatsRun s{r.run_id, r.serial_number, r.station_id, r.started_utc, r.verdict, {}, 0, {}, {}};
    for (const auto& st : r.steps) {
      if (!filter.axis.empty() && st.axis != filter.axis) continue;
      const std::string name = metric.name;
      const auto& v = name == "bandwidth_hz"             ? st.bandwidth_hz
                      : name == "phase_at_bandwidth_deg" ? st.phase_at_bandwidth_deg
                                                         : st.low_frequency_gain_db;
      if (v)
        s.values.push_back(*v);
      else
        ++s.missing;
    }
    const auto limit = [&](const char* key) -> std::optional<double> {
      if (!key || !r.limits.is_object()) return std::nullopt;
      const auto it = r.limits.find(key);
      if (it == r.limits.end() || !it->is_number()) return std::nullopt;
      return it->get<double>();
    };
    s.lsl = limit(metric.lower_key);
    s.usl = limit(metric.upper_key);
    out.push_back(std::move(s));
  }
  return out;
}

std::vector<OutboxEntry> HistoryIndex::pending() {
  SqliteStatement s(*db_,
                    "SELECT run_uuid, run_id, queued_utc, attempts, last_attempt_utc, "
                    "next_attempt_utc, last_error FROM outbox ORDER BY queued_utc, run_id",
                    "list the outbox");
  std::vector<OutboxEntry> out;
  while (s.step())
    out.push_back({s.text(0), s.text(1), s.text(2), s.text(4), s.text(5), s.text(6),
                   static_cast<int>(s.integer(3)), ""});
  return out;
}

std::vector<OutboxEntry> HistoryIndex::due(int limit) {
  SqliteStatement s(*db_,
                    "SELECT run_uuid, run_id, queued_utc, attempts, payload FROM outbox "
                    "ORDER BY attempts, queued_utc, run_id LIMIT ?",
                    "read the outbox");
  s.bind(1, std::int64_t{limit});
  std::vector<OutboxEntry> out;
  while (s.step()) {
    OutboxEntry e{s.text(0), s.text(1), s.text(2), "", "", "", static_cast<int>(s.integer(3)), ""};
    e.payload = s.text(4);
    out.push_back(std::move(e));
  }
  return out;
}

void HistoryIndex::delivered(const std::string& run_uuid, const std::string& now) {
  SqliteTransaction tx(*db_);
  SqliteStatement del(*db_, "DELETE FROM outbox WHERE run_uuid = ?", "purge " + run_uuid);
  del.bind(1, run_uuid).step();
  SqliteStatement st(*db_,
                     "UPDATE sink_status SET last_attempt_utc = ?1, last_success_utc = ?1, "
                     "last_error = NULL, delivered = delivered + 1 WHERE id = 1",
                     "update the sink status");
  st.bind(1, now).step();
  tx.commit();
}

void HistoryIndex::attempt_failed(const std::string& run_uuid, const std::string& error,
                                  const std::string& now, const std::string& next) {
  SqliteStatement s(*db_,
                    "UPDATE outbox SET attempts = attempts + 1, last_attempt_utc = ?, "
                    "next_attempt_utc = ?, last_error = ? WHERE run_uuid = ?",
                    "record a failed delivery of " + run_uuid);
  s.bind(1, now).bind(2, next).bind(3, error).bind(4, run_uuid).step();
}

void HistoryIndex::make_all_due() {
  db_->exec("UPDATE outbox SET next_attempt_utc = NULL", "make the outbox due");
}

void HistoryIndex::sink_attempt(const std::string& now, const std::string& error) {
  SqliteStatement s(*db_,
                    "UPDATE sink_status SET last_attempt_utc = ?, last_error = ? WHERE id = 1",
                    "update the sink status");
  s.bind(1, now);
  if (error.empty())
    s.bind_null(2);
  else
    s.bind(2, error);
  s.step();
}

Json HistoryIndex::sink_status() {
  SqliteStatement s(*db_,
                    "SELECT last_attempt_utc, last_success_utc, last_error, delivered "
                    "FROM sink_status WHERE id = 1",
                    "read the sink status");
  const auto text = [&](int c) { return s.is_null(c) ? Json(nullptr) : Json(s.text(c)); };
  if (!s.step()) return {};
  return {{"last_attempt_utc", text(0)},
          {"last_success_utc", text(1)},
          {"last_error", text(2)},
          {"delivered", s.integer(3)}};
}

}  // namespace sweepbench::daemon::results
