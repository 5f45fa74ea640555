#include "daemon/results/results_commands.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <stdexcept>

#include "daemon/config/bench_config.h"
#include "daemon/record/disk.h"
#include "daemon/results/pg_sink.h"
#include "daemon/results/trend_html.h"

namespace sweepbench::daemon::results {

namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;
constexpr int kExitError = 2;
constexpr const char* kDefaultDataDir = "/var/lib/sweepbench";

std::string data_dir_of(const ResultsSource& s) {
  if (!s.data_dir.empty()) return s.data_dir;
  if (!s.bench_file.empty()) return load_bench_config(s.bench_file).data_dir;
  return kDefaultDataDir;
}

// --postgres, else the bench config's results.postgres.
std::string conninfo_of(const ResultsSource& s) {
  if (!s.postgres.empty()) return s.postgres;
  if (s.bench_file.empty())
    throw std::invalid_argument(
        "no fleet database: give --postgres CONNINFO or --bench BENCH.json");
  const BenchConfig bench = load_bench_config(s.bench_file);
  if (!bench.results.postgres)
    throw std::invalid_argument("bench config: " + s.bench_file + ": has no results.postgres");
  return read_conninfo(*bench.results.postgres);
}

void check_filter(HistoryFilter& f) {
  if (!f.since_utc.empty()) f.since_utc = normalize_since(f.since_utc, "--since");
  if (!f.verdict.empty()) check_verdict(f.verdict, "--verdict");
  if (!f.axis.empty() && f.axis != "x" && f.axis != "y" && f.axis != "z")
    throw std::invalid_argument("--axis: '" + f.axis + "' is not x, y or z");
}

Json num(const std::optional<double>& x) {
  return x ? Json(*x) : Json(nullptr);
}
Json text(const std::string& s) {
  return s.empty() ? Json(nullptr) : Json(s);
}

Json run_json(const RunRecord& r) {
  Json steps = Json::array();
  for (const auto& s : r.steps) {
    Json limits = Json::array();
    for (const auto& l : s.limits)
      limits.push_back({{"limit", l.limit},
                        {"outcome", l.outcome},
                        {"measured", num(l.measured)},
                        {"bound", num(l.bound)},
                        {"margin", num(l.margin)}});
    steps.push_back({{"step", s.index},
                     {"axis", s.axis},
                     {"sign", s.sign},
                     {"verdict", s.verdict},
                     {"bandwidth_hz", num(s.bandwidth_hz)},
                     {"phase_at_bandwidth_deg", num(s.phase_at_bandwidth_deg)},
                     {"low_frequency_gain_db", num(s.low_frequency_gain_db)},
                     {"min_margin", num(s.min_margin)},
                     {"limits", limits}});
  }
  return {
      {"run_id", r.run_id},
      {"run_uuid", text(r.run_uuid)},
      {"run_dir", r.run_dir},
      {"serial_number", r.serial_number},
      {"part_number", text(r.part_number)},
      {"position", text(r.position)},
      {"station_id", text(r.station_id)},
      {"fixture_id", text(r.fixture_id)},
      {"bench", text(r.bench)},
      {"test_name", text(r.test_name)},
      {"config_hashes", {{"bench", text(r.bench_config_hash)}, {"test", text(r.test_config_hash)}}},
      {"started_utc", text(r.started_utc)},
      {"ended_utc", text(r.ended_utc)},
      {"state", r.state},
      {"verdict", r.verdict},
      {"reason", r.reason},
      {"steps", steps}};
}

std::string cell(const std::optional<double>& x, const char* f = "%.3f") {
  if (!x) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, f, *x);
  return buf;
}

void print_history(const std::vector<RunRecord>& runs) {
  std::printf("%-30s %-20s %-14s %-14s %-8s %-10s %-8s %-8s %12s %12s\n", "run_id", "started_utc",
              "serial", "part", "position", "station", "state", "verdict", "bw_hz", "phase_bw_deg");
  for (const auto& r : runs) {
    const StepRecord* s = r.steps.empty() ? nullptr : &r.steps[0];
    std::printf("%-30s %-20s %-14s %-14s %-8s %-10s %-8s %-8s %12s %12s\n", r.run_id.c_str(),
                r.started_utc.c_str(), r.serial_number.c_str(), r.part_number.c_str(),
                r.position.empty() ? "-" : r.position.c_str(),
                r.station_id.empty() ? "-" : r.station_id.c_str(), r.state.c_str(),
                r.verdict.c_str(), cell(s ? s->bandwidth_hz : std::nullopt).c_str(),
                cell(s ? s->phase_at_bandwidth_deg : std::nullopt).c_str());
  }
  std::printf("%zu run(s)\n", runs.size());
}

void print_stats(const StatsResult& s, const std::string& heading) {
  const auto pct = [](const std::optional<double>& x) {
    return x ? cell(100 * *x, "%.1f") + " %" : std::string("-");
  };
  std::printf("%s\n", heading.c_str());
  std::printf("  values %d (%d step(s) without it), runs %d, units %d\n", s.count, s.missing,
              s.runs, s.units);
  std::printf("  mean %s  sd %s  min %s  max %s\n", cell(s.mean, "%.6g").c_str(),
              cell(s.sd, "%.6g").c_str(), cell(s.min, "%.6g").c_str(), cell(s.max, "%.6g").c_str());
  std::printf("  limits LSL %s  USL %s%s  Cpk %s\n", cell(s.lsl, "%.6g").c_str(),
              cell(s.usl, "%.6g").c_str(), s.limits_vary ? " (the latest run's; they vary)" : "",
              cell(s.cpk).c_str());
  std::printf("  yield %s  first-pass yield %s  retests per unit %s\n", pct(s.yield).c_str(),
              pct(s.first_pass_yield).c_str(), cell(s.retests_per_unit).c_str());
}

int fail(const std::string& command, const std::exception& e) {
  std::fprintf(stderr, "sweepbench %s: %s\n", command.c_str(), e.what());
  return kExitError;
}

int rebuild(const HistoryOptions& o, const std::string& data_dir) {
  const std::string runs_dir = (fs::path(data_dir) / "runs").string();
  if (!fs::is_directory(runs_dir)) throw std::runtime_error(runs_dir + ": no such directory");
  HistoryIndex index(HistoryIndex::file_in(data_dir), SqliteDb::Mode::read_write);
  const RebuildResult r = index.rebuild(runs_dir, o.requeue);
  for (const auto& e : r.errors)
    std::fprintf(stderr, "sweepbench history: skipped: %s\n", e.c_str());
  std::fprintf(stderr,
               "sweepbench history: rebuilt %s from %s: %d run(s), %d unfinished skipped, %zu "
               "unreadable%s\n",
               HistoryIndex::file_in(data_dir).c_str(), runs_dir.c_str(), r.indexed,
               r.skipped_unfinished, r.errors.size(), o.requeue ? ", every run queued again" : "");
  return r.errors.empty() ? 0 : kExitError;
}

}  // namespace

int history_command(HistoryOptions o) {
  try {
    check_filter(o.filter);
    const std::string data_dir = data_dir_of(o.source);
    int code = 0;
    if (o.rebuild) {
      code = rebuild(o, data_dir);
      if (!o.json) return code;
    }
    HistoryIndex index(HistoryIndex::file_in(data_dir), SqliteDb::Mode::read_only);
    const auto runs = index.runs(o.filter);
    if (o.json) {
      Json arr = Json::array();
      for (const auto& r : runs) arr.push_back(run_json(r));
      std::cout << Json({{"runs", arr}}).dump(1) << "\n";
    } else {
      print_history(runs);
    }
    return code;
  } catch (const std::exception& e) {
    return fail("history", e);
  }
}

int stats_command(StatsOptions o) {
  try {
    check_filter(o.filter);
    const MetricSpec* metric = find_metric(o.metric);
    if (!metric)
      throw std::invalid_argument("--metric: '" + o.metric + "' is not one of " + metric_names());
    std::vector<StatsRun> runs;
    std::string where;
    if (!o.source.postgres.empty()) {
      PgConnection db(o.source.postgres);
      check_fleet_schema(db);
      runs = fleet_stats_runs(db, o.filter, *metric);
      where = "fleet database";
    } else {
      const std::string data_dir = data_dir_of(o.source);
      HistoryIndex index(HistoryIndex::file_in(data_dir), SqliteDb::Mode::read_only);
      runs = index.stats_runs(o.filter, *metric);
      where = HistoryIndex::file_in(data_dir);
    }
    const StatsResult all = compute_stats(o.metric, runs);
    Json out = to_json(all);
    out["part_number"] = text(o.filter.part_number);
    out["source"] = where;
    std::map<std::string, std::vector<StatsRun>> per_station;
    if (o.by_station) {
      for (const auto& r : runs) per_station[r.station_id].push_back(r);
      Json by = Json::object();
      for (const auto& [station, rs] : per_station)
        by[station.empty() ? "(none)" : station] = to_json(compute_stats(o.metric, rs));
      out["by_station"] = by;
    }
    if (!o.html_path.empty()) {
      const std::string title =
          o.metric + (o.filter.part_number.empty() ? "" : " of part " + o.filter.part_number);
      write_file_atomically(o.html_path, trend_html(title, all, runs));
    }
    if (o.json) {
      std::cout << out.dump(1) << "\n";
      return 0;
    }
    print_stats(all, o.metric + " (" + where + ")");
    for (const auto& [station, rs] : per_station)
      print_stats(compute_stats(o.metric, rs), "station " + (station.empty() ? "(none)" : station));
    return 0;
  } catch (const std::exception& e) {
    return fail("stats", e);
  }
}

int outbox_command(const ResultsSource& source, bool json) {
  try {
    const std::string data_dir = data_dir_of(source);
    HistoryIndex index(HistoryIndex::file_in(data_dir), SqliteDb::Mode::read_only);
    const auto pending = index.pending();
    const Json sink = index.sink_status();
    if (json) {
      Json arr = Json::array();
      for (const auto& e : pending)
        arr.push_back({{"run_uuid", e.run_uuid},
                       {"run_id", e.run_id},
                       {"queued_utc", e.queued_utc},
                       {"attempts", e.attempts},
                       {"last_attempt_utc", text(e.last_attempt_utc)},
                       {"next_attempt_utc", text(e.next_attempt_utc)},
                       {"last_error", text(e.last_error)}});
      std::cout << Json({{"pending", arr}, {"sink", sink}}).dump(1) << "\n";
      return 0;
    }
    std::printf("%zu run(s) pending\n", pending.size());
    for (const auto& e : pending)
      std::printf("  %s  %s  queued %s  attempts %d%s%s\n", e.run_id.c_str(), e.run_uuid.c_str(),
                  e.queued_utc.c_str(), e.attempts,
                  e.next_attempt_utc.empty() ? "" : ("  next " + e.next_attempt_utc).c_str(),
                  e.last_error.empty() ? "" : ("\n    last error: " + e.last_error).c_str());
    if (!sink.is_null() && sink.contains("delivered"))
      std::printf(
          "sink: %lld delivered, last success %s, last error %s\n",
          static_cast<long long>(sink["delivered"].get<std::int64_t>()),
          sink["last_success_utc"].is_null() ? "never"
                                             : sink["last_success_utc"].get<std::string>().c_str(),
          sink["last_error"].is_null() ? "none" : sink["last_error"].get<std::string>().c_str());
    return 0;
  } catch (const std::exception& e) {
    return fail("outbox", e);
  }
}

int db_migrate_command(const ResultsSource& source) {
  try {
    PgConnection db(conninfo_of(source));
    const auto [from, to] = migrate(db);
    if (from == to)
      std::printf("fleet database schema is at version %d (nothing to do)\n", to);
    else
      std::printf("fleet database schema migrated from version %d to %d\n", from, to);
    return 0;
  } catch (const std::exception& e) {
    return fail("db migrate", e);
  }
}

}  // namespace sweepbench::daemon::results
