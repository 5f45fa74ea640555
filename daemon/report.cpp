#include "daemon/report.h"
#include "daemon/disk.h"
#include "drivers/crc32.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdint>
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
  for (double f : log_ticks(f_lo, f_hi)) {
    s += "<line x1=\"" + fmt("%.1f", X(f)) + "\" x2=\"" + fmt("%.1f", X(f)) + "\" y1=\"" +
         fmt("%.1f", T) + "\" y2=\"" + fmt("%.1f", H - B) + "\" stroke=\"#ddd\"/>";
    s += "<text x=\"" + fmt("%.1f", X(f)) + "\" y=\"" + fmt("%.1f", H - B + 14) +
         "\" text-anchor=\"middle\">" + fmt("%g", f) + "</text>";
  }
  for (double y : linear_ticks(y_lo, y_hi, 8)) {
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
      // Right of the line, or left of it in the right half (the label would run off the panel).
      const bool left = X(m.x) > (L + W - R) / 2;
      s += "<text x=\"" + fmt("%.1f", X(m.x) + (left ? -3 : 3)) + "\" y=\"" + fmt("%.1f", T + 12) +
           "\" fill=\"#d62728\"" + (left ? " text-anchor=\"end\"" : "") + ">" +
           escape_html(m.label) + "</text>";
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

// ---- the scalogram picture: a PNG (8-bit RGB, stored deflate blocks: no compression library)
// in a data: URI, inside an SVG with the axes and a colour bar.

void put_u32_be(std::string& out, std::uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) out += static_cast<char>((v >> shift) & 0xFF);
}

void png_chunk(std::string& out, const char* type, const std::string& data) {
  put_u32_be(out, static_cast<std::uint32_t>(data.size()));
  std::string body = std::string(type, 4) + data;
  out += body;
  put_u32_be(out,
             drivers::crc32_ieee(reinterpret_cast<const std::uint8_t*>(body.data()), body.size()));
}

// rgb: height rows of width * 3 bytes, top row first.
std::string encode_png_rgb(std::size_t width, std::size_t height, const std::string& rgb) {
  std::string raw;  // each scanline: filter type 0, then the row
  raw.reserve(height * (1 + 3 * width));
  for (std::size_t y = 0; y < height; ++y) {
    raw += '\0';
    raw.append(rgb, y * 3 * width, 3 * width);
  }
  std::string z = "\x78\x01";  // zlib: deflate, 32 KiB window, no dictionary
  constexpr std::size_t kStoredMax = 65535;
  for (std::size_t pos = 0; pos < raw.size(); pos += kStoredMax) {
    const std::size_t n = std::min(kStoredMax, raw.size() - pos);
    z += static_cast<char>(pos + n >= raw.size() ? 1 : 0);  // BFINAL, BTYPE = 00 (stored)
    z += static_cast<char>(n & 0xFF);
    z += static_cast<char>(n >> 8);
    z += static_cast<char>(~n & 0xFF);
    z += static_cast<char>((~n >> 8) & 0xFF);
    z.append(raw, pos, n);
  }
  std::uint32_t a = 1, b = 0;  // Adler-32 of the uncompressed data
  for (unsigned char c : raw) {
    a = (a + c) % 65521;
    b = (b + a) % 65521;
  }
  put_u32_be(z, (b << 16) | a);
  std::string ihdr;
  put_u32_be(ihdr, static_cast<std::uint32_t>(width));
  put_u32_be(ihdr, static_cast<std::uint32_t>(height));
  ihdr += std::string("\x08\x02\x00\x00\x00", 5);  // 8 bits, RGB, deflate, filter 0, no interlace
  std::string png = "\x89PNG\r\n\x1a\n";
  png_chunk(png, "IHDR", ihdr);
  png_chunk(png, "IDAT", z);
  png_chunk(png, "IEND", "");
  return png;
}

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

constexpr double kScalogramRangeDb = 60.0;  // the colour scale spans this much below the top

// The step's scalogram (report.json "scalogram"), or "" when it has none or it is malformed.
// id tells the SVG's colour gradient apart from the other steps'.
std::string svg_scalogram(const Json& st, const std::string& id) {
  const Json& sc = st.value("scalogram", Json());
  if (!sc.is_object() || !sc.contains("t_s") || !sc.contains("f_hz") || !sc.contains("mag_db"))
    return "";
  const std::vector<double> t = sc["t_s"].get<std::vector<double>>();
  const std::vector<double> f = sc["f_hz"].get<std::vector<double>>();
  const Json& mag = sc["mag_db"];
  if (t.size() < 2 || f.size() < 2 || !mag.is_array() || mag.size() != f.size()) return "";
  for (const auto& row : mag)
    if (!row.is_array() || row.size() != t.size()) return "";
  double peak_db = -std::numeric_limits<double>::infinity();
  for (const auto& row : mag)
    for (const auto& v : row) peak_db = std::max(peak_db, v.get<double>());
  const double top_db = std::ceil(peak_db);
  const double bottom_db = top_db - kScalogramRangeDb;

  // Pixels: column j = t[j], row 0 of the image = the highest frequency.
  std::string rgb;
  rgb.reserve(3 * t.size() * f.size());
  for (std::size_t i = f.size(); i-- > 0;)
    for (const auto& v : mag[i]) {
      const auto c = viridis((v.get<double>() - bottom_db) / kScalogramRangeDb);
      rgb.append(reinterpret_cast<const char*>(c.data()), 3);
    }
  const std::string png = encode_png_rgb(t.size(), f.size(), rgb);

  constexpr double W = 760, H = 300, L = 60, R = 100, T = 20, B = 40;
  // Each pixel covers its cell: a column slice of the span, a row step in log f.
  const double slice_s = (t.back() - t.front()) / static_cast<double>(t.size() - 1);
  const double t0 = t.front() - 0.5 * slice_s;  // the recording's start: time axis origin
  const double span_s = t.back() + 0.5 * slice_s - t0;
  const double half_row = 0.5 * std::log(f.back() / f.front()) / static_cast<double>(f.size() - 1);
  const double lf_lo = std::log(f.front()) - half_row, lf_hi = std::log(f.back()) + half_row;
  auto X = [&](double t_s) { return L + (W - L - R) * (t_s - t0) / span_s; };
  auto Y = [&](double f_hz) {
    return T + (H - T - B) * (lf_hi - std::log(f_hz)) / (lf_hi - lf_lo);
  };

  std::string s = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + fmt("%.0f", W) +
                  "\" height=\"" + fmt("%.0f", H) +
                  "\" font-family=\"sans-serif\" font-size=\"11\">";
  s += "<image x=\"" + fmt("%.1f", L) + "\" y=\"" + fmt("%.1f", T) + "\" width=\"" +
       fmt("%.1f", W - L - R) + "\" height=\"" + fmt("%.1f", H - T - B) +
       "\" preserveAspectRatio=\"none\" href=\"data:image/png;base64," + base64(png) + "\"/>";
  // The analysis instants: where each Bode point was read, on the same clock.
  std::string d;
  for (const auto& p : st.value("points", Json::array())) {
    const double pt = p.value("t_s", 0.0), pf = p.value("f_hz", 0.0);
    if (pf <= 0.0 || pt < t0 || pt > t0 + span_s || std::log(pf) < lf_lo || std::log(pf) > lf_hi)
      continue;
    d += (d.empty() ? "M" : " L") + fmt("%.1f", X(pt)) + "," + fmt("%.1f", Y(pf));
  }
  if (!d.empty())
    s += "<path d=\"" + d +
         "\" fill=\"none\" stroke=\"#000\" stroke-width=\"1.2\" stroke-dasharray=\"2,3\" "
         "stroke-opacity=\"0.7\"><title>Bode points: instant and frequency read</title></path>";
  s += "<rect x=\"" + fmt("%.1f", L) + "\" y=\"" + fmt("%.1f", T) + "\" width=\"" +
       fmt("%.1f", W - L - R) + "\" height=\"" + fmt("%.1f", H - T - B) +
       "\" fill=\"none\" stroke=\"#888\"/>";
  // Time axis (s from the start of the step's recording).
  for (double x : linear_ticks(0.0, span_s, 8)) {
    s += "<line x1=\"" + fmt("%.1f", X(t0 + x)) + "\" x2=\"" + fmt("%.1f", X(t0 + x)) + "\" y1=\"" +
         fmt("%.1f", H - B) + "\" y2=\"" + fmt("%.1f", H - B + 4) + "\" stroke=\"#888\"/>";
    s += "<text x=\"" + fmt("%.1f", X(t0 + x)) + "\" y=\"" + fmt("%.1f", H - B + 15) +
         "\" text-anchor=\"middle\">" + fmt("%g", x) + "</text>";
  }
  s += "<text x=\"" + fmt("%.1f", (L + W - R) / 2) + "\" y=\"" + fmt("%.1f", H - 6) +
       "\" text-anchor=\"middle\">time from the start of the recording, s</text>";
  // Frequency axis (log; 1-2-5 per decade).
  for (double ff : log_ticks(std::exp(lf_lo), std::exp(lf_hi))) {
    s += "<line x1=\"" + fmt("%.1f", L - 4) + "\" x2=\"" + fmt("%.1f", L) + "\" y1=\"" +
         fmt("%.1f", Y(ff)) + "\" y2=\"" + fmt("%.1f", Y(ff)) + "\" stroke=\"#888\"/>";
    s += "<text x=\"" + fmt("%.1f", L - 6) + "\" y=\"" + fmt("%.1f", Y(ff) + 4) +
         "\" text-anchor=\"end\">" + fmt("%g", ff) + "</text>";
  }
  s += "<text x=\"14\" y=\"" + fmt("%.1f", (T + H - B) / 2) + "\" transform=\"rotate(-90 14 " +
       fmt("%.1f", (T + H - B) / 2) + ")\" text-anchor=\"middle\">frequency, Hz</text>";
  // Colour bar: top_db at the top, bottom_db at the bottom, a tick every 10 dB.
  const double bar_x = W - R + 16, bar_w = 14;
  s += "<defs><linearGradient id=\"" + id + "\" x1=\"0\" y1=\"1\" x2=\"0\" y2=\"0\">";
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
       ")\" text-anchor=\"middle\">" + escape_html(sc.value("unit", "dB")) + "</text>";
  s += "</svg>";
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

std::vector<LimitVerdict> judge_coupling(const AcceptanceLimits& limits,
                                         const std::vector<CouplingResult>& coupling) {
  std::vector<LimitVerdict> out;
  if (!limits.max_cross_coupling_pct) return out;
  const double limit = *limits.max_cross_coupling_pct;
  for (const auto& c : coupling) {
    LimitVerdict v;
    v.limit = "max_cross_coupling_pct." + c.axis;
    if (c.points.empty()) {
      v.text = "cross-axis coupling of " + c.axis + ": no valid points, cannot be evaluated";
    } else {
      v.evaluated = true;
      v.measured = 100.0 * c.bound_max;
      v.margin = limit - v.measured;
      v.pass = v.margin >= 0;
      v.text =
          "cross-axis coupling of " + c.axis + " " +
          (c.resolved_points == c.points.size() ? "max " : "at most ") + fmt("%.3g", v.measured) +
          " % vs max " + fmt("%g", limit) + " %" +
          (c.resolved_points < c.points.size() ? " (noise floor included where it hides it)" : "");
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
      Json coupling = Json::object();
      for (const auto& c : st.coupling) coupling[c.axis] = coupling_to_json(c);
      s["coupling"] = coupling;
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

namespace {
// The step's timing facts (docs/timing.md): per stream its time basis, fitted rate with its
// 1-sigma, drift against the nominal rate, and the phase sigma the clocks leave at the bandwidth.
std::string timing_html(const Json& st) {
  if (!st.contains("streams")) return "";
  std::string h = "<table><tr><th>stream</th><th>time basis</th><th>fitted rate</th>"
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
}  // namespace

namespace {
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
}  // namespace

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
      "table{border-collapse:collapse;margin:0.4em 0}"
      "td,th{border:1px solid #ccc;padding:2px 8px;text-align:left}"
      "td,.counters{overflow-wrap:anywhere}"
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
  // Steps by axis, and by number too when there are several (two steps may share an axis).
  const bool several = r["steps"].size() > 1;
  auto step_name = [&](std::size_t k, const Json& st) {
    const std::string axis = "axis " + escape_html(st["axis"]);
    return several ? "step " + std::to_string(k + 1) + ": " + axis : axis;
  };
  std::size_t k = 0;
  for (const auto& st : r["steps"]) {
    std::string name = step_name(k++, st);
    name[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(name[0])));
    h += "<h2>" + name + " (sign " + std::to_string(st["sign"].get<int>()) + ")</h2>\n";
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
    h += "</table>\n" + coupling_html(st) + timing_html(st) +
         "<p class=\"counters\">Samples: IMU " +
         std::to_string(st["imu_samples"].get<std::uint64_t>()) + ", ADC " +
         std::to_string(st["adc_samples"].get<std::uint64_t>()) + "; counters " +
         escape_html(st["counters"].dump()) + "</p>\n";
  }
  h += "<h2>Bode magnitude</h2>\n" + svg_panel(r, "mag_db", "magnitude, dB", mag_marks) + "\n";
  h += "<h2>Bode phase</h2>\n" + svg_panel(r, "phase_deg", "phase, deg", phase_marks) + "\n";
  k = 0;
  for (const auto& st : r["steps"]) {
    const std::string name = step_name(k, st);
    const std::string picture = svg_scalogram(st, "scalogram-scale-" + std::to_string(k++));
    if (picture.empty()) continue;
    const Json& sc = st["scalogram"];
    h += "<h2>Scalogram, " + name + "</h2>\n<p>|W(t, f)| of the " +
         escape_html(sc.value("quantity", "response")) +
         " (complex Morlet, w0 = " + fmt("%g", sc.value("w0", 0.0)) + ", " +
         std::to_string(sc["t_s"].size()) + " x " + std::to_string(sc["f_hz"].size()) +
         " cells), " + fmt("%g", kScalogramRangeDb) +
         " dB of colour below the largest cell; dotted: where the Bode points were read.</p>\n" +
         picture + "\n";
  }
  h += "</body></html>\n";
  return h;
}

std::string report_json_text(const Json& report) {
  std::string out;
  write_json(report, 0, out);
  return out + "\n";
}

void write_short_report(const std::string& run_dir, const std::string& run_id,
                        const std::string& state, const std::string& reason) {
  write_file_atomically((fs::path(run_dir) / "report.json").string(),
                        Json({{"run_id", run_id},
                              {"state", state},
                              {"verdict", "error"},
                              {"reason", reason},
                              {"software_version", SWEEPBENCH_VERSION},
                              {"steps", Json::array()}})
                                .dump() +
                            "\n");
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
  write_file_atomically((fs::path(run_dir) / "report.json").string(), report_json_text(report));
}

}  // namespace sweepbench::daemon
