// report.html (daemon/report/report.h report_html): a self-contained page drawn from
// report.json alone: the verdict, the run's facts, its traceability, per step its verdicts,
// cross-axis coupling, timing and counters, the Bode panels with the limits
// (daemon/report/svg_plots.h) and each step's scalogram. Every fact is a labelled row in words
// and units: no JSON, no "inf" or "nan" reaches the page.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <string>

#include "daemon/report/report.h"
#include "daemon/report/report_text.h"
#include "daemon/report/svg_plots.h"

namespace sweepbench::daemon {

namespace {

using Json = nlohmann::json;
using report_detail::escape_html;
using report_detail::fmt;
using report_detail::kScalogramRangeDb;
using report_detail::Mark;

// x through format, or "n/a" when it is not a finite number.
std::string number_text(const Json& x, const char* format) {
  if (!x.is_number()) return "n/a";
  const double v = x.get<double>();
  return std::isfinite(v) ? fmt(format, v) : std::string("n/a");
}

// A scalar as words: numbers as they are (integers without a point), strings escaped.
std::string scalar_text(const Json& v) {
  if (v.is_string()) return escape_html(v.get<std::string>());
  if (v.is_boolean()) return v.get<bool>() ? "yes" : "no";
  if (v.is_number_integer()) return v.dump();
  if (v.is_number()) return number_text(v, "%g");
  if (v.is_null()) return "n/a";
  return "";
}

// A snake_case key as words ("lost_samples" -> "lost samples").
std::string words(std::string key) {
  std::replace(key.begin(), key.end(), '_', ' ');
  return escape_html(key);
}

// The string at key, or fallback when it is absent or not a string.
std::string text_at(const Json& j, const char* key, const std::string& fallback = "n/a") {
  if (!j.is_object() || !j.contains(key) || !j[key].is_string()) return fallback;
  return j[key].get<std::string>();
}

// The step's timing facts (docs/timing.md): per stream its time basis, fitted rate with its
// 1-sigma, drift against the nominal rate, and the phase sigma the clocks leave at the bandwidth.
std::string timing_html(const Json& st) {
  if (!st.contains("streams")) return "";
  std::string h =
      "<table><tr><th>stream</th><th>time basis</th><th>fitted rate</th>"
      "<th>drift</th><th>timestamp jitter</th><th>clock offset sigma</th></tr>";
  for (const char* name : {"reference", "response"}) {
    if (!st["streams"].contains(name)) continue;
    const Json& s = st["streams"][name];
    const double rate = s.value("rate_hz", 0.0);
    const Json pu = s.value("clock_period_uncertainty_s", Json());
    const Json drift = s.value("drift_ppm", Json());
    std::string rate_text = fmt("%.6f Hz", rate);
    if (pu.is_number() && s.value("period_s", 0.0) > 0.0)
      rate_text += fmt(" &plusmn; %.2g ppm", pu.get<double>() / s["period_s"].get<double>() * 1e6);
    h += "<tr><td>" + std::string(name) + "</td><td>" + escape_html(s.value("time_basis", "")) +
         "</td><td>" + rate_text + "</td><td>" +
         (drift.is_number() ? fmt("%+.2f ppm", drift.get<double>()) : std::string("n/a")) +
         "</td><td>" + fmt("%.3g s", s.value("timestamp_jitter_s", 0.0)) + "</td><td>" +
         fmt("%.3g s", s.value("clock_offset_uncertainty_s", 0.0)) + "</td></tr>";
  }
  h += "</table>\n";
  const Json sigma = st.value("timing_phase_sigma_at_bandwidth_deg", Json());
  if (sigma.is_number())
    h += "<p>Phase sigma the clock models leave at the bandwidth: " +
         fmt("%.2g deg", sigma.get<double>()) +
         (st.value("time_source", Json::object()).value("response", "") == "strobe"
              ? std::string(" (strobe time basis).")
              : std::string(" (statistical only: an arrival time basis also carries the "
                            "run-to-run change of the least latency, docs/timing.md).")) +
         "</p>\n";
  return h;
}

// The step's cross-axis coupling (report.json "coupling"): per cross axis the ratio to the table
// rate at the gain limits' frequencies, the maximum over the band, the noise floor.
std::string coupling_html(const Json& st) {
  const Json coupling = st.value("coupling", Json::object());
  if (!coupling.is_object() || coupling.empty()) return "";
  // A ratio that is 0 or not finite resolves nothing: it is said as what bounds it.
  auto below_noise = [](const Json& bound_pct) {
    if (!bound_pct.is_number() || !std::isfinite(bound_pct.get<double>()))
      return std::string("below the noise floor");
    if (bound_pct.get<double>() <= 0.0) return std::string("no signal (0 %)");
    return "below the noise floor (&lt; " + fmt("%.3g %%", bound_pct.get<double>()) + ")";
  };
  auto pct_db = [&](const Json& pct, const Json& db, const Json& bound_pct) {
    if (!pct.is_number() || !std::isfinite(pct.get<double>()) || pct.get<double>() <= 0.0)
      return below_noise(bound_pct);
    const bool db_ok = db.is_number() && std::isfinite(db.get<double>());
    return fmt("%.3g %%", pct.get<double>()) +
           (db_ok ? fmt(" (%.1f dB)", db.get<double>()) : std::string());
  };
  std::vector<double> at_f;
  for (const auto& [axis, c] : coupling.items())
    for (const auto& a : c.value("at", Json::array())) {
      const double f = a["f_hz"];
      if (std::find(at_f.begin(), at_f.end(), f) == at_f.end()) at_f.push_back(f);
    }
  std::string h = "<p>Cross-axis coupling, relative to the table rate:</p><table><tr><th>axis</th>";
  for (double f : at_f) h += "<th>at " + fmt("%g", f) + " Hz</th>";
  h += "<th>max over the band</th><th>noise floor (median)</th><th></th></tr>";
  for (const auto& [axis, c] : coupling.items()) {
    h += "<tr><td>" + escape_html(axis) + "</td>";
    for (double f : at_f) {
      std::string cell = "n/a";
      for (const auto& a : c.value("at", Json::array()))
        if (a["f_hz"].get<double>() == f && a["ratio_pct"].is_number())
          cell = a.value("resolved", false) ? pct_db(a["ratio_pct"], a["ratio_db"], a["bound_pct"])
                                            : below_noise(a["bound_pct"]);
      h += "<td>" + cell + "</td>";
    }
    const Json& max = c["max"];
    const Json bound = c.value("bound_pct", Json());
    const bool max_resolved = max.is_object() && max["ratio_pct"].is_number() &&
                              std::isfinite(max["ratio_pct"].get<double>()) &&
                              max["ratio_pct"].get<double>() > 0.0;
    h += "<td>" +
         (max_resolved ? pct_db(max["ratio_pct"], max["ratio_db"], bound) + " at " +
                             number_text(max["f_hz"], "%.4g Hz")
                       : below_noise(bound)) +
         "</td><td>" + number_text(c.value("noise_floor_pct", Json()), "%.3g %%") + "</td><td>" +
         // A "max" of exactly 0 (no signal at all) has a statement in -inf dB: said in words.
         (max.is_object() && !max_resolved ? "no coupling resolved over the band"
                                           : escape_html(c.value("statement", ""))) +
         "</td></tr>";
  }
  return h + "</table>\n";
}

// The test's limits (report.json test.limits) as marks on the magnitude and the phase panels.
struct LimitMarks {
  std::vector<Mark> mag;
  std::vector<Mark> phase;
};

LimitMarks limit_marks(const Json& lim) {
  LimitMarks marks;
  if (lim.contains("min_bandwidth_hz")) {
    const double f = lim["min_bandwidth_hz"];
    marks.mag.push_back({Mark::vertical, f, 0, 0, "min bandwidth " + fmt("%g", f) + " Hz"});
    marks.phase.push_back({Mark::vertical, f, 0, 0, "min bandwidth"});
  }
  if (lim.contains("phase_at_bandwidth_deg")) {
    const Json& p = lim["phase_at_bandwidth_deg"];
    for (const char* k : {"min", "max"})
      if (p.contains(k)) {
        const double y = p[k];
        marks.phase.push_back(
            {Mark::horizontal, 0, y, y,
             std::string("phase at bandwidth ") + k + " " + fmt("%g", y) + " deg"});
      }
  }
  for (const auto& g : lim.value("gains", Json::array())) {
    const double m = g["mag_db"], t = g["tolerance_db"];
    marks.mag.push_back({Mark::point_band, g["f_hz"], m - t, m + t,
                         "gain " + fmt("%g", m) + " +- " + fmt("%g", t) + " dB at " +
                             fmt("%g", g["f_hz"].get<double>()) + " Hz"});
  }
  return marks;
}

// From the doctype to the verdict, coloured by it, and why the run ended when it did not finish.
std::string page_head(const Json& r) {
  const std::string verdict = r["verdict"];
  const char* colour = verdict == "pass" ? "#2ca02c" : verdict == "fail" ? "#d62728" : "#ff7f0e";
  std::string h =
      "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>sweepbench " +
      escape_html(r["run_id"]) +
      "</title><style>body{font-family:sans-serif;margin:2em;max-width:60em}"
      "table{border-collapse:collapse;margin:0.4em 0}"
      "td,th{border:1px solid #ccc;padding:2px 8px;text-align:left}"
      "td,.counters{overflow-wrap:anywhere}"
      ".verdict{font-size:2em;font-weight:bold;color:" +
      colour + "}</style></head><body>\n";
  h += "<h1>Acceptance test " + escape_html(r["test"]["name"]) + "</h1>\n";
  h += "<p class=\"verdict\">" + escape_html(verdict) + "</p>\n";
  if (!r["reason"].get<std::string>().empty())
    h += "<p>Run ended " + escape_html(r["state"]) + ": " + escape_html(r["reason"]) + "</p>\n";
  return h;
}

// "logarithmic, 2 - 40 Hz in 4 s, pre-roll 1 s, post-roll 0.5 s" from the test's sweep.
std::string sweep_text(const Json& sw) {
  if (!sw.is_object()) return "n/a";
  const std::string law = text_at(sw, "law", "");
  std::string t = law == "log" ? "logarithmic" : law == "linear" ? "linear" : escape_html(law);
  t += ", " + number_text(sw.value("f_start_hz", Json()), "%g") + " - " +
       number_text(sw.value("f_end_hz", Json()), "%g Hz") + " in " +
       number_text(sw.value("duration_s", Json()), "%g s");
  if (sw.contains("preroll_s") || sw.contains("postroll_s")) {
    if (sw.contains("preroll_s")) t += ", pre-roll " + number_text(sw["preroll_s"], "%g s");
    if (sw.contains("postroll_s")) t += ", post-roll " + number_text(sw["postroll_s"], "%g s");
  } else {
    t += ", pre-roll and post-roll as the test config defaults them";
  }
  return t;
}

std::string amplitude_text(const Json& a) {
  if (!a.is_object()) return "n/a";
  return number_text(a.value("value", Json()), "%g") + " " + escape_html(text_at(a, "unit", ""));
}

std::string analysis_text(const Json& a) {
  if (!a.is_object()) return "n/a";
  return number_text(a.value("f_min_hz", Json()), "%g") + " - " +
         number_text(a.value("f_max_hz", Json()), "%g Hz") + ", " +
         scalar_text(a.value("points", Json())) + " points";
}

// A table of labelled rows; values are HTML already.
struct Rows {
  std::string html = "<table>";
  void add(const std::string& label, const std::string& value_html) {
    html += "<tr><th>" + escape_html(label) + "</th><td>" + value_html + "</td></tr>";
  }
  std::string done() { return html + "</table>\n"; }
};

// The run's facts: ids, the unit, times, the bench, the sweep and amplitude asked, versions.
std::string run_table(const Json& r) {
  Rows rows;
  const Json unit = r.value("unit", Json::object());
  const Json test = r.value("test", Json::object());
  rows.add("Run id", escape_html(text_at(r, "run_id")));
  std::string unit_text = escape_html(text_at(unit, "part_number")) + " s/n " +
                          escape_html(text_at(unit, "serial_number"));
  for (const char* k : {"firmware", "revision"})
    if (unit.contains(k) && unit[k].is_string())
      unit_text += ", " + std::string(k) + " " + escape_html(unit[k].get<std::string>());
  rows.add("Unit", unit_text);
  rows.add("Started (UTC)", escape_html(text_at(r, "started_utc")));
  rows.add("Wall time", number_text(r.value("wall_s", Json()), "%.1f s"));
  rows.add("Bench", escape_html(text_at(r, "bench")));
  rows.add("Sweep", sweep_text(test.value("sweep", Json())));
  rows.add("Amplitude", amplitude_text(test.value("amplitude", Json())));
  rows.add("Analysed band", analysis_text(test.value("analysis", Json())));
  rows.add("Software version", escape_html(text_at(r, "software_version")));
  rows.add("Test config hash", escape_html(text_at(r, "config_hash")));
  return "<h2>Run</h2>" + rows.done();
}

// report.json "traceability" (daemon/report/traceability.h) as labelled rows and the
// calibrations as a table.
std::string traceability_section(const Json& r) {
  const Json t = r.value("traceability", Json());
  if (!t.is_object()) return "<h2>Traceability</h2>\n<p>Not recorded in this report.</p>\n";
  const auto given = [](const Json& j, const char* k) {
    return j.contains(k) && j[k].is_string() ? escape_html(j[k].get<std::string>())
                                             : std::string("not configured");
  };
  Rows rows;
  rows.add("Run UUID", escape_html(text_at(t, "run_uuid")));
  rows.add("Run date (UTC)", escape_html(text_at(t, "run_date_utc")));
  rows.add("Station", given(t, "station_id"));
  rows.add("Fixture", given(t, "fixture_id"));
  const Json op = t.value("operator", Json::object());
  std::string who = op.value("user", Json()).is_string()
                        ? escape_html(op["user"].get<std::string>())
                        : std::string("no user name");
  who += op.value("uid", Json()).is_number_integer() ? " (uid " + op["uid"].dump() + ")"
                                                     : std::string(" (not over the socket)");
  if (op.value("stated", Json()).is_string())
    who += "; stated: " + escape_html(op["stated"].get<std::string>());
  rows.add("Operator", who);
  const Json sw = t.value("software", Json::object());
  rows.add("Software",
           escape_html(text_at(sw, "version")) + ", build " + escape_html(text_at(sw, "build_id")));
  const Json hashes = t.value("config_hashes", Json::object());
  rows.add("Bench config hash", escape_html(text_at(hashes, "bench")));
  rows.add("Test config hash", escape_html(text_at(hashes, "test")));
  const Json ov = t.value("override", Json());
  if (ov.is_object() && ov.contains("expired_calibration")) {
    const Json& e = ov["expired_calibration"];
    std::string text =
        "run with expired calibrations, reason: " + escape_html(text_at(e, "reason"));
    std::string which;
    for (const auto& c : e.value("expired", Json::array()))
      which += (which.empty() ? "" : ", ") + escape_html(text_at(c, "item")) + " s/n " +
               escape_html(text_at(c, "serial_number")) + " (due " +
               escape_html(text_at(c, "due")) + ")";
    text += which.empty() ? "; none was expired on the run date" : "; expired: " + which;
    rows.add("Override", text);
  } else {
    rows.add("Override", "none");
  }
  std::string h = "<h2>Traceability</h2>" + rows.done();
  const Json cal = t.value("calibrations", Json::array());
  if (!cal.is_array() || cal.empty())
    return h + "<p>Calibrations of the reference chain: none configured.</p>\n";
  h += "<p>Calibrations of the reference chain on the run date:</p><table><tr><th>item</th>"
       "<th>serial number</th><th>certificate</th><th>calibrated on</th><th>due</th>"
       "<th>status</th></tr>";
  for (const auto& c : cal)
    h += "<tr><td>" + escape_html(text_at(c, "item")) + "</td><td>" +
         escape_html(text_at(c, "serial_number")) + "</td><td>" +
         escape_html(text_at(c, "certificate", "none")) + "</td><td>" +
         escape_html(text_at(c, "calibrated_on", "not given")) + "</td><td>" +
         escape_html(text_at(c, "due")) + "</td><td>" +
         (c.value("expired", false) ? "EXPIRED" : "valid") + "</td></tr>";
  return h + "</table>\n";
}

// The driver counters of a step as a table: device, counter, value (nested objects flattened
// with dotted names).
std::string counters_table(const Json& counters) {
  if (!counters.is_object() || counters.empty()) return "<p>Driver counters: none recorded.</p>\n";
  std::string rows;
  const auto add = [&](const std::string& device, const std::string& name, const Json& v,
                       const auto& self) -> void {
    if (v.is_object()) {
      for (const auto& [k, sub] : v.items())
        self(device, name.empty() ? k : name + "." + k, sub, self);
      return;
    }
    if (v.is_array()) {
      rows += "<tr><td>" + escape_html(device) + "</td><td>" + words(name) + "</td><td>" +
              std::to_string(v.size()) + " entries</td></tr>";
      return;
    }
    rows += "<tr><td>" + escape_html(device) + "</td><td>" + words(name) + "</td><td>" +
            scalar_text(v) + "</td></tr>";
  };
  for (const auto& [device, v] : counters.items()) add(device, "", v, add);
  return "<p>Driver counters:</p><table class=\"counters\"><tr><th>device</th><th>counter</th>"
         "<th>value</th></tr>" +
         rows + "</table>\n";
}

// The unit a limit's margin is in, from its name (verdict.h), as a printf format suffix.
std::string margin_unit(const std::string& limit) {
  if (limit.rfind("min_bandwidth_hz", 0) == 0) return " Hz";
  if (limit.rfind("phase_at_bandwidth", 0) == 0) return " deg";
  if (limit.rfind("gains", 0) == 0) return " dB";
  if (limit.rfind("max_cross_coupling_pct", 0) == 0) return " %%";  // a printf format
  return "";
}

// Steps by axis, and by number too when there are several (two steps may share an axis).
std::string step_name(const Json& r, std::size_t k, const Json& st) {
  const bool several = r["steps"].size() > 1;
  const std::string axis = "axis " + escape_html(st["axis"]);
  return several ? "step " + std::to_string(k + 1) + ": " + axis : axis;
}

// The measurement's own checks (validity.h): a row each, "INVALID" where one failed.
std::string validity_html(const Json& st) {
  if (!st.contains("validity") || !st["validity"].is_array() || st["validity"].empty()) return "";
  std::string h = "<h3>Validity of the measurement</h3>\n<table><tr><th>check</th><th>result"
                  "</th><th>measured</th><th>limit</th><th></th></tr>";
  for (const auto& c : st["validity"]) {
    const std::string unit = " " + escape_html(text_at(c, "unit", ""));
    h += "<tr><td>" + escape_html(text_at(c, "check", "")) + "</td><td>" +
         (c.value("ok", false) ? "valid" : "INVALID") + "</td><td>" +
         (c.value("evaluated", false) ? number_text(c.value("measured", Json()), "%.4g") + unit
                                      : std::string("n/a")) +
         "</td><td>" + number_text(c.value("limit", Json()), "%.4g") + unit + "</td><td>" +
         escape_html(text_at(c, "text", "")) + "</td></tr>";
  }
  return h + "</table>\n";
}

// The unit at rest before the sweep: bias and noise density per axis.
std::string rest_html(const Json& st) {
  if (!st.contains("rest") || !st["rest"].is_object()) return "";
  const Json& rest = st["rest"];
  std::string h = "<h3>The unit at rest</h3>\n";
  if (rest.contains("problem") && rest["problem"].is_string())
    h += "<p>" + escape_html(rest["problem"]) + "</p>\n";
  if (!rest.contains("axes") || !rest["axes"].is_array() || rest["axes"].empty()) return h;
  h += "<table><tr><th>axis</th><th>bias</th><th>noise density</th><th>band</th><th>samples"
       "</th><th></th></tr>";
  for (const auto& a : rest["axes"]) {
    const Json& band = a.contains("band_hz") ? a["band_hz"] : Json();
    h += "<tr><td>" + escape_html(text_at(a, "axis", "")) + "</td><td>" +
         number_text(a.value("bias_dps", Json()), "%+.4g deg/s") + " &plusmn; " +
         number_text(a.value("bias_sigma_dps", Json()), "%.2g") + "</td><td>" +
         number_text(a.value("noise_density_dps_per_rthz", Json()), "%.4g deg/s/&radic;Hz") +
         "</td><td>" +
         (band.is_array() && band.size() == 2
              ? number_text(band[0], "%.3g") + "-" + number_text(band[1], "%.4g Hz")
              : std::string("n/a")) +
         "</td><td>" + scalar_text(a.value("samples", Json())) + "</td><td>" +
         (a.value("stuck", false) ? "STUCK: every sample the same" : "") + "</td></tr>";
  }
  return h + "</table>\n";
}

// The step's bands: what the test asked for, what the sweep in the data covered (the points
// outside it are rejected, and a limit there is not evaluated), and where the valid points lie.
std::string band_html(const Json& st) {
  auto band = [&](const char* key) {
    const Json b = st.value(key, Json());
    if (!b.is_array() || b.size() != 2 || !b[0].is_number() || !b[1].is_number()) return std::string("n/a");
    return fmt("%.4g", b[0].get<double>()) + "-" + fmt("%.4g", b[1].get<double>()) + " Hz";
  };
  return "<p class=\"bands\">Band requested " + band("requested_band_hz") + ", swept " +
         band("swept_band_hz") + ", covered " + band("covered_band_hz") + ", valid points " +
         band("valid_band_hz") + "; the Bode plots shade +-2 sigma around each curve.</p>\n";
}

// One step's section: its verdicts, coupling, timing and sample counts.
std::string step_section(std::string name, const Json& st) {
  name[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(name[0])));
  std::string h = "<h2>" + name + " (sign " + std::to_string(st["sign"].get<int>()) + ")</h2>\n";
  if (!st.value("analysed", false))
    return h + "<p>Not analysed.</p>\n" + counters_table(st.value("counters", Json()));
  h += "<table><tr><th>limit</th><th>result</th><th>margin</th><th></th></tr>";
  for (const auto& v : st["verdicts"]) {
    const std::string limit = v["limit"];
    // The outcome in words where report.json has one (verdict.h: pass, fail, indeterminate,
    // not_evaluated), else from "pass".
    const std::string outcome = text_at(v, "outcome", v.value("pass", false) ? "pass" : "fail");
    h += "<tr><td>" + escape_html(limit) + "</td><td>" +
         (outcome == "pass"   ? std::string("pass")
          : outcome == "fail" ? std::string("FAIL")
                              : words(outcome)) +
         "</td><td>" +
         (v["evaluated"].get<bool>()
              ? number_text(v["margin"], ("%.4g" + margin_unit(limit)).c_str())
              : "n/a") +
         "</td><td>" + escape_html(v["text"]) + "</td></tr>";
  }
  h += "</table>\n" + rest_html(st);
  if (!st.value("swept", true))
    return h + "<p>Sweep skipped: the unit failed at rest.</p>\n" +
           counters_table(st.value("counters", Json()));
  h += band_html(st) + validity_html(st) + coupling_html(st) + timing_html(st) +
       "<p>Samples recorded: IMU " +
       scalar_text(st.value("imu_samples", Json())) + ", ADC " +
       scalar_text(st.value("adc_samples", Json())) + "</p>\n" +
       counters_table(st.value("counters", Json()));
  return h;
}

// The step's scalogram with its caption, or "" when the step has none (svg_plots.h).
std::string scalogram_section(const std::string& name, std::size_t k, const Json& st) {
  const std::string picture =
      report_detail::svg_scalogram(st, "scalogram-scale-" + std::to_string(k));
  if (picture.empty()) return "";
  const Json& sc = st["scalogram"];
  return "<h2>Scalogram, " + name + "</h2>\n<p>|W(t, f)| of the " +
         escape_html(sc.value("quantity", "response")) +
         " (complex Morlet, w0 = " + fmt("%g", sc.value("w0", 0.0)) + ", " +
         std::to_string(sc["t_s"].size()) + " x " + std::to_string(sc["f_hz"].size()) +
         " cells), " + fmt("%g", kScalogramRangeDb) +
         " dB of colour below the largest cell; dotted: where the Bode points were read.</p>\n" +
         picture + "\n";
}

}  // namespace

std::string report_html(const Json& r) {
  const LimitMarks marks = limit_marks(r["test"]["limits"]);
  std::string h = page_head(r);
  h += run_table(r);
  std::size_t k = 0;
  for (const auto& st : r["steps"]) {
    h += step_section(step_name(r, k, st), st);
    ++k;
  }
  h += "<h2>Bode magnitude</h2>\n" +
       report_detail::svg_panel(r, "mag_db", "magnitude, dB", marks.mag,
                                 report_detail::mask_drawing(r, "mag_db")) + "\n";
  h += "<h2>Bode phase</h2>\n" +
       report_detail::svg_panel(r, "phase_deg", "phase, deg", marks.phase,
                                 report_detail::mask_drawing(r, "phase_deg")) + "\n";
  k = 0;
  for (const auto& st : r["steps"]) {
    h += scalogram_section(step_name(r, k, st), k, st);
    ++k;
  }
  // The record of who, where and with what last: the results come first on screen.
  h += traceability_section(r);
  h += "</body></html>\n";
  return h;
}

}  // namespace sweepbench::daemon
