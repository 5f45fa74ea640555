// Internal to daemon/report/: the SVG pictures of report.html, drawn from report.json alone
// (daemon/report/report.h): a Bode panel (magnitude or phase over log f, every step's curve,
// the limits drawn) and a step's scalogram (a PNG of |W(t, f)| in a data: URI, with its axes,
// the instants the Bode points were read and a colour bar). Not part of the report interface.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

namespace sweepbench::daemon::report_detail {

// A limit drawn on a Bode panel: a vertical line at frequency x (min bandwidth), a horizontal
// line at y0 (a phase bound), or an error bar from y0 to y1 at frequency x (a gain's tolerance).
struct Mark {
  enum Kind { vertical, horizontal, point_band } kind;
  double x = 0, y0 = 0, y1 = 0;
  std::string label;
};

// A spec mask on a Bode panel: each bound as a dashed polyline through the breakpoints that
// carry it (straight in log f between them, as the verdict interpolates it), and the worst
// point of each step's verdict of the mask, coloured by its outcome.
struct MaskLine {
  std::vector<std::pair<double, double>> points;  // (f_hz, bound), increasing f
  std::string label;                              // "magnitude mask max"
};
struct MaskWorst {
  double f_hz = 0, value = 0;
  std::string outcome;  // "pass", "fail", "indeterminate", "not_evaluated"
  std::string label;    // the verdict's text
};
struct MaskDrawing {
  std::vector<MaskLine> lines;
  std::vector<MaskWorst> worst;
};

// The mask of the panel showing `key` from report.json: test.limits.magnitude_mask for
// "mag_db", test.limits.phase_mask for "phase_deg", and the worst points of the steps' verdicts
// of it. Empty when the test has no such mask (or the report is malformed there).
MaskDrawing mask_drawing(const nlohmann::json& report, const char* key);

// One Bode panel of report: x the analysis band (test.analysis f_min_hz..f_max_hz, log), y
// every step's points[key] ("mag_db", "phase_deg") with its +-2 sigma band (the points' own
// mag_sigma_db / phase_sigma_deg), the marks and the mask, labelled y_label; grey where no
// step's sweep covered the band (steps[].covered_band_hz).
std::string svg_panel(const nlohmann::json& report, const char* key, const char* y_label,
                      const std::vector<Mark>& marks, const MaskDrawing& mask = {});

// The colour scale of the scalogram spans this much below its largest cell.
inline constexpr double kScalogramRangeDb = 60.0;

// The step's scalogram (report.json "scalogram"), or "" when it has none or it is malformed.
// id tells the SVG's colour gradient apart from the other steps'.
std::string svg_scalogram(const nlohmann::json& step, const std::string& id);

}  // namespace sweepbench::daemon::report_detail
