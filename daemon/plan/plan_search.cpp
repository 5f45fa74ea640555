// plan_sweep(): the candidates (the test's own duration, halvings down to the floor, a
// bisection between the last that met and the first that did not) and what was assumed.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "daemon/plan/planner.h"

namespace sweepbench::daemon::plan {

namespace {

// The most samples one synthetic recording may simulate (reference + IMU internal): about
// 2.8 hours of a 2 kHz reference and a 2 kHz IMU, some 0.6 GB in memory.
constexpr double kMaxSyntheticSamples = 4e7;

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

double round_ms(double s) {
  return std::round(s * 1000.0) / 1000.0;
}

void check_options(const PlanOptions& o) {
  if (!std::isfinite(o.max_sigma_fraction) || o.max_sigma_fraction <= 0.0 ||
      o.max_sigma_fraction > 1.0)
    throw PlanError("--max-sigma-fraction: must be a number in (0, 1] (got " +
                    fmt("%g", o.max_sigma_fraction) + ")");
  if (!std::isfinite(o.validity_headroom) || o.validity_headroom < 0.0 ||
      o.validity_headroom >= 1.0)
    throw PlanError("--validity-headroom: must be a number in [0, 1) (got " +
                    fmt("%g", o.validity_headroom) + ")");
  if (!std::isfinite(o.min_duration_s) || o.min_duration_s <= 0.0 ||
      o.min_duration_s > kMaxSweepDurationS)
    throw PlanError("--min-duration-s: must be a number in (0, " + fmt("%g", kMaxSweepDurationS) +
                    "] s (got " + fmt("%g", o.min_duration_s) + ")");
  if (!std::isfinite(o.refine_relative) || o.refine_relative <= 0.0 || o.refine_relative >= 1.0)
    throw PlanError("refine_relative: must be in (0, 1)");
  if (o.recordings < 1 || o.recordings > 100)
    throw PlanError("--recordings: must be an integer in [1, 100] (got " +
                    std::to_string(o.recordings) + ")");
}

void check_size(const PlanInputs& in, std::uint64_t seed) {
  const sim::Scenario sc = candidate_scenario(in.test, in.model, in.test.sweep.duration_s, seed);
  const double samples =
      sc.sweep.total_duration_s() * (sc.reference.rate_hz + sc.imu.internal_rate_hz);
  if (!(samples <= kMaxSyntheticSamples))
    throw PlanError("the test's sweep (" + fmt("%g", sc.sweep.total_duration_s()) +
                    " s of motion) with unit model " + in.model.file + " would take " +
                    fmt("%.3g", samples) + " simulated samples; plan synthesises at most " +
                    fmt("%.3g", kMaxSyntheticSamples) + " per recording");
}

std::string json_text(const nlohmann::json& j) {
  return j.dump();
}

std::vector<std::string> assumptions(const PlanInputs& in, const PlanResult& r) {
  const TestConfig& t = in.test;
  std::vector<std::string> a;
  a.push_back("the unit is unit model " + in.model.file + "'s imu " + json_text(in.model.imu) +
              " seen through its reference " + json_text(in.model.reference) +
              (in.model.table.empty() ? std::string(" and the scenario's default table (1 s "
                                                    "raised-cosine ramp, perfect tracking)")
                                      : " and table " + json_text(in.model.table) +
                                            " (its amplitude replaced by the test's)"));
  if (!in.model.ignored.empty()) {
    std::string keys;
    for (const auto& k : in.model.ignored) keys += (keys.empty() ? "" : ", ") + k;
    a.push_back("ignored in the unit model (the test's sweep is planned): " + keys);
  }
  a.push_back("each candidate keeps the test's law, band " + fmt("%g", t.sweep.f_start_hz) + "-" +
              fmt("%g", t.sweep.f_end_hz) + " Hz, amplitude, pre-roll " +
              fmt("%g", t.sweep.preroll_s) + " s and post-roll " + fmt("%g", t.sweep.postroll_s) +
              " s; only the sweep's duration changes");
  a.push_back(std::to_string(r.options.recordings) +
              " synthetic recording(s) per candidate (noise seeds " + std::to_string(r.seed) +
              " on), each analysed, judged and checked as the daemon does; a limit's predicted "
              "sigma is the rms of the sigmas the analyser reports on them, its outcome and "
              "each validity check the worst of them");
  a.push_back("the bench's known latencies are subtracted as the daemon does: imu " +
              fmt("%g", in.imu_latency_s) + " s, adc " + fmt("%g", in.adc_latency_s) + " s");
  a.push_back(
      "every step has the same chain and noise (the unit model's sensitive axis, as "
      "mounted); the table time counts all " +
      std::to_string(t.steps.size()) + " step(s), each with its rest of " +
      fmt("%g", t.sweep.rest_s) + " s");
  a.push_back(
      "tolerance: gains[i] its tolerance_db; every other limit the margin the unit model "
      "has to it on the test's own duration (a one-sided bound: expected value minus "
      "the bound; a mask: its worst point's)");
  a.push_back(
      "a candidate meets the spec when each of its recordings covers the analysis band, "
      "every limit passes with guard_sigma " +
      fmt("%g", t.limits.guard_sigma) +
      " and has sigma <= " + fmt("%g", r.options.max_sigma_fraction) +
      " x tolerance, and the bench's validity checks pass with " +
      fmt("%g", 100.0 * r.options.validity_headroom) +
      " % of each limit to spare (the synthetic table is not the bench's)");
  a.push_back(
      "a shorter sweep is taken to be no better once one fails: halving stops at the "
      "first failure (or the floor " +
      fmt("%g", r.options.min_duration_s) + " s), then bisection to " +
      fmt("%g", 100.0 * r.options.refine_relative) + " %");
  if (t.limits.max_cross_coupling_pct || t.limits.has_rest_limits())
    a.push_back(
        "not planned: max_cross_coupling_pct and the rest limits (the coupling needs the "
        "cross axes' own chain; the unit at rest does not depend on the sweep)");
  a.push_back(
      "the table's motion limits are not checked here (the sweep's peaks depend on its "
      "band and amplitude, not on its duration); the daemon checks them before a run");
  return a;
}

}  // namespace

PlanResult plan_sweep(const PlanInputs& in, const PlanOptions& options) {
  check_options(options);
  PlanResult r;
  r.options = options;
  r.seed = options.seed.value_or(in.model.seed);
  check_size(in, r.seed);
  std::vector<LimitPrediction> nominal;
  auto eval = [&](double d) {
    r.candidates.push_back(predict_candidate(in, d, r.seed, options.recordings));
    if (r.candidates.size() == 1) nominal = r.candidates.front().limits;
    assess(r.candidates.back(), in.test, nominal, options.max_sigma_fraction,
           options.validity_headroom);
    return r.candidates.back().meets;
  };
  double best = in.test.sweep.duration_s;
  if (eval(best)) {
    std::optional<double> failed;
    const double floor_s = std::min(options.min_duration_s, best);
    while (best > floor_s && !failed) {
      const double next = std::max(round_ms(best / 2.0), floor_s);
      if (eval(next))
        best = next;
      else
        failed = next;
    }
    while (failed && (best - *failed) / best > options.refine_relative) {
      const double mid = round_ms(0.5 * (best + *failed));
      if (mid <= *failed || mid >= best) break;
      if (eval(mid))
        best = mid;
      else
        failed = mid;
    }
  }
  std::stable_sort(
      r.candidates.begin(), r.candidates.end(),
      [](const Candidate& a, const Candidate& b) { return a.duration_s > b.duration_s; });
  for (std::size_t i = 0; i < r.candidates.size(); ++i)
    if (r.candidates[i].meets &&
        (!r.proposal || r.candidates[i].duration_s < r.candidates[*r.proposal].duration_s))
      r.proposal = i;
  r.assumptions = assumptions(in, r);
  return r;
}

}  // namespace sweepbench::daemon::plan
