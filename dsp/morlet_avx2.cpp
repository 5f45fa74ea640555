// The Morlet sums' inner loop with 4 samples per step, compiled with -mavx2 -mfma
// (dsp/CMakeLists.txt) and used only where the CPU has both (dsp/morlet.cpp checks at run time).
// Nothing else may live in this file: any code here may contain AVX2 instructions
// (dsp/morlet_kernel.h).
#if defined(SWEEPBENCH_MORLET_AVX2)
#define SWEEPBENCH_MORLET_KERNEL
#include "dsp/morlet_kernel.h"

namespace sweepbench::dsp::morlet_detail {

void sums_four_lanes_avx2(std::size_t frequencies, int derivatives, const SumsInput& in,
                          Sums& out) {
  sums_for<4>(frequencies, derivatives, in, out);
}

}  // namespace sweepbench::dsp::morlet_detail
#endif
