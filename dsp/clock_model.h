// Clock model: the one include for users. Sample times of a nominally uniform stream come from
// a robust line index -> host time per segment (DESIGN.md "Time": the analysis uses model
// times, never raw arrival times); streams without indices get them inferred first.
//   clock_fit.h              fit_clock: the model, its delay models (symmetric, one_sided),
//                            step detection and segmentation, with measured costs and limits
//   clock_index_inference.h  infer_sample_indices: indices from timestamps alone
#pragma once

#include "dsp/clock_fit.h"              // IWYU pragma: export
#include "dsp/clock_index_inference.h"  // IWYU pragma: export
