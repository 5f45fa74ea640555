// Internal to daemon/report/: the text helpers its pieces share (the verdicts' one-line texts,
// report.html, its SVG plots). Not part of the report interface; users include
// daemon/report/report.h.
#pragma once

#include <string>

namespace sweepbench::daemon::report_detail {

// x through a printf format that takes one double ("%.3f", "%g", "%+.2f ppm").
std::string fmt(const char* format, double x);

// s with &, <, > and " as entities: safe in HTML text and in double-quoted attributes.
std::string escape_html(const std::string& s);

}  // namespace sweepbench::daemon::report_detail
