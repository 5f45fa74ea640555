#include "daemon/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>

namespace sweepbench::daemon {

namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

std::string fmt(const char* format, double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, x);
  return buf;
}

std::string escape_html(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

// One Bode panel: log-f x axis, linear y; curves per step, horizontal/vertical limit marks.
struct Mark {
  enum Kind { vertical, horizontal, point_band } kind;
  double x = 0, y0 = 0, y1 = 0;
  std::string label;
};

std::string svg_panel(const Json& report, const char* key, const char* y_label,
                      const std::vector<Mark>& marks) {
  constexpr double W = 760, H = 280, L = 60, R = 20, T = 20, B = 40;
  double f_lo = report["test"]["analysis"]["f_min_hz"],
         f_hi = report["test"]["analysis"]["f_max_hz"];
  double y_lo = std::numeric_limits<double>::infinity(), y_hi = -y_lo;
  for (const auto& st : report["steps"])
    for (const auto& p : st.value("points", Json::array())) {
      y_lo = std::min(y_lo, p[key].get<double>());
      y_hi = std::max(y_hi, p[key].get<double>());
    }
  for (const auto& m : marks)
    if (m.kind != Mark::vertical) {
      y_lo = std::min(y_lo, m.y0);
      y_hi = std::max(y_hi, m.y1);
    }
  if (!std::isfinite(y_lo)) y_lo = -1, y_hi = 1;
  const double pad = std::max(1.0, 0.08 * (y_hi - y_lo));
  y_lo -= pad;
  y_hi += pad;
  auto X = [&](double f) { return L + (W - L - R) * std::log(f / f_lo) / std::log(f_hi / f_lo); };
  auto Y = [&](double y) { return T + (H - T - B) * (y_hi - y) / (y_hi - y_lo); };
  std::string s = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + fmt("%.0f", W) +
                  "\" height=\"" + fmt("%.0f", H) +
                  "\" font-family=\"sans-serif\" font-size=\"11\">";
  s += "<rect x=\"" + fmt("%.1f", L) + "\" y=\"" + fmt("%.1f", T) + "\" width=\"" +
       fmt("%.1f", W - L - R) + "\" height=\"" + fmt("%.1f", H - T - B) +
       "\" fill=\"none\" stroke=\"#888\"/>";
  // Decade and 1-2-5 grid lines with labels.
  for (double dec = std::pow(10, std::floor(std::log10(f_lo))); dec <= f_hi; dec *= 10)
    for (double m : {1.0, 2.0, 5.0}) {
      const double f = dec * m;
      if (f < f_lo || f > f_hi) continue;
      s += "<line x1=\"" + fmt("%.1f", X(f)) + "\" x2=\"" + fmt("%.1f", X(f)) + "\" y1=\"" +
           fmt("%.1f", T) + "\" y2=\"" + fmt("%.1f", H - B) + "\" stroke=\"#ddd\"/>";
      s += "<text x=\"" + fmt("%.1f", X(f)) + "\" y=\"" + fmt("%.1f", H - B + 14) +
           "\" text-anchor=\"middle\">" + fmt("%g", f) + "</text>";
    }
  const double step = std::pow(10, std::floor(std::log10((y_hi - y_lo) / 4)));
  for (double y = std::ceil(y_lo / step) * step; y <= y_hi; y += step) {
    s += "<line x1=\"" + fmt("%.1f", L) + "\" x2=\"" + fmt("%.1f", W - R) + "\" y1=\"" +
         fmt("%.1f", Y(y)) + "\" y2=\"" + fmt("%.1f", Y(y)) + "\" stroke=\"#eee\"/>";
    s += "<text x=\"" + fmt("%.1f", L - 4) + "\" y=\"" + fmt("%.1f", Y(y) + 4) +
         "\" text-anchor=\"end\">" + fmt("%g", y) + "</text>";
  }
  s += "<text x=\"" + fmt("%.1f", (L + W - R) / 2) + "\" y=\"" + fmt("%.1f", H - 6) +
       "\" text-anchor=\"middle\">frequency, Hz</text>";
  s += "<text x=\"14\" y=\"" + fmt("%.1f", (T + H - B) / 2) + "\" transform=\"rotate(-90 14 " +
       fmt("%.1f", (T + H - B) / 2) + ")\" text-anchor=\"middle\">" + y_label + "</text>";
  static const char* colours[] = {"#1f77b4", "#2ca02c", "#9467bd", "#8c564b"};
  int c = 0;
  for (const auto& st : report["steps"]) {
    std::string d;
    for (const auto& p : st.value("points", Json::array()))
      d += (d.empty() ? "M" : " L") + fmt("%.2f", X(p["f_hz"])) + "," + fmt("%.2f", Y(p[key]));
    if (!d.empty())
      s += "<path d=\"" + d + "\" fill=\"none\" stroke=\"" + colours[c % 4] +
           "\" stroke-width=\"1.5\"><title>axis " + st["axis"].get<std::string>() +
           "</title></path>";
    ++c;
  }
  for (const auto& m : marks) {
    if (m.kind == Mark::vertical) {
      if (m.x < f_lo || m.x > f_hi) continue;
      s += "<line x1=\"" + fmt("%.1f", X(m.x)) + "\" x2=\"" + fmt("%.1f", X(m.x)) + "\" y1=\"" +
           fmt("%.1f", T) + "\" y2=\"" + fmt("%.1f", H - B) +
           "\" stroke=\"#d62728\" stroke-dasharray=\"5,3\"/>";
      s += "<text x=\"" + fmt("%.1f", X(m.x) + 3) + "\" y=\"" + fmt("%.1f", T + 12) +
           "\" fill=\"#d62728\">" + escape_html(m.label) + "</text>";
    } else if (m.kind == Mark::horizontal) {
      s += "<line x1=\"" + fmt("%.1f", L) + "\" x2=\"" + fmt("%.1f", W - R) + "\" y1=\"" +
           fmt("%.1f", Y(m.y0)) + "\" y2=\"" + fmt("%.1f", Y(m.y0)) +
           "\" stroke=\"#d62728\" stroke-dasharray=\"5,3\"/>";
      s += "<text x=\"" + fmt("%.1f", W - R - 4) + "\" y=\"" + fmt("%.1f", Y(m.y0) - 3) +
           "\" fill=\"#d62728\" text-anchor=\"end\">" + escape_html(m.label) + "</text>";
    } else {  // an error bar: the tolerance band of a gain limit
      s += "<line x1=\"" + fmt("%.1f", X(m.x)) + "\" x2=\"" + fmt("%.1f", X(m.x)) + "\" y1=\"" +
           fmt("%.1f", Y(m.y0)) + "\" y2=\"" + fmt("%.1f", Y(m.y1)) +
           "\" stroke=\"#d62728\" stroke-width=\"3\"><title>" + escape_html(m.label) +
           "</title></line>";
    }
  }
  s += "</svg>";
  return s;
}

}  // namespace

std::vector<LimitVerdict> judge(const AcceptanceLimits& limits, const OfflineResult& result) {
  std::vector<LimitVerdict> out;
  const auto& s = result.summary;
  if (limits.min_bandwidth_hz) {
    LimitVerdict v;
    v.limit = "min_bandwidth_hz";
    if (s.bandwidth_hz) {
      v.evaluated = true;
      v.measured = *s.bandwidth_hz;
      v.margin = *s.bandwidth_hz - *limits.min_bandwidth_hz;
      v.pass = v.margin >= 0;
      v.text = "bandwidth " + fmt("%.3f", v.measured) + " Hz vs min " +
               fmt("%.3f", *limits.min_bandwidth_hz) + " Hz";
    } else {
      // Not reached inside the analysed band: it is above the band's top, which is above the
      // limit (test_config checks that), so the limit is met with at least that margin.
      v.evaluated = true;
      v.measured = s.valid_f_max_hz;
      v.margin = s.valid_f_max_hz - *limits.min_bandwidth_hz;
      v.pass = v.margin >= 0;
      v.text = "-3 dB not reached up to " + fmt("%.3f", s.valid_f_max_hz) + " Hz (min " +
               fmt("%.3f", *limits.min_bandwidth_hz) + " Hz)";
    }
    out.push_back(v);
  }
  if (limits.phase_at_bandwidth_min_deg || limits.phase_at_bandwidth_max_deg) {
    LimitVerdict v;
    v.limit = "phase_at_bandwidth_deg";
    if (s.phase_at_bandwidth_deg) {
      v.evaluated = true;
      v.measured = *s.phase_at_bandwidth_deg;
      double margin = std::numeric_limits<double>::infinity();
      if (limits.phase_at_bandwidth_min_deg)
        margin = std::min(margin, v.measured - *limits.phase_at_bandwidth_min_deg);
      if (limits.phase_at_bandwidth_max_deg)
        margin = std::min(margin, *limits.phase_at_bandwidth_max_deg - v.measured);
      v.margin = margin;
      v.pass = margin >= 0;
      v.text = "phase at bandwidth " + fmt("%.2f", v.measured) + " deg, range [" +
               (limits.phase_at_bandwidth_min_deg ? fmt("%.2f", *limits.phase_at_bandwidth_min_deg)
                                                  : "-inf") +
               ", " +
               (limits.phase_at_bandwidth_max_deg ? fmt("%.2f", *limits.phase_at_bandwidth_max_deg)
                                                  : "+inf") +
               "] deg";
    } else {
      v.text = "phase at bandwidth: -3 dB not reached in the analysed band, cannot be evaluated";
    }
    out.push_back(v);
  }
  for (std::size_t i = 0; i < limits.gains.size(); ++i) {
    const GainLimit& g = limits.gains[i];
    LimitVerdict v;
    v.limit = "gains[" + std::to_string(i) + "]";
    const GainAt* at = nullptr;
    for (const auto& a : result.at)
      if (std::abs(a.f_hz - g.f_hz) <= 1e-9 * g.f_hz) at = &a;
    if (at && at->in_band) {
      v.evaluated = true;
      v.measured = at->mag_db;
      v.margin = g.tolerance_db - std::abs(at->mag_db - g.mag_db);
      v.pass = v.margin >= 0;
      v.text = "gain at " + fmt("%g", g.f_hz) + " Hz " + fmt("%.3f", at->mag_db) + " dB vs " +
               fmt("%.3f", g.mag_db) + " +- " + fmt("%.3f", g.tolerance_db) + " dB";
    } else {
      v.text = "gain at " + fmt("%g", g.f_hz) + " Hz: no valid points there, cannot be evaluated";
    }
    out.push_back(v);
  }
  return out;
}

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
  j["unit"] = {{"serial_number", test.serial_number}, {"part_number", test.part_number}};
  j["test"] = {{"name", test.name},
               {"sweep", test.source["sweep"]},
               {"amplitude", test.source["amplitude"]},
               {"analysis",
                {{"f_min_hz", test.analysis.f_min_hz},
                 {"f_max_hz", test.analysis.f_max_hz},
                 {"points", test.analysis.points}}},
               {"limits", test.source["limits"]}};
  bool all_pass = facts.state == "done" && !steps.empty();
  Json arr = Json::array();
  for (const auto& st : steps) {
    Json s;
    s["axis"] = axis_name(st.step.axis);
    s["sign"] = st.step.sign;
    s["dir"] = st.dir;
    s["analysed"] = st.analysed;
    s["imu_samples"] = st.imu_samples;
    s["adc_samples"] = st.adc_samples;
    s["counters"] = st.counters;
    if (st.analysed) {
      // The same fields as `sweepbench analyze` (points, bandwidth_hz, ...), then the verdicts.
      s.update(result_to_json(st.result));
      s["time_source"] = {{"reference", st.time_source_reference},
                          {"response", st.time_source_response}};
      s["notes"] = st.notes;
      Json v = Json::array();
      for (const auto& lv : st.verdicts) {
        v.push_back({{"limit", lv.limit},
                     {"pass", lv.pass},
                     {"evaluated", lv.evaluated},
                     {"measured", lv.measured},
                     {"margin", lv.margin},
                     {"text", lv.text}});
        all_pass = all_pass && lv.pass;
      }
      s["verdicts"] = v;
    } else {
      all_pass = false;
    }
    arr.push_back(s);
  }
  j["steps"] = arr;
  // A run that did not finish, or a step without results, has no verdict to give.
  bool all_analysed = !steps.empty();
  for (const auto& st : steps) all_analysed = all_analysed && st.analysed;
  j["verdict"] = facts.state != "done" || !all_analysed ? "error" : all_pass ? "pass" : "fail";
  Json summary = {{"verdict", j["verdict"]}, {"state", facts.state}, {"reason", facts.reason}};
  if (!arr.empty() && arr[0].value("analysed", false)) {
    summary["bandwidth_hz"] = arr[0]["bandwidth_hz"];
    summary["phase_at_bandwidth_deg"] = arr[0]["phase_at_bandwidth_deg"];
  }
  j["summary"] = summary;
  return j;
}

std::string report_html(const Json& r) {
  std::vector<Mark> mag_marks, phase_marks;
  const Json& lim = r["test"]["limits"];
  if (lim.contains("min_bandwidth_hz")) {
    const double f = lim["min_bandwidth_hz"];
    mag_marks.push_back({Mark::vertical, f, 0, 0, "min bandwidth " + fmt("%g", f) + " Hz"});
    phase_marks.push_back({Mark::vertical, f, 0, 0, "min bandwidth"});
  }
  if (lim.contains("phase_at_bandwidth_deg")) {
    const Json& p = lim["phase_at_bandwidth_deg"];
    for (const char* k : {"min", "max"})
      if (p.contains(k)) {
        const double y = p[k];
        phase_marks.push_back(
            {Mark::horizontal, 0, y, y,
             std::string("phase at bandwidth ") + k + " " + fmt("%g", y) + " deg"});
      }
  }
  for (const auto& g : lim.value("gains", Json::array())) {
    const double m = g["mag_db"], t = g["tolerance_db"];
    mag_marks.push_back({Mark::point_band, g["f_hz"], m - t, m + t,
                         "gain " + fmt("%g", m) + " +- " + fmt("%g", t) + " dB at " +
                             fmt("%g", g["f_hz"].get<double>()) + " Hz"});
  }
  const std::string verdict = r["verdict"];
  const char* colour = verdict == "pass" ? "#2ca02c" : verdict == "fail" ? "#d62728" : "#ff7f0e";
  std::string h =
      "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>sweepbench " +
      escape_html(r["run_id"]) +
      "</title><style>body{font-family:sans-serif;margin:2em;max-width:60em}"
      "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 8px;text-align:left}"
      ".verdict{font-size:2em;font-weight:bold;color:" +
      colour + "}</style></head><body>\n";
  h += "<h1>Acceptance test " + escape_html(r["test"]["name"]) + "</h1>\n";
  h += "<p class=\"verdict\">" + escape_html(verdict) + "</p>\n";
  if (!r["reason"].get<std::string>().empty())
    h += "<p>Run ended " + escape_html(r["state"]) + ": " + escape_html(r["reason"]) + "</p>\n";
  h += "<h2>Run</h2><table>";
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
  for (const auto& st : r["steps"]) {
    h += "<h2>Axis " + escape_html(st["axis"]) + " (sign " + std::to_string(st["sign"].get<int>()) +
         ")</h2>\n";
    if (!st.value("analysed", false)) {
      h += "<p>Not analysed.</p>\n";
      continue;
    }
    h += "<table><tr><th>limit</th><th>result</th><th>margin</th><th></th></tr>";
    for (const auto& v : st["verdicts"])
      h += "<tr><td>" + escape_html(v["limit"]) + "</td><td>" +
           (v["pass"].get<bool>() ? "pass" : "FAIL") + "</td><td>" +
           (v["evaluated"].get<bool>() ? fmt("%.4g", v["margin"]) : "n/a") + "</td><td>" +
           escape_html(v["text"]) + "</td></tr>";
    h += "</table>\n<p>Samples: IMU " + std::to_string(st["imu_samples"].get<std::uint64_t>()) +
         ", ADC " + std::to_string(st["adc_samples"].get<std::uint64_t>()) + "; counters " +
         escape_html(st["counters"].dump()) + "</p>\n";
  }
  h += "<h2>Bode magnitude</h2>\n" + svg_panel(r, "mag_db", "magnitude, dB", mag_marks) + "\n";
  h += "<h2>Bode phase</h2>\n" + svg_panel(r, "phase_deg", "phase, deg", phase_marks) + "\n";
  h += "</body></html>\n";
  return h;
}

void write_report_files(const std::string& run_dir, const Json& report,
                        const std::vector<StepReport>& steps) {
  bool first = true;
  for (const auto& st : steps) {
    if (!st.analysed) continue;
    const std::string csv = bode_csv(st.result.summary);
    if (first) write_file_atomically((fs::path(run_dir) / "bode.csv").string(), csv);
    if (st.dir != run_dir) write_file_atomically((fs::path(st.dir) / "bode.csv").string(), csv);
    first = false;
  }
  write_file_atomically((fs::path(run_dir) / "report.html").string(), report_html(report));
  // report.json last: its presence says the run was finished (list, interrupted detection).
  write_file_atomically((fs::path(run_dir) / "report.json").string(), report.dump(1) + "\n");
}

}  // namespace sweepbench::daemon
