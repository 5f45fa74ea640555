// sweepbenchd: the service that owns the bench and runs acceptance tests (docs/daemon.md).
//   sweepbenchd --bench BENCH.json [--endpoints FILE] [--socket PATH] [--socket-group GROUP]
// Start-up: read the bench config, self-check the bench (table limits, IMU rate), mark runs a
// previous daemon left unfinished as interrupted, listen on the control socket, READY=1.
// SIGTERM/SIGINT: abort the active run (the table is stopped, the recorder flushed), exit 0.
// Exit status: 0 after SIGTERM, 1 when the bench self-check fails, 2 on a bad config/usage.
#include <poll.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/signalfd.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "daemon/bench_config.h"
#include "daemon/control_socket.h"
#include "daemon/offline_analysis.h"
#include "daemon/run_controller.h"
#include "daemon/sd_notify.h"

namespace fs = std::filesystem;
using namespace sweepbench;

namespace {

// A run directory without report.json that no daemon is running: the previous daemon died
// during it. Its streams are intact up to the last flush; say so in the run itself.
int mark_interrupted_runs(const std::string& runs_dir) {
  int marked = 0;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(runs_dir, ec)) {
    if (!e.is_directory() || fs::exists(e.path() / "report.json")) continue;
    const std::string id = e.path().filename().string();
    const std::string reason =
        "the daemon stopped during the run (found at start-up); the data "
        "up to its last flush is intact: re-analyse with "
        "`sweepbench analyze --run " +
        e.path().string() + "`";
    std::ofstream(e.path() / "events.jsonl", std::ios::app)
        << nlohmann::json({{"t_ns", 0}, {"event", "interrupted"}, {"reason", reason}}).dump()
        << "\n";
    daemon::write_file_atomically((e.path() / "report.json").string(),
                                  nlohmann::json({{"run_id", id},
                                                  {"state", "interrupted"},
                                                  {"verdict", "error"},
                                                  {"reason", reason},
                                                  {"software_version", SWEEPBENCH_VERSION},
                                                  {"steps", nlohmann::json::array()}})
                                          .dump(1) +
                                      "\n");
    spdlog::warn("run {}: interrupted (no report): marked", id);
    ++marked;
  }
  return marked;
}

std::string status_line(const nlohmann::json& s) {
  std::string line = s.value("state", std::string("idle"));
  if (s.value("active", false)) {
    line += " " + s.value("run_id", std::string());
    if (s.contains("elapsed_s") && s.contains("total_s"))
      line += " " + std::to_string(static_cast<int>(s["elapsed_s"].get<double>())) + "/" +
              std::to_string(static_cast<int>(s["total_s"].get<double>())) + " s";
  }
  return line;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"sweepbenchd: runs IMU frequency-response acceptance tests on a bench"};
  std::string bench_path, endpoints, socket_path, socket_group, log_level = "info";
  app.add_option("--bench", bench_path, "bench config JSON (config/benches/)")->required();
  app.add_option("--endpoints", endpoints, "benchsim endpoints file (overrides from_endpoints)");
  app.add_option("--socket", socket_path,
                 "control socket path (default <data_dir>/sweepbenchd.sock)");
  app.add_option("--socket-group", socket_group, "group owning the control socket (mode 0660)");
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  spdlog::set_level(spdlog::level::from_str(log_level));
  spdlog::set_pattern("%Y-%m-%dT%H:%M:%S.%e %^%l%$ %v");

  // Signals are taken from a signalfd in the main loop; block them before any thread starts
  // so no driver thread receives them.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  signal(SIGPIPE, SIG_IGN);
  const int sig_fd = signalfd(-1, &signals, SFD_CLOEXEC);

  daemon::BenchConfig bench;
  try {
    bench = daemon::load_bench_config(bench_path, endpoints);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 2;
  }
  if (socket_path.empty()) socket_path = (fs::path(bench.data_dir) / "sweepbenchd.sock").string();

  std::unique_ptr<daemon::ControlSocket> control;
  std::mutex control_mutex;
  daemon::RunController controller(bench, [&](const nlohmann::json& event) {
    std::lock_guard lock(control_mutex);
    if (control) control->publish(event);
  });
  try {
    daemon::notify_status("self-check");
    controller.self_check();
    const int marked = mark_interrupted_runs(controller.runs_dir());
    if (marked > 0) spdlog::warn("{} interrupted run(s) marked", marked);
    std::lock_guard lock(control_mutex);
    control = std::make_unique<daemon::ControlSocket>(socket_path, socket_group, controller);
    control->start();
  } catch (const std::exception& e) {
    spdlog::error("start-up failed: {}", e.what());
    daemon::notify_status(std::string("start-up failed: ") + e.what());
    return 1;
  }
  spdlog::info("sweepbenchd {} ready: bench {}, socket {}", SWEEPBENCH_VERSION, bench.name,
               socket_path);
  daemon::notify_ready("idle; bench " + bench.name);

  // Keep-alives at half the watchdog interval; STATUS follows the run state.
  int period_ms = 1000;
  if (const auto wd = daemon::watchdog_interval())
    period_ms = std::max<int>(50, static_cast<int>(wd->count() / 2000));
  std::string last_status;
  while (true) {
    pollfd p{sig_fd, POLLIN, 0};
    const int rc = ::poll(&p, 1, period_ms);
    if (rc > 0 && (p.revents & POLLIN)) {
      signalfd_siginfo info{};
      (void)!::read(sig_fd, &info, sizeof info);
      spdlog::info("signal {}: stopping (table stop, recorder flush)", strsignal(info.ssi_signo));
      daemon::notify_stopping("stopping: signal");
      controller.abort(info.ssi_signo == SIGTERM ? "SIGTERM" : "SIGINT");
      controller.wait_idle();
      break;
    }
    daemon::notify_watchdog();
    const std::string s = status_line(controller.status());
    if (s != last_status) {
      daemon::notify_status(s);
      last_status = s;
    }
  }
  {
    std::lock_guard lock(control_mutex);
    control.reset();
  }
  // STOPPING=1 should reach the manager before we exit; a manager that does not read gets 1 s.
  if (!daemon::notify_flush(std::chrono::seconds(1)))
    spdlog::warn("systemd notifications still queued at exit (the manager is not reading)");
  if (const auto n = daemon::notify_dropped(); n > 0)
    spdlog::warn("{} systemd notifications dropped (the manager was not reading)", n);
  spdlog::info("sweepbenchd stopped");
  return 0;
}
