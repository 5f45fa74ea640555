#include "daemon/results/trend_html.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "daemon/report/report_text.h"
#include "daemon/results/run_record.h"

namespace sweepbench::daemon::results {

namespace {

using report_detail::escape_html;

std::string fmt(double x, const char* f = "%.4g") {
  char buf[48];
  std::snprintf(buf, sizeof buf, f, x);
  return buf;
}

const char* verdict_colour(const std::string& v) {
  if (v == "pass") return "#2a7d2a";
  if (v == "fail") return "#c0262d";
  if (v == "retest") return "#d98c00";
  return "#666666";  // invalid, error
}

// "2026-12-01 08:00" (UTC).
std::string tick_time(double epoch_s) {
  std::string t = utc_text(epoch_s).substr(0, 16);
  t[10] = ' ';
  return t;
}

struct Frame {
  double x0, x1, y0, y1;  // data range
  static constexpr double left = 70, top = 20, width = 760, height = 360;
  double px(double x) const { return left + (x1 > x0 ? (x - x0) / (x1 - x0) : 0.5) * width; }
  double py(double y) const { return top + height - (y - y0) / (y1 - y0) * height; }
};

struct Point {
  double t_s, value;
  std::string verdict, label;
};

std::vector<Point> points_of(const std::vector<StatsRun>& runs) {
  std::vector<Point> pts;
  for (const auto& r : runs) {
    const auto t = parse_utc_seconds(r.started_utc);
    if (!t) continue;
    for (double v : r.values) pts.push_back({*t, v, r.verdict, r.run_id});
  }
  return pts;
}

Frame frame_of(const std::vector<Point>& pts, const StatsResult& s) {
  Frame f{0, 1, 0, 1};
  if (pts.empty()) return f;
  f.x0 = f.x1 = pts[0].t_s;
  f.y0 = f.y1 = pts[0].value;
  for (const auto& p : pts) {
    f.x0 = std::min(f.x0, p.t_s);
    f.x1 = std::max(f.x1, p.t_s);
    f.y0 = std::min(f.y0, p.value);
    f.y1 = std::max(f.y1, p.value);
  }
  for (const auto& l : {s.lsl, s.usl})
    if (l) {
      f.y0 = std::min(f.y0, *l);
      f.y1 = std::max(f.y1, *l);
    }
  const double pad = f.y1 > f.y0 ? 0.08 * (f.y1 - f.y0) : std::max(1.0, std::fabs(f.y0) * 0.05);
  f.y0 -= pad;
  f.y1 += pad;
  if (f.x1 == f.x0) {
    f.x0 -= 3600;
    f.x1 += 3600;
  }
  const double x_pad = 0.04 * (f.x1 - f.x0);  // no point on the frame
  f.x0 -= x_pad;
  f.x1 += x_pad;
  return f;
}

std::string axes_svg(const Frame& f, const std::string& metric) {
  std::string svg;
  svg += "<rect x=\"" + fmt(Frame::left) + "\" y=\"" + fmt(Frame::top) + "\" width=\"" +
         fmt(Frame::width) + "\" height=\"" + fmt(Frame::height) +
         "\" fill=\"#f5f6fa\" stroke=\"#333\"/>\n";
  for (int k = 0; k <= 5; ++k) {
    const double y = f.y0 + (f.y1 - f.y0) * k / 5.0;
    svg += "<line x1=\"" + fmt(Frame::left) + "\" x2=\"" + fmt(Frame::left + Frame::width) +
           "\" y1=\"" + fmt(f.py(y)) + "\" y2=\"" + fmt(f.py(y)) + "\" stroke=\"#ddd\"/>\n";
    svg += "<text x=\"" + fmt(Frame::left - 6) + "\" y=\"" + fmt(f.py(y) + 4) +
           "\" text-anchor=\"end\" font-size=\"12\">" + fmt(y) + "</text>\n";
  }
  for (int k = 0; k <= 4; ++k) {
    const double x = f.x0 + (f.x1 - f.x0) * k / 4.0;
    svg += "<text x=\"" + fmt(f.px(x)) + "\" y=\"" + fmt(Frame::top + Frame::height + 18) +
           "\" text-anchor=\"middle\" font-size=\"12\">" + escape_html(tick_time(x)) + "</text>\n";
  }
  svg += "<text x=\"18\" y=\"" + fmt(Frame::top + Frame::height / 2) +
         "\" transform=\"rotate(-90 18 " + fmt(Frame::top + Frame::height / 2) +
         ")\" text-anchor=\"middle\" font-size=\"13\">" + escape_html(metric) + "</text>\n";
  svg += "<text x=\"" + fmt(Frame::left + Frame::width / 2) + "\" y=\"" +
         fmt(Frame::top + Frame::height + 38) +
         "\" text-anchor=\"middle\" font-size=\"13\">run start (UTC)</text>\n";
  return svg;
}

std::string plot_svg(const StatsResult& s, const std::vector<StatsRun>& runs) {
  const auto pts = points_of(runs);
  const Frame f = frame_of(pts, s);
  std::string svg =
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"900\" height=\"440\" "
      "viewBox=\"0 0 900 440\" role=\"img\">\n<title>" +
      escape_html(s.metric) + " per run over time</title>\n";
  svg += axes_svg(f, s.metric);
  const auto limit_line = [&](const std::optional<double>& l, const char* name) {
    if (!l) return;
    svg += "<line x1=\"" + fmt(Frame::left) + "\" x2=\"" + fmt(Frame::left + Frame::width) +
           "\" y1=\"" + fmt(f.py(*l)) + "\" y2=\"" + fmt(f.py(*l)) +
           "\" stroke=\"#c0262d\" stroke-width=\"1.5\" stroke-dasharray=\"6 4\"/>\n";
    svg += "<text x=\"" + fmt(Frame::left + Frame::width - 4) + "\" y=\"" + fmt(f.py(*l) - 4) +
           "\" text-anchor=\"end\" font-size=\"12\" fill=\"#c0262d\">" + name + " " + fmt(*l) +
           "</text>\n";
  };
  limit_line(s.lsl, "LSL");
  limit_line(s.usl, "USL");
  if (s.mean)
    svg += "<line x1=\"" + fmt(Frame::left) + "\" x2=\"" + fmt(Frame::left + Frame::width) +
           "\" y1=\"" + fmt(f.py(*s.mean)) + "\" y2=\"" + fmt(f.py(*s.mean)) +
           "\" stroke=\"#3355aa\" stroke-width=\"1\"/>\n";
  for (const auto& p : pts)
    svg += "<circle cx=\"" + fmt(f.px(p.t_s)) + "\" cy=\"" + fmt(f.py(p.value)) +
           "\" r=\"4\" fill=\"" + verdict_colour(p.verdict) + "\"><title>" + escape_html(p.label) +
           ": " + fmt(p.value, "%.6g") + " (" + escape_html(p.verdict) + ")</title></circle>\n";
  if (pts.empty())
    svg += "<text x=\"430\" y=\"200\" text-anchor=\"middle\" font-size=\"16\">no values</text>\n";
  return svg + "</svg>\n";
}

std::string stats_table(const StatsResult& s) {
  const auto num = [](const std::optional<double>& x, const char* f = "%.6g") {
    return x ? fmt(*x, f) : std::string("&ndash;");
  };
  const auto pct = [](const std::optional<double>& x) {
    return x ? fmt(100 * *x, "%.1f") + " %" : std::string("&ndash;");
  };
  std::string t = "<table>\n";
  const auto row = [&](const std::string& k, const std::string& v) {
    t += "<tr><th>" + k + "</th><td>" + v + "</td></tr>\n";
  };
  row("values",
      std::to_string(s.count) +
          (s.missing ? " (" + std::to_string(s.missing) + " step(s) without the metric)" : ""));
  row("mean", num(s.mean));
  row("standard deviation", num(s.sd));
  row("min / max", num(s.min) + " / " + num(s.max));
  row("limits (LSL / USL)",
      num(s.lsl) + " / " + num(s.usl) +
          (s.limits_vary ? " (the latest run's; the runs' limits vary)" : ""));
  row("Cpk", num(s.cpk, "%.3f"));
  row("runs / units", std::to_string(s.runs) + " / " + std::to_string(s.units));
  row("yield (last run per unit)", pct(s.yield));
  row("first-pass yield", pct(s.first_pass_yield));
  row("retests per unit", num(s.retests_per_unit, "%.3f"));
  return t + "</table>\n";
}

}  // namespace

std::string trend_html(const std::string& title, const StatsResult& stats,
                       const std::vector<StatsRun>& runs) {
  std::string h =
      "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>" + escape_html(title) +
      "</title>\n<style>body{font-family:'DejaVu Sans',sans-serif;margin:20px;color:#222}"
      "table{border-collapse:collapse;margin-top:12px}th,td{border:1px solid #ccc;"
      "padding:3px 8px;text-align:left}th{background:#f3f3f3}.key span{display:inline-block;"
      "width:10px;height:10px;border-radius:5px;margin:0 4px 0 12px}</style></head><body>\n";
  h += "<h1>" + escape_html(title) + "</h1>\n";
  h += plot_svg(stats, runs);
  h += "<p class=\"key\">verdict: <span style=\"background:#2a7d2a\"></span>pass"
       "<span style=\"background:#c0262d\"></span>fail"
       "<span style=\"background:#d98c00\"></span>retest"
       "<span style=\"background:#666666\"></span>invalid or error; dashed: the limits; "
       "blue: the mean</p>\n";
  h += stats_table(stats);
  return h + "</body></html>\n";
}

}  // namespace sweepbench::daemon::results
