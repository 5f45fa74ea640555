// report.json: the run's facts, the test, every step's results and verdicts, the run's verdict
// (daemon/report/report.h report_json), and its text layout (report_json_text).
#include <algorithm>

#include "daemon/report/report.h"

namespace sweepbench::daemon {

namespace {

using Json = nlohmann::json;

// One limit's verdict: outcome and its numbers (null when not evaluated), the worst point of a
// many-point limit (masks, peaking, coupling).
Json verdict_json(const LimitVerdict& lv) {
  const auto number = [&](double x) { return lv.evaluated ? Json(x) : Json(nullptr); };
  Json v = {{"limit", lv.limit},
            {"outcome", to_string(lv.outcome)},
            {"pass", lv.pass},
            {"evaluated", lv.evaluated},
            {"measured", number(lv.measured)},
            {"bound", number(lv.bound)},
            {"margin", number(lv.margin)},
            {"sigma", number(lv.sigma)},
            {"guard_sigma", lv.guard_sigma},
            {"text", lv.text}};
  if (lv.worst)
    v["worst"] = {{"f_hz", lv.worst->f_hz},     {"value", lv.worst->value},
                  {"bound", lv.worst->bound},   {"margin", lv.worst->margin},
                  {"sigma", lv.worst->sigma},   {"points_judged", lv.points_judged}};
  return v;
}

Json validity_json(const ValidityCheck& c) {
  return {{"check", c.check},
          {"ok", c.ok},
          {"evaluated", c.evaluated},
          {"measured", c.evaluated ? Json(c.measured) : Json(nullptr)},
          {"limit", c.limit},
          {"unit", c.unit},
          {"f_hz", c.f_hz ? Json(*c.f_hz) : Json(nullptr)},
          {"text", c.text}};
}

// {"axes": [{"axis", "samples", "bias_dps", "bias_sigma_dps", "sd_dps",
//   "noise_density_dps_per_rthz", "noise_density_sigma_dps_per_rthz", "band_hz", "stuck"}],
//  "problem"}; null when the step had no rest.
Json rest_json(const StepReport& st) {
  if (st.rest.empty() && st.rest_problem.empty()) return nullptr;
  Json axes = Json::array();
  for (const auto& a : st.rest)
    axes.push_back({{"axis", axis_name(a.axis)},
                    {"samples", a.noise.samples},
                    {"bias_dps", a.noise.bias},
                    {"bias_sigma_dps", a.noise.bias_sigma},
                    {"sd_dps", a.noise.sd},
                    {"noise_density_dps_per_rthz", a.noise.noise_density},
                    {"noise_density_sigma_dps_per_rthz", a.noise.noise_density_sigma},
                    {"band_hz", {a.noise.band_f_lo_hz, a.noise.band_f_hi_hz}},
                    {"stuck", a.noise.stuck}});
  return {{"axes", axes},
          {"problem", st.rest_problem.empty() ? Json(nullptr) : Json(st.rest_problem)}};
}

Json step_json(const StepReport& st) {
  Json s;
  s["axis"] = axis_name(st.step.axis);
  s["sign"] = st.step.sign;
  s["dir"] = st.dir;
  s["stream"] = st.stream;
  s["analysed"] = st.analysed;
  s["imu_samples"] = st.imu_samples;
  s["adc_samples"] = st.adc_samples;
  s["counters"] = st.counters;
  s["verdict"] = step_verdict(st);  // "error" when not analysed
  s["rest"] = rest_json(st);
  s["swept"] = st.swept;
  if (!st.analysed) return s;
  // Why the verdict is not "pass": the failed checks, then the limits that were not passed.
  Json why = Json::array();
  for (const auto& c : st.validity)
    if (!c.ok) why.push_back(c.text);
  for (const auto& lv : st.verdicts)
    if (lv.outcome != LimitOutcome::pass) why.push_back(lv.text);
  s["verdict_reasons"] = why;
  Json v = Json::array();
  for (const auto& lv : st.verdicts) v.push_back(verdict_json(lv));
  s["verdicts"] = v;
  Json checks = Json::array();
  for (const auto& c : st.validity) checks.push_back(validity_json(c));
  s["validity"] = checks;
  if (!st.swept) return s;
  // The same fields as `sweepbench analyze` (points, bandwidth_hz, ...).
  s.update(result_to_json(st.result));
  s["time_source"] = {{"reference", st.time_source_reference},
                      {"response", st.time_source_response}};
  s["notes"] = st.notes;
  Json coupling = Json::object();
  for (const auto& c : st.coupling) coupling[c.axis] = coupling_to_json(c);
  s["coupling"] = coupling;
  return s;
}

// dump(1)'s layout, except that an array holding no object or array is written on one line:
// the scalogram's rows stay one line each (a 200 x 60 picture is 80 KB, not 160 KB).
void write_json(const Json& j, int depth, std::string& out) {
  const auto indent = [&](int d) { out.append(static_cast<std::size_t>(d), ' '); };
  if (j.is_object() && !j.empty()) {
    out += "{\n";
    bool first = true;
    for (auto it = j.begin(); it != j.end(); ++it) {
      if (!first) out += ",\n";
      first = false;
      indent(depth + 1);
      out += Json(it.key()).dump() + ": ";
      write_json(it.value(), depth + 1, out);
    }
    out += "\n";
    indent(depth);
    out += "}";
  } else if (j.is_array() &&
             std::any_of(j.begin(), j.end(), [](const Json& e) { return e.is_structured(); })) {
    out += "[\n";
    for (std::size_t i = 0; i < j.size(); ++i) {
      if (i > 0) out += ",\n";
      indent(depth + 1);
      write_json(j[i], depth + 1, out);
    }
    out += "\n";
    indent(depth);
    out += "]";
  } else {
    out += j.dump();
  }
}

}  // namespace

Json report_json(const RunFacts& facts, const TestConfig& test,
                 const std::vector<StepReport>& steps) {
  Json j;
  j["run_id"] = facts.run_id;
  j["state"] = facts.state;
  j["reason"] = facts.reason;
  j["started_utc"] = facts.started_utc;
  j["wall_s"] = facts.wall_s;
  j["bench"] = facts.bench_name;
  j["config_hash"] = facts.config_hash;
  j["software_version"] = SWEEPBENCH_VERSION;
  j["traceability"] = traceability_json(facts.traceability);
  j["unit"] = {{"serial_number", test.serial_number},
               {"part_number", test.part_number},
               {"firmware", test.firmware.empty() ? Json(nullptr) : Json(test.firmware)},
               {"revision", test.revision.empty() ? Json(nullptr) : Json(test.revision)}};
  j["test"] = {{"name", test.name},
               {"sweep", test.source["sweep"]},
               {"amplitude", test.source["amplitude"]},
               {"analysis",
                {{"f_min_hz", test.analysis.f_min_hz},
                 {"f_max_hz", test.analysis.f_max_hz},
                 {"points", test.analysis.points}}},
               {"limits", test.source["limits"]}};
  Json arr = Json::array();
  for (const auto& st : steps) arr.push_back(step_json(st));
  j["steps"] = arr;
  j["verdict"] = run_verdict(facts.state, steps);
  Json summary = {{"verdict", j["verdict"]}, {"state", facts.state}, {"reason", facts.reason}};
  // Why the verdict is not "pass", every step's reasons ("axis x: ..." when several).
  Json reasons = Json::array();
  for (const auto& st : arr)
    for (const auto& why : st.value("verdict_reasons", Json::array()))
      reasons.push_back(arr.size() > 1 ? "axis " + st["axis"].get<std::string>() + ": " +
                                             why.get<std::string>()
                                       : why.get<std::string>());
  summary["verdict_reasons"] = reasons;
  if (!arr.empty() && arr[0].value("analysed", false) && arr[0].value("swept", true)) {
    summary["bandwidth_hz"] = arr[0]["bandwidth_hz"];
    summary["phase_at_bandwidth_deg"] = arr[0]["phase_at_bandwidth_deg"];
  }
  j["summary"] = summary;
  return j;
}

std::string report_json_text(const Json& report) {
  std::string out;
  write_json(report, 0, out);
  return out + "\n";
}

}  // namespace sweepbench::daemon
