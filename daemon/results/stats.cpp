#include "daemon/results/stats.h"

#include <algorithm>
#include <cmath>
#include <map>

namespace sweepbench::daemon::results {

const MetricSpec* find_metric(const std::string& name) {
  for (const auto& m : kMetrics)
    if (name == m.name) return &m;
  return nullptr;
}

std::string metric_names() {
  std::string out;
  for (const auto& m : kMetrics) out += (out.empty() ? "" : ", ") + std::string(m.name);
  return out;
}

StatsResult compute_stats(const std::string& metric, std::vector<StatsRun> runs) {
  StatsResult s;
  s.metric = metric;
  std::sort(runs.begin(), runs.end(), [](const StatsRun& a, const StatsRun& b) {
    return a.started_utc != b.started_utc ? a.started_utc < b.started_utc : a.run_id < b.run_id;
  });
  s.runs = static_cast<int>(runs.size());
  std::vector<double> values;
  for (const auto& r : runs) {
    values.insert(values.end(), r.values.begin(), r.values.end());
    s.missing += r.missing;
  }
  s.count = static_cast<int>(values.size());
  if (!values.empty()) {
    double sum = 0;
    for (double v : values) sum += v;
    s.mean = sum / static_cast<double>(values.size());
    s.min = *std::min_element(values.begin(), values.end());
    s.max = *std::max_element(values.begin(), values.end());
  }
  if (values.size() >= 2) {
    double ss = 0;
    for (double v : values) ss += (v - *s.mean) * (v - *s.mean);
    s.sd = std::sqrt(ss / static_cast<double>(values.size() - 1));
  }
  if (!runs.empty()) {
    s.lsl = runs.back().lsl;
    s.usl = runs.back().usl;
    for (const auto& r : runs) s.limits_vary |= r.lsl != s.lsl || r.usl != s.usl;
  }
  if (s.sd && *s.sd > 0 && (s.lsl || s.usl)) {
    double cpk = INFINITY;
    if (s.usl) cpk = std::min(cpk, (*s.usl - *s.mean) / (3 * *s.sd));
    if (s.lsl) cpk = std::min(cpk, (*s.mean - *s.lsl) / (3 * *s.sd));
    s.cpk = cpk;
  }
  // Each unit's first and last run (runs are in time order).
  std::map<std::string, std::pair<const StatsRun*, const StatsRun*>> units;
  for (const auto& r : runs) {
    auto [it, fresh] = units.try_emplace(r.serial_number, &r, &r);
    if (!fresh) it->second.second = &r;
  }
  s.units = static_cast<int>(units.size());
  if (s.units > 0) {
    int first_pass = 0, last_pass = 0;
    for (const auto& [serial, fl] : units) {
      first_pass += fl.first->verdict == "pass";
      last_pass += fl.second->verdict == "pass";
    }
    const double n = s.units;
    s.yield = last_pass / n;
    s.first_pass_yield = first_pass / n;
    s.retests_per_unit = (s.runs - s.units) / n;
  }
  return s;
}

nlohmann::json to_json(const StatsResult& s) {
  const auto num = [](const std::optional<double>& x) {
    return x && std::isfinite(*x) ? nlohmann::json(*x) : nlohmann::json(nullptr);
  };
  return {{"count", s.count},
          {"metric", s.metric},
          {"mean", num(s.mean)},
          {"sd", num(s.sd)},
          {"min", num(s.min)},
          {"max", num(s.max)},
          {"lsl", num(s.lsl)},
          {"usl", num(s.usl)},
          {"cpk", num(s.cpk)},
          {"limits_vary", s.limits_vary},
          {"missing", s.missing},
          {"runs", s.runs},
          {"units", s.units},
          {"yield", num(s.yield)},
          {"first_pass_yield", num(s.first_pass_yield)},
          {"retests_per_unit", num(s.retests_per_unit)}};
}

}  // namespace sweepbench::daemon::results
