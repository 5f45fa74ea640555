#include "daemon/report/svg_plots.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <optional>
#include <tuple>
#include <utility>

#include "daemon/report/png_encoder.h"
#include "daemon/report/report_text.h"

namespace sweepbench::daemon::report_detail {

namespace {

using Json = nlohmann::json;

// ---- axes

// A step of 1, 2 or 5 times a power of ten giving about `ticks` intervals over span.
double nice_step(double span, double ticks) {
  const double raw = span / ticks;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0})
    if (m * p >= raw) return m * p;
  return 10.0 * p;
}

// Tick values on a log axis over [lo, hi]: 1, 2 and 5 per decade, and 3 too when the axis spans
// less than 1.5 decades (3-35 Hz would otherwise get three labels).
std::vector<double> log_ticks(double lo, double hi) {
  std::vector<double> ticks;
  const bool narrow = hi / lo < std::pow(10.0, 1.5);
  for (double dec = std::pow(10.0, std::floor(std::log10(lo))); dec <= hi; dec *= 10.0)
    for (double m : {1.0, 2.0, 3.0, 5.0}) {
      const double f = dec * m;
      if ((m == 3.0 && !narrow) || f < lo * (1 - 1e-9) || f > hi * (1 + 1e-9)) continue;
      ticks.push_back(f);
    }
  return ticks;
}

// Tick values on a linear axis: multiples of a 1-2-5 step, about `count` of them (computed as
// k * step, so that 0 is 0 and not 1e-16).
std::vector<double> linear_ticks(double lo, double hi, double count) {
  std::vector<double> ticks;
  const double step = nice_step(hi - lo, count);
  for (double k = std::ceil(lo / step); k * step <= hi * (1 + 1e-12) + 1e-12; k += 1.0)
    ticks.push_back(k * step == 0.0 ? 0.0 : k * step);
  return ticks;
}

// ---- the Bode panels: log-f x axis, linear y; curves per step, horizontal/vertical limit marks

// A panel's frame in pixels (width, height; left, right, top, bottom margins) and its axes.
struct BodePanel {
  static constexpr double W = 760, H = 280, L = 60, R = 20, T = 20, B = 40;
  double f_lo = 0, f_hi = 0;  // Hz, log
  double y_lo = 0, y_hi = 0;  // the panel's unit, linear

  double x_px(double f) const {
    return L + (W - L - R) * std::log(f / f_lo) / std::log(f_hi / f_lo);
  }
  double y_px(double y) const { return T + (H - T - B) * (y_hi - y) / (y_hi - y_lo); }
  std::string frame_and_grid(const char* y_label) const;
  std::string curves(const Json& report, const char* key) const;
  std::string bands(const Json& report, const char* key) const;
  std::string uncovered(const Json& report) const;
  std::string mark(const Mark& m) const;
  std::string mask(const MaskDrawing& mask) const;
};

// A point's 1 sigma of points[key] ("mag_db": mag_sigma_db, "phase_deg": phase_sigma_deg).
std::optional<double> point_sigma(const Json& p, const char* key) {
  const char* sigma_key = std::string(key) == "mag_db" ? "mag_sigma_db" : "phase_sigma_deg";
  const auto it = p.find(sigma_key);
  if (it == p.end() || !it->is_number()) return std::nullopt;
  return it->get<double>();
}

// The y range: every step's points[key] (with +-2 sigma), the marks and the mask, padded by 8 % of it (at
// least 1).
std::pair<double, double> panel_y_range(const Json& report, const char* key,
                                        const std::vector<Mark>& marks, const MaskDrawing& mask) {
  double y_lo = std::numeric_limits<double>::infinity(), y_hi = -y_lo;
  for (const auto& st : report["steps"])
    for (const auto& p : st.value("points", Json::array())) {
      const double d = 2.0 * point_sigma(p, key).value_or(0.0);
      y_lo = std::min(y_lo, p[key].get<double>() - d);
      y_hi = std::max(y_hi, p[key].get<double>() + d);
    }
  for (const auto& m : marks)
    if (m.kind != Mark::vertical) {
      y_lo = std::min(y_lo, m.y0);
      y_hi = std::max(y_hi, m.y1);
    }
  for (const auto& line : mask.lines)
    for (const auto& [f, y] : line.points) {
      y_lo = std::min(y_lo, y);
      y_hi = std::max(y_hi, y);
    }
  if (!std::isfinite(y_lo)) y_lo = -1, y_hi = 1;
  const double pad = std::max(1.0, 0.08 * (y_hi - y_lo));
  return {y_lo - pad, y_hi + pad};
}

std::string BodePanel::frame_and_grid(const char* y_label) const {
  std::string s = "<rect x=\"" + fmt("%.1f", L) + "\" y=\"" + fmt("%.1f", T) + "\" width=\"" +
                  fmt("%.1f", W - L - R) + "\" height=\"" + fmt("%.1f", H - T - B) +
                  "\" fill=\"none\" stroke=\"#888\"/>";
  // Decade and 1-2-5 grid lines with labels.
  for (double f : log_ticks(f_lo, f_hi)) {
    s += "<line x1=\"" + fmt("%.1f", x_px(f)) + "\" x2=\"" + fmt("%.1f", x_px(f)) + "\" y1=\"" +
         fmt("%.1f", T) + "\" y2=\"" + fmt("%.1f", H - B) + "\" stroke=\"#ddd\"/>";
    s += "<text x=\"" + fmt("%.1f", x_px(f)) + "\" y=\"" + fmt("%.1f", H - B + 14) +
         "\" text-anchor=\"middle\">" + fmt("%g", f) + "</text>";
  }
  for (double y : linear_ticks(y_lo, y_hi, 8)) {
    s += "<line x1=\"" + fmt("%.1f", L) + "\" x2=\"" + fmt("%.1f", W - R) + "\" y1=\"" +
         fmt("%.1f", y_px(y)) + "\" y2=\"" + fmt("%.1f", y_px(y)) + "\" stroke=\"#eee\"/>";
    s += "<text x=\"" + fmt("%.1f", L - 4) + "\" y=\"" + fmt("%.1f", y_px(y) + 4) +
         "\" text-anchor=\"end\">" + fmt("%g", y) + "</text>";
  }
  s += "<text x=\"" + fmt("%.1f", (L + W - R) / 2) + "\" y=\"" + fmt("%.1f", H - 6) +
       "\" text-anchor=\"middle\">frequency, Hz</text>";
  s += "<text x=\"14\" y=\"" + fmt("%.1f", (T + H - B) / 2) + "\" transform=\"rotate(-90 14 " +
       fmt("%.1f", (T + H - B) / 2) + ")\" text-anchor=\"middle\">" + y_label + "</text>";
  return s;
}

// One path per step (a step without points keeps its colour, so the colours follow the steps).
std::string BodePanel::curves(const Json& report, const char* key) const {
  static const char* colours[] = {"#1f77b4", "#2ca02c", "#9467bd", "#8c564b"};
  std::string s;
  int c = 0;
  for (const auto& st : report["steps"]) {
    std::string d;
    for (const auto& p : st.value("points", Json::array()))
      d +=
          (d.empty() ? "M" : " L") + fmt("%.2f", x_px(p["f_hz"])) + "," + fmt("%.2f", y_px(p[key]));
    if (!d.empty())
      s += "<path d=\"" + d + "\" fill=\"none\" stroke=\"" + colours[c % 4] +
           "\" stroke-width=\"1.5\"><title>axis " + st["axis"].get<std::string>() +
           "</title></path>";
    ++c;
  }
  return s;
}

// Each step's +-2 sigma band (the guard the verdicts use by default) around its curve, from the
// points' own sigmas (points[].mag_sigma_db, phase_sigma_deg), under the curves. A band too
// thin to see is the honest picture of a quiet measurement.
std::string BodePanel::bands(const Json& report, const char* key) const {
  static const char* colours[] = {"#1f77b4", "#2ca02c", "#9467bd", "#8c564b"};
  std::string s;
  int c = 0;
  for (const auto& st : report["steps"]) {
    std::string upper, lower;
    const Json points = st.value("points", Json::array());
    for (const auto& p : points) {
      const std::optional<double> sigma = point_sigma(p, key);
      if (!sigma) {
        upper.clear();  // a point without a sigma: no band for this step
        break;
      }
      const double f = p["f_hz"], y = p[key], d = 2.0 * *sigma;
      upper += (upper.empty() ? "M" : " L") + fmt("%.2f", x_px(f)) + "," + fmt("%.2f", y_px(y + d));
      lower = " L" + fmt("%.2f", x_px(f)) + "," + fmt("%.2f", y_px(y - d)) + lower;
    }
    if (!upper.empty())
      s += "<path class=\"sigma-band\" d=\"" + upper + lower + " Z\" fill=\"" + colours[c % 4] +
           "\" fill-opacity=\"0.25\" stroke=\"none\"><title>axis " +
           escape_html(st.value("axis", std::string())) + ": +-2 sigma</title></path>";
    ++c;
  }
  return s;
}

// Grey over the frequencies no step's sweep covered (steps[].covered_band_hz): no point can be
// there, and a limit there is not evaluated.
std::string BodePanel::uncovered(const Json& report) const {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const auto& st : report["steps"]) {
    const Json band = st.value("covered_band_hz", Json());
    if (!band.is_array() || band.size() != 2 || !band[0].is_number() || !band[1].is_number())
      continue;
    lo = std::min(lo, band[0].get<double>());
    hi = std::max(hi, band[1].get<double>());
  }
  if (!(hi > lo)) return "";
  std::string s;
  auto shade = [&](double f0, double f1) {
    if (!(f1 > f0)) return;
    s += "<rect class=\"uncovered\" x=\"" + fmt("%.1f", x_px(f0)) + "\" y=\"" + fmt("%.1f", T) +
         "\" width=\"" + fmt("%.1f", x_px(f1) - x_px(f0)) + "\" height=\"" +
         fmt("%.1f", H - T - B) + "\" fill=\"#000\" fill-opacity=\"0.08\"><title>not covered by " +
         "the sweep: " + fmt("%.4g", f0) + "-" + fmt("%.4g", f1) + " Hz</title></rect>";
  };
  shade(f_lo, std::min(lo, f_hi));
  shade(std::max(hi, f_lo), f_hi);
  return s;
}

std::string BodePanel::mark(const Mark& m) const {
  std::string s;
  if (m.kind == Mark::vertical) {
    if (m.x < f_lo || m.x > f_hi) return s;
    s += "<line x1=\"" + fmt("%.1f", x_px(m.x)) + "\" x2=\"" + fmt("%.1f", x_px(m.x)) + "\" y1=\"" +
         fmt("%.1f", T) + "\" y2=\"" + fmt("%.1f", H - B) +
         "\" stroke=\"#d62728\" stroke-dasharray=\"5,3\"/>";
    // Right of the line, or left of it in the right half (the label would run off the panel).
    const bool left = x_px(m.x) > (L + W - R) / 2;
    s += "<text x=\"" + fmt("%.1f", x_px(m.x) + (left ? -3 : 3)) + "\" y=\"" + fmt("%.1f", T + 12) +
         "\" fill=\"#d62728\"" + (left ? " text-anchor=\"end\"" : "") + ">" + escape_html(m.label) +
         "</text>";
  } else if (m.kind == Mark::horizontal) {
    s += "<line x1=\"" + fmt("%.1f", L) + "\" x2=\"" + fmt("%.1f", W - R) + "\" y1=\"" +
         fmt("%.1f", y_px(m.y0)) + "\" y2=\"" + fmt("%.1f", y_px(m.y0)) +
         "\" stroke=\"#d62728\" stroke-dasharray=\"5,3\"/>";
    s += "<text x=\"" + fmt("%.1f", W - R - 4) + "\" y=\"" + fmt("%.1f", y_px(m.y0) - 3) +
         "\" fill=\"#d62728\" text-anchor=\"end\">" + escape_html(m.label) + "</text>";
  } else {  // an error bar: the tolerance band of a gain limit
    s += "<line x1=\"" + fmt("%.1f", x_px(m.x)) + "\" x2=\"" + fmt("%.1f", x_px(m.x)) + "\" y1=\"" +
         fmt("%.1f", y_px(m.y0)) + "\" y2=\"" + fmt("%.1f", y_px(m.y1)) +
         "\" stroke=\"#d62728\" stroke-width=\"3\"><title>" + escape_html(m.label) +
         "</title></line>";
  }
  return s;
}

std::string BodePanel::mask(const MaskDrawing& m) const {
  std::string s;
  for (const auto& line : m.lines) {
    std::string d;
    for (const auto& [f, y] : line.points)
      d += (d.empty() ? "M" : " L") + fmt("%.2f", x_px(f)) + "," + fmt("%.2f", y_px(y));
    if (line.points.size() >= 2)
      s += "<path d=\"" + d +
           "\" fill=\"none\" stroke=\"#d62728\" stroke-width=\"1.2\" stroke-dasharray=\"6,3\">"
           "<title>" + escape_html(line.label) + "</title></path>";
  }
  for (const auto& w : m.worst) {
    if (!(w.f_hz >= f_lo && w.f_hz <= f_hi) || !std::isfinite(w.value)) continue;
    const char* colour = w.outcome == "pass"   ? "#2ca02c"
                         : w.outcome == "fail" ? "#d62728"
                                               : "#ff7f0e";
    s += "<circle cx=\"" + fmt("%.2f", x_px(w.f_hz)) + "\" cy=\"" + fmt("%.2f", y_px(w.value)) +
         "\" r=\"4.5\" fill=\"none\" stroke=\"" + colour + "\" stroke-width=\"2\"><title>" +
         escape_html("worst point (" + w.outcome + "): " + w.label) + "</title></circle>";
  }
  return s;
}

// ---- the scalogram picture: a PNG (daemon/report/png_encoder.h) in a data: URI, inside an
// SVG with the axes and a colour bar.

std::string base64(const std::string& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  for (std::size_t i = 0; i < in.size(); i += 3) {
    const std::uint32_t n = (static_cast<std::uint8_t>(in[i]) << 16) |
                            (i + 1 < in.size() ? static_cast<std::uint8_t>(in[i + 1]) << 8 : 0) |
                            (i + 2 < in.size() ? static_cast<std::uint8_t>(in[i + 2]) : 0);
    out += k[(n >> 18) & 63];
    out += k[(n >> 12) & 63];
    out += i + 1 < in.size() ? k[(n >> 6) & 63] : '=';
    out += i + 2 < in.size() ? k[n & 63] : '=';
  }
  return out;
}

// viridis (matplotlib's perceptually uniform map) at 0, 0.1, ..., 1.
constexpr std::uint8_t kViridis[11][3] = {
    {0x44, 0x01, 0x54}, {0x48, 0x24, 0x75}, {0x41, 0x44, 0x87}, {0x35, 0x5f, 0x8d},
    {0x2a, 0x78, 0x8e}, {0x21, 0x91, 0x8c}, {0x22, 0xa8, 0x84}, {0x44, 0xbf, 0x70},
    {0x7a, 0xd1, 0x51}, {0xbd, 0xdf, 0x26}, {0xfd, 0xe7, 0x25}};

std::array<std::uint8_t, 3> viridis(double x) {
  x = std::clamp(x, 0.0, 1.0) * 10.0;
  const int i = std::min(static_cast<int>(x), 9);
  const double u = x - i;
  std::array<std::uint8_t, 3> c{};
  for (int k = 0; k < 3; ++k)
    c[k] =
        static_cast<std::uint8_t>(std::lround((1.0 - u) * kViridis[i][k] + u * kViridis[i + 1][k]));
  return c;
}

std::string hex_colour(const std::array<std::uint8_t, 3>& c) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "#%02x%02x%02x", c[0], c[1], c[2]);
  return buf;
}

// A scalogram's cells as a picture: their instants and frequencies, the colour scale's top
// (the largest cell, rounded up to a dB) and the PNG.
struct ScalogramImage {
  std::vector<double> t_s;
  std::vector<double> f_hz;
  double top_db = 0.0;
  std::string png;
};

// sc: report.json's "scalogram" of a step; none when it is missing or malformed (fewer than
// 2 instants or frequencies, mag_db not f_hz.size() rows of t_s.size()).
std::optional<ScalogramImage> scalogram_image(const Json& sc) {
  if (!sc.is_object() || !sc.contains("t_s") || !sc.contains("f_hz") || !sc.contains("mag_db"))
    return std::nullopt;
  ScalogramImage image;
  const std::vector<double>& t = image.t_s = sc["t_s"].get<std::vector<double>>();
  const std::vector<double>& f = image.f_hz = sc["f_hz"].get<std::vector<double>>();
  const Json& mag = sc["mag_db"];
  if (t.size() < 2 || f.size() < 2 || !mag.is_array() || mag.size() != f.size())
    return std::nullopt;
  for (const auto& row : mag)
    if (!row.is_array() || row.size() != t.size()) return std::nullopt;
  double peak_db = -std::numeric_limits<double>::infinity();
  for (const auto& row : mag)
    for (const auto& v : row) peak_db = std::max(peak_db, v.get<double>());
  image.top_db = std::ceil(peak_db);
  const double bottom_db = image.top_db - kScalogramRangeDb;

  // Pixels: column j = t[j], row 0 of the image = the highest frequency.
  std::string rgb;
  rgb.reserve(3 * t.size() * f.size());
  for (std::size_t i = f.size(); i-- > 0;)
    for (const auto& v : mag[i]) {
      const auto c = viridis((v.get<double>() - bottom_db) / kScalogramRangeDb);
      rgb.append(reinterpret_cast<const char*>(c.data()), 3);
    }
  image.png = encode_png_rgb(t.size(), f.size(), rgb);
  return image;
}

// The scalogram's frame in pixels and its axes: time from the recording's start (linear),
// frequency (log), each pixel covering its cell.
struct ScalogramPanel {
  static constexpr double W = 760, H = 300, L = 60, R = 100, T = 20, B = 40;
  double t0 = 0;                // the recording's start: time axis origin, s
  double span_s = 0;            // of the time axis
  double lf_lo = 0, lf_hi = 0;  // ln f at the frequency axis' bottom and top

  ScalogramPanel(const std::vector<double>& t, const std::vector<double>& f) {
    // Each pixel covers its cell: a column slice of the span, a row step in log f.
    const double slice_s = (t.back() - t.front()) / static_cast<double>(t.size() - 1);
    t0 = t.front() - 0.5 * slice_s;
    span_s = t.back() + 0.5 * slice_s - t0;
    const double half_row =
        0.5 * std::log(f.back() / f.front()) / static_cast<double>(f.size() - 1);
    lf_lo = std::log(f.front()) - half_row;
    lf_hi = std::log(f.back()) + half_row;
  }
  double x_px(double t_s) const { return L + (W - L - R) * (t_s - t0) / span_s; }
  double y_px(double f_hz) const {
    return T + (H - T - B) * (lf_hi - std::log(f_hz)) / (lf_hi - lf_lo);
  }
  std::string bode_instants(const Json& step) const;
  std::string axes() const;
  std::string colour_bar(const std::string& id, double top_db, const std::string& unit) const;
};

// The analysis instants: where each Bode point was read, on the same clock.
std::string ScalogramPanel::bode_instants(const Json& step) const {
  std::string d;
  for (const auto& p : step.value("points", Json::array())) {
    const double pt = p.value("t_s", 0.0), pf = p.value("f_hz", 0.0);
    if (pf <= 0.0 || pt < t0 || pt > t0 + span_s || std::log(pf) < lf_lo || std::log(pf) > lf_hi)
      continue;
    d += (d.empty() ? "M" : " L") + fmt("%.1f", x_px(pt)) + "," + fmt("%.1f", y_px(pf));
  }
  if (d.empty()) return "";
  return "<path d=\"" + d +
         "\" fill=\"none\" stroke=\"#000\" stroke-width=\"1.2\" stroke-dasharray=\"2,3\" "
         "stroke-opacity=\"0.7\"><title>Bode points: instant and frequency read</title></path>";
}

std::string ScalogramPanel::axes() const {
  std::string s = "<rect x=\"" + fmt("%.1f", L) + "\" y=\"" + fmt("%.1f", T) + "\" width=\"" +
                  fmt("%.1f", W - L - R) + "\" height=\"" + fmt("%.1f", H - T - B) +
                  "\" fill=\"none\" stroke=\"#888\"/>";
  // Time axis (s from the start of the step's recording).
  for (double x : linear_ticks(0.0, span_s, 8)) {
    s += "<line x1=\"" + fmt("%.1f", x_px(t0 + x)) + "\" x2=\"" + fmt("%.1f", x_px(t0 + x)) +
         "\" y1=\"" + fmt("%.1f", H - B) + "\" y2=\"" + fmt("%.1f", H - B + 4) +
         "\" stroke=\"#888\"/>";
    s += "<text x=\"" + fmt("%.1f", x_px(t0 + x)) + "\" y=\"" + fmt("%.1f", H - B + 15) +
         "\" text-anchor=\"middle\">" + fmt("%g", x) + "</text>";
  }
  s += "<text x=\"" + fmt("%.1f", (L + W - R) / 2) + "\" y=\"" + fmt("%.1f", H - 6) +
       "\" text-anchor=\"middle\">time from the start of the recording, s</text>";
  // Frequency axis (log; 1-2-5 per decade).
  for (double ff : log_ticks(std::exp(lf_lo), std::exp(lf_hi))) {
    s += "<line x1=\"" + fmt("%.1f", L - 4) + "\" x2=\"" + fmt("%.1f", L) + "\" y1=\"" +
         fmt("%.1f", y_px(ff)) + "\" y2=\"" + fmt("%.1f", y_px(ff)) + "\" stroke=\"#888\"/>";
    s += "<text x=\"" + fmt("%.1f", L - 6) + "\" y=\"" + fmt("%.1f", y_px(ff) + 4) +
         "\" text-anchor=\"end\">" + fmt("%g", ff) + "</text>";
  }
  s += "<text x=\"14\" y=\"" + fmt("%.1f", (T + H - B) / 2) + "\" transform=\"rotate(-90 14 " +
       fmt("%.1f", (T + H - B) / 2) + ")\" text-anchor=\"middle\">frequency, Hz</text>";
  return s;
}

// Colour bar: top_db at the top, kScalogramRangeDb below it at the bottom, a tick every 10 dB;
// unit is its label.
std::string ScalogramPanel::colour_bar(const std::string& id, double top_db,
                                       const std::string& unit) const {
  const double bottom_db = top_db - kScalogramRangeDb;
  const double bar_x = W - R + 16, bar_w = 14;
  std::string s = "<defs><linearGradient id=\"" + id + "\" x1=\"0\" y1=\"1\" x2=\"0\" y2=\"0\">";
  for (int k = 0; k <= 10; ++k)
    s += "<stop offset=\"" + fmt("%.1f", k / 10.0) + "\" stop-color=\"" +
         hex_colour(viridis(k / 10.0)) + "\"/>";
  s += "</linearGradient></defs>";
  s += "<rect x=\"" + fmt("%.1f", bar_x) + "\" y=\"" + fmt("%.1f", T) + "\" width=\"" +
       fmt("%.1f", bar_w) + "\" height=\"" + fmt("%.1f", H - T - B) + "\" fill=\"url(#" + id +
       ")\" stroke=\"#888\"/>";
  for (double db = std::ceil(bottom_db / 10.0) * 10.0; db <= top_db; db += 10.0) {
    const double y = T + (H - T - B) * (top_db - db) / kScalogramRangeDb;
    s += "<line x1=\"" + fmt("%.1f", bar_x + bar_w) + "\" x2=\"" + fmt("%.1f", bar_x + bar_w + 4) +
         "\" y1=\"" + fmt("%.1f", y) + "\" y2=\"" + fmt("%.1f", y) + "\" stroke=\"#888\"/>";
    s += "<text x=\"" + fmt("%.1f", bar_x + bar_w + 6) + "\" y=\"" + fmt("%.1f", y + 4) + "\">" +
         fmt("%g", db) + "</text>";
  }
  const double label_x = W - 8;
  s += "<text x=\"" + fmt("%.1f", label_x) + "\" y=\"" + fmt("%.1f", (T + H - B) / 2) +
       "\" transform=\"rotate(-90 " + fmt("%.1f", label_x) + " " + fmt("%.1f", (T + H - B) / 2) +
       ")\" text-anchor=\"middle\">" + escape_html(unit) + "</text>";
  return s;
}

// The opening tag of a picture of width x height pixels.
std::string svg_open(double width, double height) {
  return "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + fmt("%.0f", width) +
         "\" height=\"" + fmt("%.0f", height) + "\" font-family=\"sans-serif\" font-size=\"11\">";
}

}  // namespace

MaskDrawing mask_drawing(const Json& report, const char* key) {
  MaskDrawing out;
  const bool phase = std::string(key) == "phase_deg";
  const char* name = phase ? "phase_mask" : "magnitude_mask";
  const char* unit_word = phase ? "phase" : "magnitude";
  const Json limits = report.value("test", Json::object()).value("limits", Json::object());
  if (!limits.is_object() || !limits.contains(name) || !limits[name].is_array()) return out;
  for (const bool upper : {false, true}) {
    const char* bound_key = phase ? (upper ? "max_deg" : "min_deg") : (upper ? "max_db" : "min_db");
    MaskLine line;
    line.label = std::string(unit_word) + " mask " + (upper ? "max" : "min");
    for (const auto& b : limits[name])
      if (b.is_object() && b.contains("f_hz") && b["f_hz"].is_number() && b.contains(bound_key) &&
          b[bound_key].is_number())
        line.points.emplace_back(b["f_hz"].get<double>(), b[bound_key].get<double>());
    if (line.points.size() >= 2) out.lines.push_back(std::move(line));
  }
  for (const auto& st : report.value("steps", Json::array()))
    for (const auto& v : st.value("verdicts", Json::array()))
      if (v.value("limit", "") == name && v.contains("worst") && v["worst"].is_object()) {
        const Json& w = v["worst"];
        if (!w.contains("f_hz") || !w["f_hz"].is_number() || !w.contains("value") ||
            !w["value"].is_number())
          continue;
        out.worst.push_back({w["f_hz"].get<double>(), w["value"].get<double>(),
                             v.value("outcome", ""),
                             "axis " + st.value("axis", std::string("?")) + ": " +
                                 v.value("text", "")});
      }
  return out;
}

std::string svg_panel(const Json& report, const char* key, const char* y_label,
                      const std::vector<Mark>& marks, const MaskDrawing& mask) {
  BodePanel panel;
  panel.f_lo = report["test"]["analysis"]["f_min_hz"].get<double>();
  panel.f_hi = report["test"]["analysis"]["f_max_hz"].get<double>();
  std::tie(panel.y_lo, panel.y_hi) = panel_y_range(report, key, marks, mask);
  std::string s = svg_open(BodePanel::W, BodePanel::H) + panel.frame_and_grid(y_label) +
                  panel.uncovered(report) + panel.bands(report, key) + panel.curves(report, key);
  for (const auto& m : marks) s += panel.mark(m);
  s += panel.mask(mask);
  s += "</svg>";
  return s;
}

std::string svg_scalogram(const Json& step, const std::string& id) {
  const Json& sc = step.value("scalogram", Json());
  const std::optional<ScalogramImage> image = scalogram_image(sc);
  if (!image) return "";
  const ScalogramPanel panel(image->t_s, image->f_hz);
  using P = ScalogramPanel;
  std::string s = svg_open(P::W, P::H);
  s += "<image x=\"" + fmt("%.1f", P::L) + "\" y=\"" + fmt("%.1f", P::T) + "\" width=\"" +
       fmt("%.1f", P::W - P::L - P::R) + "\" height=\"" + fmt("%.1f", P::H - P::T - P::B) +
       "\" preserveAspectRatio=\"none\" href=\"data:image/png;base64," + base64(image->png) +
       "\"/>";
  s += panel.bode_instants(step) + panel.axes() +
       panel.colour_bar(id, image->top_db, sc.value("unit", "dB"));
  s += "</svg>";
  return s;
}

}  // namespace sweepbench::daemon::report_detail
