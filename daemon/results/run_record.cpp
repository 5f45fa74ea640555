#include "daemon/results/run_record.h"

#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace sweepbench::daemon::results {

namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

// Strict reading of the fields used; errors "<source>: <path>: <problem>".
class Fields {
 public:
  explicit Fields(std::string source) : source_(std::move(source)) {}
  [[noreturn]] void fail(const std::string& path, const std::string& problem) const {
    throw std::runtime_error(source_ + ": " + (path.empty() ? "" : path + ": ") + problem);
  }
  static std::string at(const std::string& path, const char* key) {
    return path.empty() ? key : path + "." + key;
  }
  // nullptr when absent or null.
  static const Json* get(const Json& obj, const char* key) {
    const auto it = obj.find(key);
    return it == obj.end() || it->is_null() ? nullptr : &*it;
  }
  const Json& object(const Json& v, const std::string& path) const {
    if (!v.is_object()) fail(path, "not an object");
    return v;
  }
  std::string text(const Json& obj, const char* key, const std::string& path,
                   bool required = false) const {
    const Json* v = get(obj, key);
    if (!v) {
      if (required) fail(at(path, key), "missing");
      return "";
    }
    if (!v->is_string()) fail(at(path, key), "not a string");
    return v->get<std::string>();
  }
  std::optional<double> number(const Json& obj, const char* key, const std::string& path) const {
    const Json* v = get(obj, key);
    if (!v) return std::nullopt;
    if (!v->is_number()) fail(at(path, key), "not a number or null");
    const double x = v->get<double>();
    if (!std::isfinite(x)) fail(at(path, key), "not finite");
    return x;
  }
  std::int64_t integer(const Json& obj, const char* key, const std::string& path,
                       std::int64_t fallback) const {
    const Json* v = get(obj, key);
    if (!v) return fallback;
    if (!v->is_number_integer()) fail(at(path, key), "not an integer");
    return v->get<std::int64_t>();
  }
  bool boolean(const Json& obj, const char* key, const std::string& path) const {
    const Json* v = get(obj, key);
    if (!v) return false;
    if (!v->is_boolean()) fail(at(path, key), "not true or false");
    return v->get<bool>();
  }
  const Json& array(const Json& obj, const char* key, const std::string& path) const {
    static const Json empty = Json::array();
    const Json* v = get(obj, key);
    if (!v) return empty;
    if (!v->is_array()) fail(at(path, key), "not an array");
    return *v;
  }
  std::vector<double> numbers(const Json& obj, const char* key, const std::string& path) const {
    std::vector<double> out;
    const Json& a = array(obj, key, path);
    for (std::size_t i = 0; i < a.size(); ++i) {
      if (a[i].is_null()) {
        out.push_back(std::nan(""));
        continue;
      }
      if (!a[i].is_number()) fail(at(path, key) + "[" + std::to_string(i) + "]", "not a number");
      out.push_back(a[i].get<double>());
    }
    return out;
  }

  const std::string& source() const { return source_; }

 private:
  std::string source_;
};

Json load(const fs::path& file) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error(file.string() + ": cannot read");
  try {
    return Json::parse(in);
  } catch (const Json::exception& e) {
    throw std::runtime_error(file.string() + ": not valid JSON: " + e.what());
  }
}

LimitRecord limit_from(const Fields& f, const Json& v, const std::string& path) {
  f.object(v, path);
  LimitRecord l;
  l.limit = f.text(v, "limit", path, true);
  l.outcome = f.text(v, "outcome", path);
  l.measured = f.number(v, "measured", path);
  l.bound = f.number(v, "bound", path);
  l.margin = f.number(v, "margin", path);
  l.sigma = f.number(v, "sigma", path);
  return l;
}

// report.json points[] (objects) or the payload's arrays.
BodePoints points_from_report(const Fields& f, const Json& step, const std::string& path) {
  BodePoints p;
  const Json& a = f.array(step, "points", path);
  for (std::size_t i = 0; i < a.size(); ++i) {
    const std::string pp = path + ".points[" + std::to_string(i) + "]";
    f.object(a[i], pp);
    const auto need = [&](const char* key) {
      const auto x = f.number(a[i], key, pp);
      if (!x) f.fail(Fields::at(pp, key), "missing");
      return *x;
    };
    const auto maybe = [&](const char* key) { return f.number(a[i], key, pp).value_or(NAN); };
    p.f_hz.push_back(need("f_hz"));
    p.mag_db.push_back(need("mag_db"));
    p.phase_deg.push_back(need("phase_deg"));
    p.mag_sigma_db.push_back(maybe("mag_sigma_db"));
    p.phase_sigma_deg.push_back(maybe("phase_sigma_deg"));
  }
  return p;
}

void set_min_margin(StepRecord& s) {
  for (const auto& l : s.limits)
    if (l.margin && (!s.min_margin || *l.margin < *s.min_margin)) s.min_margin = l.margin;
}

// The fields a step has in report.json and in a record alike: axis, sign, verdict, the
// summary numbers and the judged limits ("verdicts").
StepRecord step_fields(const Fields& f, const Json& v, const std::string& path, int index) {
  StepRecord s;
  s.index = index;
  s.axis = f.text(v, "axis", path);
  s.sign = static_cast<int>(f.integer(v, "sign", path, 1));
  s.verdict = f.text(v, "verdict", path);
  s.analysed = f.boolean(v, "analysed", path);
  s.bandwidth_hz = f.number(v, "bandwidth_hz", path);
  s.phase_at_bandwidth_deg = f.number(v, "phase_at_bandwidth_deg", path);
  s.low_frequency_gain_db = f.number(v, "low_frequency_gain_db", path);
  const Json& verdicts = f.array(v, "verdicts", path);
  for (std::size_t i = 0; i < verdicts.size(); ++i)
    s.limits.push_back(limit_from(f, verdicts[i], path + ".verdicts[" + std::to_string(i) + "]"));
  return s;
}

StepRecord step_from_report(const Fields& f, const Json& v, const std::string& path, int index) {
  f.object(v, path);
  StepRecord s = step_fields(f, v, path, index);
  s.points = points_from_report(f, v, path);
  set_min_margin(s);
  return s;
}

// The test's name and limits from a test.json, where the report has none (a short report).
void fill_from_test_json(RunRecord& r, const fs::path& file, bool with_unit) {
  if (!fs::exists(file)) return;
  const Json t = load(file);
  const Fields f(file.string());
  if (!t.is_object()) return;
  if (r.test_name.empty()) r.test_name = f.text(t, "name", "");
  if (const Json* u = Fields::get(t, "unit"); with_unit && u && u->is_object()) {
    if (r.serial_number.empty()) r.serial_number = f.text(*u, "serial_number", "unit");
    if (r.part_number.empty()) r.part_number = f.text(*u, "part_number", "unit");
  }
  if (const Json* l = Fields::get(t, "limits"); l && l->is_object() && r.limits.empty())
    r.limits = *l;
}

// A short report (interrupted, or a fault before any analysis) has no unit or traceability:
// the unit and test from test.json, the UUID from the first config.json that has one.
void fill_from_run_files(RunRecord& r) {
  const fs::path dir(r.run_dir);
  fill_from_test_json(r, dir / "test.json", true);
  if (!r.run_uuid.empty()) return;
  std::vector<fs::path> configs{dir / "config.json"};
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.is_directory() && e.path().filename().string().rfind("step", 0) == 0)
      configs.push_back(e.path() / "config.json");
  for (const auto& c : configs) {
    if (!fs::exists(c)) continue;
    const Json j = load(c);
    if (j.is_object()) r.run_uuid = Fields(c.string()).text(j, "run_uuid", "");
    if (!r.run_uuid.empty()) return;
  }
}

// One unit of a several-unit run: its own report (units[i] of the run's report.json at `path`).
// The run's config.json is not asked for a UUID (the run's is not the unit's: the fleet database
// keys each unit's result by its own); the run's test.json gives a short unit report its test.
RunRecord read_unit_record(const Fields& f, const Json& entry, const std::string& path,
                           const fs::path& run_dir, const std::string& run_id) {
  f.object(entry, path);
  const std::string serial = f.text(entry, "serial_number", path, true);
  const std::string position = f.text(entry, "position", path);
  std::string report = f.text(entry, "report", path);
  if (report.empty()) report = "units/" + serial + "/report.json";
  const fs::path rel(report);
  if (rel.is_absolute() || std::find(rel.begin(), rel.end(), fs::path("..")) != rel.end())
    f.fail(Fields::at(path, "report"), "'" + report + "' is not a path inside the run directory");
  const fs::path file = run_dir / rel;
  if (!fs::exists(file))
    throw std::runtime_error(file.string() + ": no such file (the report of unit " + serial + ", " +
                             f.source() + " " + path + ")");
  RunRecord r = run_record_from_report(load(file), "", file.string());
  r.run_dir = file.parent_path().string();
  if (r.run_id != run_id + "/" + serial)
    Fields(file.string())
        .fail("run_id", "'" + r.run_id + "' is not '" + run_id + "/" + serial + "' (" + f.source() +
                            " " + path + ")");
  if (r.serial_number.empty()) r.serial_number = serial;
  if (r.position.empty()) r.position = position;
  fill_from_test_json(r, run_dir / "test.json", false);
  return r;
}

void read_traceability(const Fields& f, const Json& t, RunRecord& r) {
  f.object(t, "traceability");
  r.run_uuid = f.text(t, "run_uuid", "traceability");
  r.station_id = f.text(t, "station_id", "traceability");
  r.fixture_id = f.text(t, "fixture_id", "traceability");
  if (const Json* h = Fields::get(t, "config_hashes")) {
    f.object(*h, "traceability.config_hashes");
    r.bench_config_hash = f.text(*h, "bench", "traceability.config_hashes");
    r.test_config_hash = f.text(*h, "test", "traceability.config_hashes");
  }
  if (const Json* s = Fields::get(t, "software")) {
    f.object(*s, "traceability.software");
    r.build_id = f.text(*s, "build_id", "traceability.software");
  }
}

}  // namespace

std::string started_utc_from_run_id(const std::string& run_id) {
  // yyyymmddThhmmssZ
  if (run_id.size() < 16 || run_id[8] != 'T' || run_id[15] != 'Z') return "";
  for (int i : {0, 1, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12, 13, 14})
    if (run_id[static_cast<std::size_t>(i)] < '0' || run_id[static_cast<std::size_t>(i)] > '9')
      return "";
  return run_id.substr(0, 4) + "-" + run_id.substr(4, 2) + "-" + run_id.substr(6, 2) + "T" +
         run_id.substr(9, 2) + ":" + run_id.substr(11, 2) + ":" + run_id.substr(13, 2) + "Z";
}

std::optional<double> parse_utc_seconds(const std::string& text) {
  std::tm tm{};
  int y = 0, mo = 0, d = 0, h = 0, mi = 0;
  double s = 0;
  char z = 0;
  int used = 0;
  if (std::sscanf(text.c_str(), "%4d-%2d-%2dT%2d:%2d:%lf%c%n", &y, &mo, &d, &h, &mi, &s, &z,
                  &used) == 7) {
    if (z != 'Z' || static_cast<std::size_t>(used) != text.size()) return std::nullopt;
  } else if (std::sscanf(text.c_str(), "%4d-%2d-%2d%n", &y, &mo, &d, &used) == 3 &&
             static_cast<std::size_t>(used) == text.size()) {
    h = mi = 0;
    s = 0;
  } else {
    return std::nullopt;
  }
  if (mo < 1 || mo > 12 || d < 1 || d > 31 || h > 23 || mi > 59 || s < 0 || s >= 61)
    return std::nullopt;
  tm.tm_year = y - 1900;
  tm.tm_mon = mo - 1;
  tm.tm_mday = d;
  tm.tm_hour = h;
  tm.tm_min = mi;
  const double whole = std::floor(s);
  tm.tm_sec = static_cast<int>(whole);
  return static_cast<double>(timegm(&tm)) + (s - whole);
}

std::string utc_text(double epoch_s) {
  const auto t = static_cast<std::time_t>(std::floor(epoch_s));
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

RunRecord run_record_from_report(const Json& report, const std::string& run_dir,
                                 const std::string& source) {
  const Fields f(source);
  f.object(report, "");
  RunRecord r;
  r.run_dir = run_dir;
  r.run_id = f.text(report, "run_id", "", true);
  r.state = f.text(report, "state", "");
  r.verdict = f.text(report, "verdict", "");
  r.reason = f.text(report, "reason", "");
  r.bench = f.text(report, "bench", "");
  r.software_version = f.text(report, "software_version", "");
  r.started_utc = f.text(report, "started_utc", "");
  if (r.started_utc.empty()) r.started_utc = started_utc_from_run_id(r.run_id);
  if (!r.started_utc.empty() && !parse_utc_seconds(r.started_utc))
    f.fail("started_utc", "not a UTC time YYYY-MM-DDTHH:MM:SSZ");
  r.wall_s = f.number(report, "wall_s", "");
  if (r.wall_s && !r.started_utc.empty())
    r.ended_utc = utc_text(*parse_utc_seconds(r.started_utc) + *r.wall_s);
  if (const Json* t = Fields::get(report, "traceability")) read_traceability(f, *t, r);
  if (const Json* u = Fields::get(report, "unit")) {
    f.object(*u, "unit");
    r.serial_number = f.text(*u, "serial_number", "unit");
    r.part_number = f.text(*u, "part_number", "unit");
    r.position = f.text(*u, "position", "unit");
  }
  if (const Json* t = Fields::get(report, "test")) {
    f.object(*t, "test");
    r.test_name = f.text(*t, "name", "test");
    if (const Json* l = Fields::get(*t, "limits")) r.limits = f.object(*l, "test.limits");
  }
  const Json& steps = f.array(report, "steps", "");
  for (std::size_t i = 0; i < steps.size(); ++i)
    r.steps.push_back(
        step_from_report(f, steps[i], "steps[" + std::to_string(i) + "]", static_cast<int>(i) + 1));
  if (!run_dir.empty()) fill_from_run_files(r);
  if (r.serial_number.empty()) {  // the id is <time>-<serial>[-k]
    const auto dash = r.run_id.find('-');
    if (dash != std::string::npos) r.serial_number = r.run_id.substr(dash + 1);
  }
  return r;
}

RunRecord read_run_record(const std::string& run_dir) {
  const fs::path file = fs::path(run_dir) / "report.json";
  if (!fs::exists(file)) throw std::runtime_error(file.string() + ": no such file");
  return run_record_from_report(load(file), run_dir, file.string());
}

RunDirResults read_run_results(const std::string& run_dir) {
  const fs::path file = fs::path(run_dir) / "report.json";
  if (!fs::exists(file)) throw std::runtime_error(file.string() + ": no such file");
  const Json report = load(file);
  RunDirResults out;
  const Json* units = report.is_object() ? Fields::get(report, "units") : nullptr;
  if (!units) {
    out.records.push_back(run_record_from_report(report, run_dir, file.string()));
    return out;
  }
  const Fields f(file.string());
  const std::string run_id = f.text(report, "run_id", "", true);
  if (!units->is_array()) f.fail("units", "not an array");
  if (units->empty()) f.fail("units", "empty (a several-unit run has at least one unit)");
  for (std::size_t i = 0; i < units->size(); ++i) {
    try {
      out.records.push_back(
          read_unit_record(f, (*units)[i], "units[" + std::to_string(i) + "]", run_dir, run_id));
    } catch (const std::exception& e) {
      out.errors.push_back(e.what());
    }
  }
  return out;
}

Json to_json(const RunRecord& r) {
  const auto num = [](const std::optional<double>& x) { return x ? Json(*x) : Json(nullptr); };
  const auto arr = [](const std::vector<double>& v) {
    Json a = Json::array();
    for (double x : v) a.push_back(std::isfinite(x) ? Json(x) : Json(nullptr));
    return a;
  };
  Json steps = Json::array();
  for (const auto& s : r.steps) {
    Json limits = Json::array();
    for (const auto& l : s.limits)
      limits.push_back({{"limit", l.limit},
                        {"outcome", l.outcome},
                        {"measured", num(l.measured)},
                        {"bound", num(l.bound)},
                        {"margin", num(l.margin)},
                        {"sigma", num(l.sigma)}});
    steps.push_back({{"index", s.index},
                     {"axis", s.axis},
                     {"sign", s.sign},
                     {"verdict", s.verdict},
                     {"analysed", s.analysed},
                     {"bandwidth_hz", num(s.bandwidth_hz)},
                     {"phase_at_bandwidth_deg", num(s.phase_at_bandwidth_deg)},
                     {"low_frequency_gain_db", num(s.low_frequency_gain_db)},
                     {"verdicts", limits},
                     {"bode",
                      {{"f_hz", arr(s.points.f_hz)},
                       {"mag_db", arr(s.points.mag_db)},
                       {"phase_deg", arr(s.points.phase_deg)},
                       {"mag_sigma_db", arr(s.points.mag_sigma_db)},
                       {"phase_sigma_deg", arr(s.points.phase_sigma_deg)}}}});
  }
  return {{"run_id", r.run_id},
          {"run_uuid", r.run_uuid},
          {"run_dir", r.run_dir},
          {"bench", r.bench},
          {"station_id", r.station_id},
          {"fixture_id", r.fixture_id},
          {"serial_number", r.serial_number},
          {"part_number", r.part_number},
          {"position", r.position},
          {"test_name", r.test_name},
          {"bench_config_hash", r.bench_config_hash},
          {"test_config_hash", r.test_config_hash},
          {"started_utc", r.started_utc},
          {"ended_utc", r.ended_utc},
          {"wall_s", num(r.wall_s)},
          {"state", r.state},
          {"verdict", r.verdict},
          {"reason", r.reason},
          {"software_version", r.software_version},
          {"build_id", r.build_id},
          {"limits", r.limits},
          {"steps", steps}};
}

RunRecord run_record_from_json(const Json& j, const std::string& source) {
  const Fields f(source);
  f.object(j, "");
  RunRecord r;
  r.run_id = f.text(j, "run_id", "", true);
  r.run_uuid = f.text(j, "run_uuid", "", true);
  for (auto [key, out] : {std::pair{"run_dir", &r.run_dir},
                          {"bench", &r.bench},
                          {"station_id", &r.station_id},
                          {"fixture_id", &r.fixture_id},
                          {"serial_number", &r.serial_number},
                          {"part_number", &r.part_number},
                          {"position", &r.position},
                          {"test_name", &r.test_name},
                          {"bench_config_hash", &r.bench_config_hash},
                          {"test_config_hash", &r.test_config_hash},
                          {"started_utc", &r.started_utc},
                          {"ended_utc", &r.ended_utc},
                          {"state", &r.state},
                          {"verdict", &r.verdict},
                          {"reason", &r.reason},
                          {"software_version", &r.software_version},
                          {"build_id", &r.build_id}})
    *out = f.text(j, key, "");
  r.wall_s = f.number(j, "wall_s", "");
  if (const Json* l = Fields::get(j, "limits")) r.limits = f.object(*l, "limits");
  const Json& steps = f.array(j, "steps", "");
  for (std::size_t i = 0; i < steps.size(); ++i) {
    const std::string path = "steps[" + std::to_string(i) + "]";
    const Json& v = f.object(steps[i], path);
    StepRecord s = step_fields(
        f, v, path,
        static_cast<int>(f.integer(v, "index", path, static_cast<std::int64_t>(i) + 1)));
    if (const Json* b = Fields::get(v, "bode")) {
      const std::string bp = path + ".bode";
      f.object(*b, bp);
      s.points = {f.numbers(*b, "f_hz", bp), f.numbers(*b, "mag_db", bp),
                  f.numbers(*b, "phase_deg", bp), f.numbers(*b, "mag_sigma_db", bp),
                  f.numbers(*b, "phase_sigma_deg", bp)};
      const std::size_t n = s.points.f_hz.size();
      for (const auto* a : {&s.points.mag_db, &s.points.phase_deg, &s.points.mag_sigma_db,
                            &s.points.phase_sigma_deg})
        if (a->size() != n) f.fail(bp, "arrays of different lengths");
    }
    set_min_margin(s);
    r.steps.push_back(std::move(s));
  }
  return r;
}

}  // namespace sweepbench::daemon::results
