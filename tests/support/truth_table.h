// benchsim's truth.json tables ("points", "imu_points": [{"f_hz", "mag_db", "phase_deg"}...],
// 400 log-spaced rows) read at any frequency, for the end-to-end tests' comparisons.
#pragma once

#include <cstddef>
#include <nlohmann/json.hpp>

namespace sweepbench::testing {

// Linear in f between the two rows around f_hz; the last row's value above the table.
inline double truth_at(const nlohmann::json& points, double f_hz, const char* key) {
  for (std::size_t i = 1; i < points.size(); ++i) {
    const double f0 = points[i - 1]["f_hz"], f1 = points[i]["f_hz"];
    if (f_hz <= f1) {
      const double w = (f_hz - f0) / (f1 - f0);
      return points[i - 1][key].get<double>() * (1 - w) + points[i][key].get<double>() * w;
    }
  }
  return points.back()[key];
}

}  // namespace sweepbench::testing
