#include "daemon/plan/planner.h"

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <numbers>

#include "daemon/analysis/run_analysis.h"
#include "daemon/record/csv_stream.h"
#include "dsp/bode_metrics.h"

namespace sweepbench::daemon::plan {

namespace {

TimedStream to_stream(const std::vector<sim::TimedValue>& samples, double latency_s,
                      const std::string& name) {
  TimedStream s;
  s.path = name;
  s.t_s.reserve(samples.size());
  s.value.reserve(samples.size());
  for (const auto& v : samples) {
    s.t_s.push_back(v.t_s - latency_s);
    s.value.push_back(v.value);
  }
  return s;
}

const char* limit_unit(const std::string& limit) {
  if (limit.rfind("gains[", 0) == 0 || limit == "magnitude_mask" || limit == "max_peaking_db")
    return "dB";
  if (limit == "min_bandwidth_hz" || limit == "max_bandwidth_hz") return "Hz";
  return "deg";
}

std::optional<double> limit_frequency(const LimitVerdict& v, const TestConfig& test,
                                      const dsp::BodeSummary& s) {
  if (v.worst) return v.worst->f_hz;
  if (v.limit.rfind("gains[", 0) == 0) {
    const std::size_t i = std::stoul(v.limit.substr(6));
    if (i < test.limits.gains.size()) return test.limits.gains[i].f_hz;
  }
  if ((v.limit == "min_bandwidth_hz" || v.limit == "max_bandwidth_hz" ||
       v.limit == "phase_at_bandwidth_deg") &&
      s.bandwidth_hz)
    return *s.bandwidth_hz;
  return std::nullopt;
}

}  // namespace

PlanInputs make_inputs(const TestConfig& test, const BenchConfig& bench, const UnitModel& model) {
  if (!bench.adc)
    throw PlanError("bench config: " + bench.file +
                    ": adc: missing: the daemon's reference is the table's angle feedback");
  PlanInputs in;
  in.test = test;
  in.validity = bench.validity;
  in.imu_latency_s = bench.imu().latency_s;
  in.adc_latency_s = bench.adc->latency_s;
  in.model = model;
  return in;
}

SyntheticRun run_synthetic(const PlanInputs& in, double duration_s, std::uint64_t seed) {
  const sim::Scenario scenario = candidate_scenario(in.test, in.model, duration_s, seed);
  const sim::Recording rec = sim::simulate_recording(scenario);
  const TimedStream ref = to_stream(rec.reference, in.adc_latency_s, "synthetic reference");
  const TimedStream resp = to_stream(rec.response, in.imu_latency_s, "synthetic response");
  std::vector<double> at_hz;
  for (const auto& g : in.test.limits.gains) at_hz.push_back(g.f_hz);
  SyntheticRun run;
  run.result =
      analyze_recordings(ref, resp, bode_options(in.test.analysis), at_hz, BandCoverage::require);
  run.verdicts = judge(in.test.limits, run.result);
  SweepPlan sweep = in.test.sweep;
  sweep.duration_s = duration_s;
  run.validity = check_validity(in.validity, sweep, run.result);
  run.truth.emplace(rec.truth);
  return run;
}

std::optional<double> error_vs_truth(const PlanInputs& in, const SyntheticRun& run,
                                     const LimitVerdict& v) {
  if (!run.truth || !v.evaluated) return std::nullopt;
  const sim::Truth& truth = *run.truth;
  const double shift_s = in.imu_latency_s - in.adc_latency_s;
  const dsp::FrequencyResponse h = [&truth, shift_s](double f_hz) {
    return truth.response(f_hz) * std::polar(1.0, 2.0 * std::numbers::pi * f_hz * shift_s);
  };
  const dsp::BodeSummary& s = run.result.summary;
  if (v.limit.rfind("gains[", 0) == 0) {
    const std::size_t i = std::stoul(v.limit.substr(6));
    if (i >= in.test.limits.gains.size()) return std::nullopt;
    return v.measured - 20.0 * std::log10(std::abs(h(in.test.limits.gains[i].f_hz)));
  }
  const bool bw = v.limit == "min_bandwidth_hz" || v.limit == "max_bandwidth_hz";
  if ((!bw && v.limit != "phase_at_bandwidth_deg") || !s.bandwidth_hz || s.points.empty())
    return std::nullopt;
  const double lf_db = dsp::exact_low_frequency_gain_db(h, s.low_frequency_hz);
  const auto exact_bw = dsp::exact_bandwidth_hz(h, lf_db, s.valid_f_min_hz, s.valid_f_max_hz);
  if (!exact_bw) return std::nullopt;
  if (bw) return *s.bandwidth_hz - *exact_bw;
  const std::vector<double> at = {*exact_bw};
  return *s.phase_at_bandwidth_deg -
         dsp::exact_unwrapped_phase_deg(h, s.points.front().f_hz, at).front();
}

namespace {

int severity(const std::string& outcome) {
  if (outcome == "pass") return 0;
  if (outcome == "indeterminate") return 1;
  if (outcome == "fail") return 2;
  return 3;  // not_evaluated
}

LimitPrediction prediction_of(const PlanInputs& in, const SyntheticRun& run,
                              const LimitVerdict& v) {
  LimitPrediction p;
  p.limit = v.limit;
  p.unit = limit_unit(v.limit);
  p.f_hz = limit_frequency(v, in.test, run.result.summary);
  p.measured = v.measured;
  p.sigma = v.sigma;
  p.margin = v.margin;
  p.outcome = to_string(v.outcome);
  p.error = error_vs_truth(in, run, v);
  return p;
}

// Another recording's reading of the same limit: the worst outcome, the least margin, the sum
// of the squared sigmas (made an rms at the end).
void merge(LimitPrediction& into, const LimitPrediction& p) {
  if (severity(p.outcome) > severity(into.outcome)) into.outcome = p.outcome;
  into.margin = std::min(into.margin, p.margin);
  into.sigma += p.sigma * p.sigma;
  into.readings.push_back(p.measured);
}

std::optional<double> sample_sd(const std::vector<double>& v) {
  if (v.size() < 3) return std::nullopt;
  double mean = 0.0, ss = 0.0;
  for (double x : v) mean += x;
  mean /= static_cast<double>(v.size());
  for (double x : v) ss += (x - mean) * (x - mean);
  return std::sqrt(ss / static_cast<double>(v.size() - 1));
}

void merge(std::vector<ValidityCheck>& into, const std::vector<ValidityCheck>& checks) {
  for (const auto& c : checks) {
    ValidityCheck* same = nullptr;
    for (auto& i : into)
      if (i.check == c.check) same = &i;
    if (!same)
      into.push_back(c);
    else if ((same->ok && !c.ok) || (same->ok == c.ok && c.measured > same->measured))
      *same = c;
  }
}

}  // namespace

Candidate predict_candidate(const PlanInputs& in, double duration_s, std::uint64_t seed,
                            int recordings) {
  Candidate c;
  c.duration_s = duration_s;
  c.recordings = std::max(recordings, 1);
  const SweepPlan& s = in.test.sweep;
  c.table_s = static_cast<double>(in.test.steps.size()) *
              (s.rest_s + s.preroll_s + duration_s + s.postroll_s);
  for (int k = 0; k < c.recordings; ++k) {
    SyntheticRun run;
    try {
      run = run_synthetic(in, duration_s, seed + static_cast<std::uint64_t>(k));
    } catch (const PlanError&) {
      throw;
    } catch (const std::exception& e) {
      c.problem = e.what();
      c.analysed = false;
      c.limits.clear();
      return c;
    }
    c.analysed = true;
    for (const auto& v : run.verdicts) {
      const LimitPrediction p = prediction_of(in, run, v);
      LimitPrediction* same = nullptr;
      for (auto& l : c.limits)
        if (l.limit == p.limit) same = &l;
      if (same) {
        merge(*same, p);
      } else {
        c.limits.push_back(p);
        c.limits.back().sigma = p.sigma * p.sigma;
        c.limits.back().readings = {p.measured};
      }
    }
    merge(c.validity, run.validity);
  }
  for (auto& l : c.limits) {
    l.sigma = std::sqrt(l.sigma / c.recordings);
    l.spread = sample_sd(l.readings);
  }
  return c;
}

void assess(Candidate& c, const TestConfig& test, const std::vector<LimitPrediction>& nominal,
            double max_sigma_fraction, double validity_headroom) {
  c.why_not.clear();
  if (!c.analysed) c.why_not.push_back("not analysed: " + c.problem);
  for (auto& p : c.limits) {
    p.tolerance_basis = "nominal margin";
    p.tolerance = 0.0;
    if (p.limit.rfind("gains[", 0) == 0) {
      p.tolerance_basis = "tolerance_db";
      p.tolerance = test.limits.gains.at(std::stoul(p.limit.substr(6))).tolerance_db;
    } else {
      for (const auto& n : nominal)
        if (n.limit == p.limit && n.outcome != "not_evaluated") p.tolerance = n.margin;
    }
    p.fraction =
        p.tolerance > 0.0 ? p.sigma / p.tolerance : std::numeric_limits<double>::infinity();
    p.ok = p.outcome == "pass" && p.fraction <= max_sigma_fraction;
    if (p.outcome != "pass")
      c.why_not.push_back(p.limit + ": " + p.outcome + " on the synthetic recording");
    else if (p.tolerance <= 0.0)
      c.why_not.push_back(p.limit + ": no nominal margin (the unit model is not inside it)");
    else if (!p.ok)
      c.why_not.push_back(p.limit + ": sigma is " + std::to_string(p.fraction) +
                          " of its tolerance");
  }
  for (const auto& v : c.validity) {
    const double allowed = (1.0 - validity_headroom) * v.limit;
    if (!v.ok)
      c.why_not.push_back("validity " + v.check + ": " + v.text);
    else if (v.evaluated && v.measured > allowed)
      c.why_not.push_back("validity " + v.check + ": " + std::to_string(v.measured) + " " + v.unit +
                          " passes its limit " + std::to_string(v.limit) +
                          " without the headroom (at most " + std::to_string(allowed) + ")");
  }
  c.meets = c.analysed && c.why_not.empty();
}

}  // namespace sweepbench::daemon::plan
