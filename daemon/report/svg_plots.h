// Internal to daemon/report/: the SVG pictures of report.html, drawn from report.json alone
// (daemon/report/report.h): a Bode panel (magnitude or phase over log f, every step's curve,
// the limits drawn) and a step's scalogram (a PNG of |W(t, f)| in a data: URI, with its axes,
// the instants the Bode points were read and a colour bar). Not part of the report interface.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace sweepbench::daemon::report_detail {

// A limit drawn on a Bode panel: a vertical line at frequency x (min bandwidth), a horizontal
// line at y0 (a phase bound), or an error bar from y0 to y1 at frequency x (a gain's tolerance).
struct Mark {
  enum Kind { vertical, horizontal, point_band } kind;
  double x = 0, y0 = 0, y1 = 0;
  std::string label;
};

// One Bode panel of report: x the analysis band (test.analysis f_min_hz..f_max_hz, log), y
// every step's points[key] ("mag_db", "phase_deg") and the marks, labelled y_label.
std::string svg_panel(const nlohmann::json& report, const char* key, const char* y_label,
                      const std::vector<Mark>& marks);

// The colour scale of the scalogram spans this much below its largest cell.
inline constexpr double kScalogramRangeDb = 60.0;

// The step's scalogram (report.json "scalogram"), or "" when it has none or it is malformed.
// id tells the SVG's colour gradient apart from the other steps'.
std::string svg_scalogram(const nlohmann::json& step, const std::string& id);

}  // namespace sweepbench::daemon::report_detail
