// The analysing state's work on one recorded step: its streams (daemon/analysis/run_analysis.h)
// analysed as the test says, the verdicts against its limits, and the cross-axis coupling of the
// two channels not aligned with the table.
#pragma once

#include "daemon/analysis/run_analysis.h"
#include "daemon/config/test_config.h"
#include "daemon/report/report.h"
#include "dsp/bode_analyzer.h"

namespace sweepbench::daemon {

// Fills `step`'s result, verdicts, validity, coupling, time sources and notes from its recording in
// step.dir. Throws (InputError, std::runtime_error) when the sensitive axis cannot be analysed;
// a cross axis that cannot be analysed costs only its own coupling figure (a coupling limit is
// then not evaluated, so the step is invalid, not failed), noted in step.notes.
// The bench's validity limits judge the measurement (daemon/report/validity.h); the unit at
// rest (step.rest, recorded before the sweep) is judged with the test's limits. A step whose
// sweep was skipped (step.swept false) gets only its rest verdicts.
// `reference`: the step recording's reference already loaded (load_run_reference of step.dir,
// shared by the units of a step); null: read here.
void analyse_step(const TestConfig& test, const ValidityLimits& validity, StepReport& step,
                  const RunReference* reference = nullptr);

// The rest window just recorded (sweep.rest_s): step.rest (or step.rest_problem) from it, and
// what the "rest" event says: {"axes": [{axis, bias_dps, noise_density_dps_per_rthz, stuck}],
// "problem", "failed": [the texts of the rest limits that failed]}.
nlohmann::json analyse_rest_window(const TestConfig& test, const RestCapture& capture,
                                   StepReport& step);

}  // namespace sweepbench::daemon
