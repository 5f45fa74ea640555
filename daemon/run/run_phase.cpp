// The run machine's phases in words and the state a client sees in each
// (daemon/run/run_machine.h).
#include "daemon/run/run_machine.h"

namespace sweepbench::daemon {

const char* to_string(Phase phase) {
  switch (phase) {
    case Phase::confirm:
      return "confirm";
    case Phase::arm:
      return "arm";
    case Phase::stream_start:
      return "stream_start";
    case Phase::rest:
      return "rest";
    case Phase::sweep:
      return "sweep";
    case Phase::settle:
      return "settle";
    case Phase::analyse:
      return "analyse";
    case Phase::report:
      return "report";
    case Phase::done:
      return "done";
    case Phase::aborted:
      return "aborted";
    case Phase::fault:
      return "fault";
  }
  return "unknown";
}

std::optional<RunState> public_state(Phase phase) {
  switch (phase) {
    case Phase::confirm:
    case Phase::arm:
    case Phase::stream_start:
    case Phase::rest:
      return RunState::arming;
    case Phase::sweep:
      return RunState::sweeping;
    case Phase::settle:
      return RunState::settling;
    case Phase::analyse:
      return RunState::analysing;
    case Phase::report:
      return std::nullopt;
    case Phase::done:
      return RunState::done;
    case Phase::aborted:
      return RunState::aborted;
    case Phase::fault:
      return RunState::fault;
  }
  return std::nullopt;
}

}  // namespace sweepbench::daemon
