// The client side of `sweepbench run/status/abort/confirm/list/report`: talks to sweepbenchd
// over its control socket (daemon/service/control_socket.h). The socket path is --socket, else
// $SWEEPBENCH_SOCKET, else /run/sweepbench/sweepbenchd.sock (the systemd unit's).
// Exit status of `run --wait` and `report` (the run's verdict, daemon/report/verdict.h): 0 pass,
// 1 fail, 2 error (bad input, daemon unreachable, refused, run aborted or faulted), 3 invalid (a
// limit could not be evaluated: a fixture or measurement problem, not the unit's), 4 retest (a
// limit inside its guard band). The other commands: 0 ok, 2 error.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

namespace CLI {
class App;
}

namespace sweepbench::daemon {

// Adds run, status, abort, confirm, list, report and reset to app (before app.parse()).
struct ClientCommands;
ClientCommands* add_client_commands(CLI::App& app);
// After app.parse(): runs the chosen client command; -1 when none of them was chosen.
int run_client_command(ClientCommands* commands);

std::string default_socket_path();

// The test config file for `run`, read under the control socket's limits
// (daemon/service/control_request.h). Throws std::runtime_error, one line naming the file: cannot open,
// invalid JSON, invalid UTF-8, too deep, a number beyond the double range (1e309), not an object.
nlohmann::json read_test_file(const std::string& path);

}  // namespace sweepbench::daemon
