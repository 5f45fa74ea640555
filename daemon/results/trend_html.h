// `sweepbench stats --html OUT`: a self-contained page (no script, no external resource) with
// the metric of every selected step over time as an SVG scatter plot, the limits as dashed
// lines (the most recent run's), the points coloured by the run's verdict, and the statistics
// as a table beside it.
#pragma once

#include <string>
#include <vector>

#include "daemon/results/stats.h"

namespace sweepbench::daemon::results {

std::string trend_html(const std::string& title, const StatsResult& stats,
                       const std::vector<StatsRun>& runs);

}  // namespace sweepbench::daemon::results
