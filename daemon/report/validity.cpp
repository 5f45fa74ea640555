#include "daemon/report/validity.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "daemon/report/report_text.h"

namespace sweepbench::daemon {

using report_detail::fmt;

namespace {

constexpr double kRampWindowSigmas = 3.0;
constexpr const char* kLowSnrReason = "signal-to-noise ratio below the limit";

ValidityCheck check_at_most(std::string name, double measured, double limit, std::string unit) {
  ValidityCheck c;
  c.check = std::move(name);
  c.evaluated = true;
  c.measured = measured;
  c.limit = limit;
  c.unit = std::move(unit);
  c.ok = measured <= limit;
  return c;
}

std::string verdict_word(const ValidityCheck& c) { return c.ok ? "within" : "over"; }

// A per-point check's result when no point could be judged: ok, not evaluated.
ValidityCheck not_judged(std::string name, double limit, std::string text) {
  ValidityCheck c;
  c.check = std::move(name);
  c.ok = true;
  c.limit = limit;
  c.unit = "%";
  c.text = std::move(text);
  return c;
}

ValidityCheck tracking_check(const ValidityLimits& limits, const SweepPlan& sweep,
                             const OfflineResult& result) {
  const bool angle = result.options.reference == dsp::ReferenceQuantity::angle;
  double worst = -1.0, worst_f = 0.0;
  const auto& points = result.summary.points;
  for (std::size_t i = 0; i < result.motion.size() && i < points.size(); ++i) {
    const dsp::MotionAtPoint& m = result.motion[i];
    const double f_hz = points[i].f_hz, t_s = points[i].t_s;
    if (!m.measured) continue;
    const double sigma_t = kMotionW0 / (2.0 * std::numbers::pi * f_hz);
    const double guard = limits.table_ramp_s + kRampWindowSigmas * sigma_t;
    if (t_s - guard < result.motion_first_s || t_s + guard > result.motion_last_s) continue;
    const double commanded_deg = sweep.commanded_angle_deg(f_hz);
    const double commanded = angle ? commanded_deg : commanded_deg * 2.0 * std::numbers::pi * f_hz;
    const double error = std::abs(m.amplitude / commanded - 1.0);
    if (error > worst) worst = error, worst_f = f_hz;
  }
  if (worst < 0.0)
    return not_judged("tracking_error_pct", limits.max_tracking_error_pct,
                      "table tracking error: no valid point away from the table's fade in and "
                      "out (validity.table_ramp_s " + fmt("%g", limits.table_ramp_s) +
                          " s), not judged");
  ValidityCheck c =
      check_at_most("tracking_error_pct", 100.0 * worst, limits.max_tracking_error_pct, "%");
  c.f_hz = worst_f;
  c.text = "table tracking error " + fmt("%.2f", c.measured) + " % at " + fmt("%.4g", worst_f) +
           " Hz (reference amplitude against the commanded), " + verdict_word(c) +
           " the bench's max " + fmt("%g", c.limit) + " %";
  return c;
}

ValidityCheck thd_check(const ValidityLimits& limits, const OfflineResult& result) {
  double worst = -1.0, worst_f = 0.0;
  for (std::size_t i = 0; i < result.motion.size() && i < result.summary.points.size(); ++i)
    if (const auto& m = result.motion[i]; m.measured && m.thd > worst)
      worst = m.thd, worst_f = result.summary.points[i].f_hz;
  if (worst < 0.0)
    return not_judged("thd_pct", limits.max_thd_pct,
                      "table motion distortion: no valid point to read it at, not judged");
  ValidityCheck c = check_at_most("thd_pct", 100.0 * worst, limits.max_thd_pct, "%");
  c.f_hz = worst_f;
  c.text = "table motion distortion (THD of harmonics 2-5 in the reference) " +
           fmt("%.3f", c.measured) + " % at " + fmt("%.4g", worst_f) + " Hz, " + verdict_word(c) +
           " the bench's max " + fmt("%g", c.limit) + " %";
  return c;
}

ValidityCheck low_snr_check(const ValidityLimits& limits, const OfflineResult& result) {
  std::size_t in_band = 0, low = 0;
  auto count = [&](const dsp::BodePoint& p) {
    if (p.f_hz < result.options.f_min_hz || p.f_hz > result.options.f_max_hz) return;
    ++in_band;
    if (p.reason == kLowSnrReason) ++low;
  };
  for (const auto& p : result.summary.points) count(p);
  for (const auto& p : result.summary.rejected) count(p);
  const double pct =
      in_band ? 100.0 * static_cast<double>(low) / static_cast<double>(in_band) : 0.0;
  ValidityCheck c = check_at_most("low_snr_points_pct", pct, limits.max_low_snr_points_pct, "%");
  c.text = std::to_string(low) + " of " + std::to_string(in_band) +
           " analysis points below the SNR floor (" + fmt("%.1f", pct) + " %), " +
           verdict_word(c) + " the bench's max " + fmt("%g", c.limit) + " %";
  return c;
}

ValidityCheck lost_check(const ValidityLimits& limits, const OfflineResult& result) {
  const auto lost = static_cast<double>(result.reference.lost + result.response.lost);
  ValidityCheck c =
      check_at_most("lost_samples", lost, static_cast<double>(limits.max_lost_samples), "samples");
  c.text = std::to_string(result.reference.lost) + " reference and " +
           std::to_string(result.response.lost) +
           " response samples missing from their clock grids, " + verdict_word(c) +
           " the bench's max " + std::to_string(limits.max_lost_samples);
  return c;
}

ValidityCheck clock_check(const ValidityLimits& limits, const OfflineResult& result) {
  const double residual_us = 1e6 * std::max(result.reference.jitter_s, result.response.jitter_s);
  ValidityCheck c =
      check_at_most("clock_residual_us", residual_us, limits.max_clock_residual_us, "us");
  c.text = "clock-fit residual " + fmt("%.1f", 1e6 * result.reference.jitter_s) +
           " us (reference), " + fmt("%.1f", 1e6 * result.response.jitter_s) +
           " us (response), " + verdict_word(c) + " the bench's max " + fmt("%g", c.limit) + " us";
  return c;
}

}  // namespace

std::vector<ValidityCheck> check_validity(const ValidityLimits& limits, const SweepPlan& sweep,
                                          const OfflineResult& result) {
  return {tracking_check(limits, sweep, result), thd_check(limits, result),
          low_snr_check(limits, result), lost_check(limits, result), clock_check(limits, result)};
}

std::vector<LimitVerdict> judge_rest(const AcceptanceLimits& limits,
                                     const std::vector<AxisRest>& rest) {
  std::vector<LimitVerdict> out;
  const double g = limits.guard_sigma;
  for (const auto& a : rest) {
    const std::string axis = axis_name(a.axis);
    const dsp::RestNoise& n = a.noise;
    auto verdict = [&](const std::string& name, double measured, double bound, double margin,
                       double sigma) {
      LimitVerdict v;
      v.limit = "rest." + name + "." + axis;
      v.guard_sigma = g;
      v.measured = measured;
      v.bound = bound;
      v.margin = margin;
      v.sigma = sigma;
      v.set_outcome(guard_outcome(margin, sigma, g));
      return v;
    };
    if (limits.max_bias_dps) {
      LimitVerdict v = verdict("max_bias_dps", n.bias, *limits.max_bias_dps,
                               *limits.max_bias_dps - std::abs(n.bias), n.bias_sigma);
      v.text = "axis " + axis + " at rest: bias " + fmt("%+.4g", n.bias) + " deg/s vs max +-" +
               fmt("%g", *limits.max_bias_dps) + " deg/s (sigma " + fmt("%.2g", n.bias_sigma) +
               " deg/s, " + std::to_string(n.samples) + " samples)";
      out.push_back(v);
    }
    const std::string density = "noise density " + fmt("%.4g", n.noise_density) +
                                " deg/s/sqrt(Hz) over " + fmt("%.3g", n.band_f_lo_hz) + "-" +
                                fmt("%.4g", n.band_f_hi_hz) + " Hz";
    if (limits.max_noise_density_dps_per_rthz) {
      const double max = *limits.max_noise_density_dps_per_rthz;
      LimitVerdict v = verdict("max_noise_density_dps_per_rthz", n.noise_density, max,
                               max - n.noise_density, n.noise_density_sigma);
      v.text = "axis " + axis + " at rest: " + density + " vs max " + fmt("%g", max) +
               " (sigma " + fmt("%.2g", n.noise_density_sigma) + ")";
      out.push_back(v);
    }
    if (limits.min_noise_density_dps_per_rthz) {
      const double min = *limits.min_noise_density_dps_per_rthz;
      LimitVerdict v = verdict("min_noise_density_dps_per_rthz", n.noise_density, min,
                               n.noise_density - min, n.noise_density_sigma);
      if (n.stuck) v.set_outcome(LimitOutcome::fail);
      v.text = "axis " + axis + " at rest: " +
               (n.stuck ? "stuck at " + fmt("%.6g", n.bias) + " deg/s (every sample the same): "
                        : std::string()) +
               density + " vs min " + fmt("%g", min) + (n.noise_density < min ? ": dead axis" : "");
      out.push_back(v);
    }
  }
  return out;
}

std::vector<AxisRest> analyse_rest(const RestCapture& capture, double f_lo_hz, double f_hi_hz) {
  std::vector<AxisRest> out;
  const double f_hi = std::min(f_hi_hz, 0.5 * capture.rate_hz);
  for (int axis = 0; axis < 3; ++axis)
    out.push_back({axis, dsp::rest_noise(capture.values[axis], capture.rate_hz, f_lo_hz, f_hi)});
  return out;
}

}  // namespace sweepbench::daemon
