// Checks of a strobe-timed stream shared by the e2e tests (tests/e2e/test_daemon_run.cpp,
// test_capture.cpp).
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "daemon/record/recorder.h"

namespace sweepbench::testing {

// The share of a recorded IMU stream's samples without a strobe edge (a few at the start of
// the recording and at its end, where an edge came before we listened or after the stop). The
// session's counters.strobe also count the stream's start before the recording (frames
// buffered before the GPIO line was listened to, a reader starting on a loaded host: relocks).
// The check that every recorded sample has its own edge is the phase bound against truth.
inline double unmatched_share_in_recording(const std::filesystem::path& imu_sbs) {
  const auto samples = sweepbench::daemon::read_rate_stream(imu_sbs.string()).samples;
  std::size_t n = 0;
  for (const auto& s : samples) n += s.t_strobe_ns < 0;
  return samples.empty() ? 1.0 : static_cast<double>(n) / static_cast<double>(samples.size());
}

// The session's strobe counters, sanity only (see unmatched_share_in_recording): a matcher that
// collapsed would leave most samples unmatched. Relocks are not bounded: on a loaded host the
// stream's start has been seen to cost up to 146 (two per sample that came out unmatched,
// before the recording; an open question, see the session 7 note on issue 13).
inline void expect_strobe_counters_sane(const nlohmann::json& strobe) {
  EXPECT_LT(strobe["unmatched"].get<int>(), std::max(20, strobe["matched"].get<int>() / 10))
      << strobe.dump();
  std::printf("strobe counters: %s\n", strobe.dump().c_str());
}

}  // namespace sweepbench::testing
