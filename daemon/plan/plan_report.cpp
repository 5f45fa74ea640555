// plan_to_json() and plan_text(): the planner's result for files and for people.
#include <cmath>
#include <cstdio>

#include "daemon/plan/plan_command.h"

namespace sweepbench::daemon::plan {

namespace {

using Json = nlohmann::json;

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

// A finite number, or null (an infinite fraction: no tolerance to divide by).
Json number(double v) {
  return std::isfinite(v) ? Json(v) : Json(nullptr);
}

Json limit_json(const LimitPrediction& p) {
  return {{"limit", p.limit},
          {"unit", p.unit},
          {"f_hz", p.f_hz ? Json(*p.f_hz) : Json(nullptr)},
          {"measured", number(p.measured)},
          {"sigma", number(p.sigma)},
          {"spread", p.spread ? number(*p.spread) : Json(nullptr)},
          {"readings", p.readings},
          {"margin", number(p.margin)},
          {"outcome", p.outcome},
          {"tolerance", number(p.tolerance)},
          {"tolerance_basis", p.tolerance_basis},
          {"fraction", number(p.fraction)},
          {"error_vs_truth", p.error ? number(*p.error) : Json(nullptr)},
          {"ok", p.ok}};
}

Json candidate_json(const Candidate& c) {
  Json limits = Json::array(), validity = Json::array();
  for (const auto& p : c.limits) limits.push_back(limit_json(p));
  for (const auto& v : c.validity)
    validity.push_back({{"check", v.check},
                        {"ok", v.ok},
                        {"evaluated", v.evaluated},
                        {"measured", number(v.measured)},
                        {"limit", number(v.limit)},
                        {"unit", v.unit}});
  return {{"duration_s", c.duration_s}, {"table_s", c.table_s}, {"recordings", c.recordings},
          {"analysed", c.analysed},     {"problem", c.problem}, {"meets", c.meets},
          {"why_not", c.why_not},       {"limits", limits},     {"validity", validity}};
}

Json proposal_json(const PlanResult& r, const PlanInputs& in) {
  if (!r.proposal) return nullptr;
  const Candidate& c = r.candidates[*r.proposal];
  Json sweep = in.test.source.value("sweep", Json::object());
  sweep["duration_s"] = c.duration_s;
  return {{"duration_s", c.duration_s},
          {"table_s", c.table_s},
          {"test_duration_s", in.test.sweep.duration_s},
          {"saves_table_s", r.candidates.front().table_s - c.table_s},
          {"sweep", sweep}};
}

std::string limit_line(const LimitPrediction& p) {
  std::string s = "    " + p.limit;
  s.resize(std::max<std::size_t>(s.size(), 28), ' ');
  s += p.f_hz ? fmt("at %-9.4g Hz ", *p.f_hz) : std::string(17, ' ');
  s += "sigma " + fmt("%-10.3g", p.sigma) + p.unit + "  tolerance " + fmt("%-8.4g", p.tolerance) +
       p.unit + " (" + p.tolerance_basis + ")  fraction " +
       (std::isfinite(p.fraction) ? fmt("%.3g", p.fraction) : std::string("inf")) + "  " +
       p.outcome;
  if (p.spread) s += "  spread " + fmt("%.3g", *p.spread);
  if (p.error) s += "  error vs model " + fmt("%+.3g", *p.error) + " " + p.unit;
  return s + "\n";
}

}  // namespace

Json plan_to_json(const PlanResult& r, const PlanInputs& in, const PlanArgs& a) {
  Json candidates = Json::array();
  for (const auto& c : r.candidates) candidates.push_back(candidate_json(c));
  return {{"test", a.test_path},
          {"test_name", in.test.name},
          {"bench", a.bench_path},
          {"unit_model", a.unit_model_path},
          {"max_sigma_fraction", r.options.max_sigma_fraction},
          {"validity_headroom", r.options.validity_headroom},
          {"min_duration_s", r.options.min_duration_s},
          {"recordings", r.options.recordings},
          {"seed", r.seed},
          {"candidates", candidates},
          {"proposal", proposal_json(r, in)},
          {"assumptions", r.assumptions}};
}

std::string plan_text(const PlanResult& r, const PlanInputs& in) {
  std::string s = "plan for test " + in.test.name + ": sweep " +
                  fmt("%g", in.test.sweep.f_start_hz) + "-" + fmt("%g", in.test.sweep.f_end_hz) +
                  " Hz, " + fmt("%g", in.test.sweep.duration_s) +
                  " s; each limit's sigma at most " + fmt("%g", r.options.max_sigma_fraction) +
                  " of its tolerance\n";
  for (const auto& c : r.candidates) {
    s += fmt("  sweep %8.3f s", c.duration_s) + fmt(", table %8.3f s: ", c.table_s) +
         (c.meets ? "meets" : "does not meet") + "\n";
    if (!c.analysed) s += "    not analysed: " + c.problem + "\n";
    for (const auto& p : c.limits) s += limit_line(p);
    for (const auto& w : c.why_not) s += "    - " + w + "\n";
  }
  if (r.proposal) {
    const Candidate& c = r.candidates[*r.proposal];
    s += "proposal: sweep.duration_s " + fmt("%g", c.duration_s) + " s (table " +
         fmt("%.3f", c.table_s) + " s instead of " + fmt("%.3f", r.candidates.front().table_s) +
         " s)\n";
  } else {
    s += "proposal: none: not even the test's own duration meets the spec\n";
  }
  s += "assumptions:\n";
  for (const auto& a : r.assumptions) s += "  - " + a + "\n";
  return s;
}

}  // namespace sweepbench::daemon::plan
