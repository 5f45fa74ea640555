// The analysing state's work on one recorded step: its streams (daemon/analysis/run_analysis.h)
// analysed as the test says, the verdicts against its limits, and the cross-axis coupling of the
// two channels not aligned with the table.
#pragma once

#include "daemon/config/test_config.h"
#include "daemon/report/report.h"
#include "dsp/bode_analyzer.h"

namespace sweepbench::daemon {

// The analyser's options of a test's analysis plan (reference: the table's angle).
dsp::BodeOptions bode_options(const AnalysisPlan& plan);

// Fills `step`'s result, verdicts, coupling, time sources and notes from its recording in
// step.dir. Throws (InputError, std::runtime_error) when the sensitive axis cannot be analysed;
// a cross axis that cannot be analysed costs only its own coupling figure (a coupling limit is
// then not evaluated, so the step is invalid, not failed), noted in step.notes.
void analyse_step(const TestConfig& test, StepReport& step);

}  // namespace sweepbench::daemon
