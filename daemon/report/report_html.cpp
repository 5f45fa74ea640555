// report.html (daemon/report/report.h report_html): a self-contained page drawn from
// report.json alone: the verdict, the run's facts, per step its verdicts, cross-axis coupling,
// timing and counters, the Bode panels with the limits (daemon/report/svg_plots.h) and each
// step's scalogram.
#include <algorithm>
#include <cctype>
#include <cstdint>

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
  auto pct_db = [](const Json& pct, const Json& db) {
    if (!pct.is_number()) return std::string("n/a");
    return fmt("%.3g %%", pct.get<double>()) +
           (db.is_number() ? fmt(" (%.1f dB)", db.get<double>()) : std::string());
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
          cell = a.value("resolved", false)
                     ? pct_db(a["ratio_pct"], a["ratio_db"])
                     : "&lt; " + fmt("%.3g %%", a["bound_pct"].get<double>()) + " (noise)";
      h += "<td>" + cell + "</td>";
    }
    const Json& max = c["max"];
    h += "<td>" +
         (max.is_object() ? pct_db(max["ratio_pct"], max["ratio_db"]) + " at " +
                                fmt("%.4g Hz", max["f_hz"].get<double>())
                          : std::string("below the noise")) +
         "</td><td>" + fmt("%.3g %%", c.value("noise_floor_pct", 0.0)) + "</td><td>" +
         escape_html(c.value("statement", "")) + "</td></tr>";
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

// The run's facts: ids, the unit, times, the bench, the sweep and amplitude asked, versions.
std::string run_table(const Json& r) {
  std::string h = "<h2>Run</h2><table>";
  auto row = [&](const std::string& k, const std::string& v) {
    h += "<tr><th>" + escape_html(k) + "</th><td>" + escape_html(v) + "</td></tr>";
  };
  row("run id", r["run_id"]);
  row("unit", r["unit"]["part_number"].get<std::string>() + " s/n " +
                  r["unit"]["serial_number"].get<std::string>());
  row("started (UTC)", r["started_utc"]);
  row("wall time", fmt("%.1f s", r["wall_s"]));
  row("bench", r["bench"]);
  row("sweep", r["test"]["sweep"].dump());
  row("amplitude", r["test"]["amplitude"].dump());
  row("software version", r["software_version"]);
  row("config hash", r["config_hash"]);
  h += "</table>\n";
  return h;
}

// Steps by axis, and by number too when there are several (two steps may share an axis).
std::string step_name(const Json& r, std::size_t k, const Json& st) {
  const bool several = r["steps"].size() > 1;
  const std::string axis = "axis " + escape_html(st["axis"]);
  return several ? "step " + std::to_string(k + 1) + ": " + axis : axis;
}

// One step's section: its verdicts, coupling, timing and sample counts.
std::string step_section(std::string name, const Json& st) {
  name[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(name[0])));
  std::string h = "<h2>" + name + " (sign " + std::to_string(st["sign"].get<int>()) + ")</h2>\n";
  if (!st.value("analysed", false)) return h + "<p>Not analysed.</p>\n";
  h += "<table><tr><th>limit</th><th>result</th><th>margin</th><th></th></tr>";
  for (const auto& v : st["verdicts"])
    h += "<tr><td>" + escape_html(v["limit"]) + "</td><td>" +
         (v["pass"].get<bool>() ? "pass" : "FAIL") + "</td><td>" +
         (v["evaluated"].get<bool>() ? fmt("%.4g", v["margin"]) : "n/a") + "</td><td>" +
         escape_html(v["text"]) + "</td></tr>";
  h += "</table>\n" + coupling_html(st) + timing_html(st) + "<p class=\"counters\">Samples: IMU " +
       std::to_string(st["imu_samples"].get<std::uint64_t>()) + ", ADC " +
       std::to_string(st["adc_samples"].get<std::uint64_t>()) + "; counters " +
       escape_html(st["counters"].dump()) + "</p>\n";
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
       report_detail::svg_panel(r, "mag_db", "magnitude, dB", marks.mag) + "\n";
  h += "<h2>Bode phase</h2>\n" +
       report_detail::svg_panel(r, "phase_deg", "phase, deg", marks.phase) + "\n";
  k = 0;
  for (const auto& st : r["steps"]) {
    h += scalogram_section(step_name(r, k, st), k, st);
    ++k;
  }
  h += "</body></html>\n";
  return h;
}

}  // namespace sweepbench::daemon
