// The states of a daemon run as clients see them (status "state", events "from"/"to"):
//
//   idle -> arming -> sweeping -> settling -> analysing -> done
//                \-------\----------\-----------\-----> aborted (operator abort, SIGTERM, e-stop)
//                 \-------\----------\-----------\----> fault   (device error, lost heartbeat,
//                                                       lost IMU stream, table fault, disk)
// then back to idle for the next run. The machine behind them: daemon/run/run_machine.h.
#pragma once

namespace sweepbench::daemon {

enum class RunState { idle, arming, sweeping, settling, analysing, done, aborted, fault };
const char* to_string(RunState state);

}  // namespace sweepbench::daemon
