#include "daemon/run/step_analysis.h"

#include <optional>

#include "daemon/analysis/run_analysis.h"

namespace sweepbench::daemon {

namespace {

// The unit at rest's verdicts, or one not evaluated when its limits could not be judged.
std::vector<LimitVerdict> rest_verdicts(const TestConfig& test, const StepReport& r) {
  if (!test.limits.has_rest_limits()) return {};
  if (r.rest.empty()) {
    LimitVerdict v;
    v.limit = "rest";
    v.guard_sigma = test.limits.guard_sigma;
    v.text = r.rest_problem.empty() ? "the unit at rest was not recorded" : r.rest_problem;
    return {v};
  }
  return judge_rest(test.limits, r.rest);
}

}  // namespace

void analyse_step(const TestConfig& test, const ValidityLimits& validity, StepReport& r,
                  const RunReference* reference) {
  if (!r.swept) {
    r.analysed = true;
    r.verdicts = rest_verdicts(test, r);
    return;
  }
  std::optional<RunReference> own;
  if (reference == nullptr) reference = &own.emplace(load_run_reference(r.dir));
  RunStreams streams = load_run_response(r.dir, *reference, -1, r.stream);
  for (double& v : streams.response.values) v *= r.step.sign;
  std::vector<double> at_hz;
  for (const auto& g : test.limits.gains) at_hz.push_back(g.f_hz);
  r.result =
      analyze_gridded(streams.reference, streams.response, bode_options(test.analysis), at_hz);
  r.analysed = true;
  r.verdicts = judge(test.limits, r.result);
  r.validity = check_validity(validity, test.sweep, r.result);
  // Cross-axis coupling: unsigned ratios against the same reference over the sensitive axis'
  // valid band (no mounting sign).
  std::vector<std::string> coupling_problems;
  for (int other = 0; other < 3; ++other) {
    if (other == r.step.axis) continue;
    try {
      const RunStreams cross = load_run_response(r.dir, *reference, other, r.stream);
      r.coupling.push_back(analyze_coupling(streams.reference, cross.response,
                                            bode_options(test.analysis), axis_name(other),
                                            r.result.summary, at_hz));
    } catch (const std::exception& e) {
      coupling_problems.push_back(std::string("coupling of axis ") + axis_name(other) +
                                  " not analysed: " + e.what());
      if (test.limits.max_cross_coupling_pct) {
        LimitVerdict v;
        v.limit = std::string("max_cross_coupling_pct.") + axis_name(other);
        v.text = coupling_problems.back();
        r.verdicts.push_back(v);
      }
    }
  }
  const auto coupling_verdicts = judge_coupling(test.limits, r.coupling);
  r.verdicts.insert(r.verdicts.end(), coupling_verdicts.begin(), coupling_verdicts.end());
  const auto at_rest = rest_verdicts(test, r);
  r.verdicts.insert(r.verdicts.end(), at_rest.begin(), at_rest.end());
  r.time_source_reference = streams.time_source_reference;
  r.time_source_response = streams.time_source_response;
  r.notes = streams.notes;
  r.notes.insert(r.notes.end(), coupling_problems.begin(), coupling_problems.end());
}

nlohmann::json analyse_rest_window(const TestConfig& test, const RestCapture& capture,
                                   StepReport& r) {
  try {
    r.rest = analyse_rest(capture, test.analysis.f_min_hz, test.analysis.f_max_hz);
  } catch (const std::exception& e) {
    r.rest_problem = std::string("the unit at rest could not be read: ") + e.what();
  }
  nlohmann::json axes = nlohmann::json::array();
  for (const auto& a : r.rest)
    axes.push_back({{"axis", axis_name(a.axis)},
                    {"bias_dps", a.noise.bias},
                    {"noise_density_dps_per_rthz", a.noise.noise_density},
                    {"stuck", a.noise.stuck}});
  nlohmann::json failed = nlohmann::json::array();
  for (const auto& v : judge_rest(test.limits, r.rest))
    if (v.outcome == LimitOutcome::fail) failed.push_back(v.text);
  return {{"axes", axes}, {"problem", r.rest_problem}, {"failed", failed}};
}

}  // namespace sweepbench::daemon
