// sweepbenchd: the service that owns the bench and runs acceptance tests (docs/daemon.md).
//   sweepbenchd --bench BENCH.json [--endpoints FILE] [--socket PATH] [--socket-group GROUP]
// Start-up: read the bench config, take the bench (its lock), mark runs a previous daemon left
// unfinished as interrupted and index them (the history, the fleet outbox), self-check the bench
// (table limits, IMU rate), listen on the control socket, READY=1.
// SIGTERM/SIGINT: abort the active run (the table is stopped, the recorder flushed), exit 0.
// One daemon per bench: a second one on the same data_dir (or socket) refuses to start, naming
// the first one's pid, before it touches the table.
// Exit status: 0 after SIGTERM, 1 when start-up fails (self-check, another daemon), 2 on a bad
// config/usage.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <sys/signalfd.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "daemon/config/bench_config.h"
#include "daemon/record/disk.h"
#include "daemon/report/report.h"
#include "daemon/results/results_service.h"
#include "daemon/run/run_controller.h"
#include "daemon/service/control_socket.h"
#include "daemon/service/sd_notify.h"

namespace fs = std::filesystem;
using namespace sweepbench;

namespace {

// The last state transition a run recorded in its events.jsonl files (the run's own and its
// steps'), if it was a terminal one: the run ended, but its report could not be written.
std::optional<std::pair<std::string, std::string>> recorded_end(const fs::path& run_dir) {
  std::optional<std::pair<std::string, std::string>> end;
  std::vector<fs::path> files = {run_dir / "events.jsonl"};
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(run_dir, ec))
    if (e.is_directory()) files.push_back(e.path() / "events.jsonl");
  for (const auto& f : files) {
    std::ifstream in(f);
    std::string line;
    while (std::getline(in, line)) {
      const auto j = nlohmann::json::parse(line, nullptr, false);
      if (!j.is_object() || j.value("event", "") != "state" || !j.contains("to") ||
          !j["to"].is_string())
        continue;
      const std::string to = j["to"];
      if (to == "done" || to == "fault" || to == "aborted")
        end = {{to, j.contains("reason") && j["reason"].is_string() ? j["reason"].get<std::string>()
                                                                    : std::string()}};
    }
  }
  return end;
}

// The directories `sweepbench analyze --run` takes for this run: the run itself, or each of
// its step directories.
std::vector<fs::path> recorded_streams(const fs::path& run_dir) {
  if (fs::exists(run_dir / "config.json")) return {run_dir};
  std::vector<fs::path> steps;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(run_dir, ec))
    if (e.is_directory() && fs::exists(e.path() / "config.json")) steps.push_back(e.path());
  std::sort(steps.begin(), steps.end());
  return steps;
}

// A run directory without report.json that no daemon is running: the previous daemon died
// during it. Its streams are intact up to the last flush; say so in the run itself. A run
// that cannot be marked (a full disk) is left as it is and logged: the daemon starts anyway.
int mark_interrupted_runs(const std::string& runs_dir) {
  int marked = 0;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(runs_dir, ec)) {
    if (!e.is_directory() || fs::exists(e.path() / "report.json")) continue;
    const std::string id = e.path().filename().string();
    try {
      std::string state = "interrupted";
      std::string reason;
      if (const auto end = recorded_end(e.path())) {
        // It ended (a fault, say) but its report could not be written: keep what it was.
        state = end->first == "done" ? "interrupted" : end->first;
        reason = end->second + (end->second.empty() ? "" : "; ") +
                 "its report could not be written (found at start-up)";
      } else {
        reason =
            "the daemon stopped during the run (found at start-up); the data up to its last "
            "flush is intact";
      }
      const auto dirs = recorded_streams(e.path());
      for (std::size_t k = 0; k < dirs.size(); ++k)
        reason += std::string(k == 0 ? ": re-analyse with " : ", ") + "`sweepbench analyze --run " +
                  dirs[k].string() + " --json " + (dirs[k] / "reanalysis.json").string() + "`";
      std::ofstream(e.path() / "events.jsonl", std::ios::app)
          << nlohmann::json({{"t_ns", 0}, {"event", "interrupted"}, {"reason", reason}}).dump()
          << "\n";
      daemon::write_short_report(e.path().string(), id, state, reason);
      spdlog::warn("run {}: {} (no report): marked", id, state);
      ++marked;
    } catch (const std::exception& ex) {
      spdlog::error("run {}: has no report and cannot be marked: {}", id, ex.what());
    }
  }
  return marked;
}

// One daemon per bench: an exclusive flock on <data_dir>/sweepbenchd.lock, held for the
// daemon's life (the kernel drops it when the process dies, however it dies). The file holds
// the owner's pid for the message. Returns the fd, or throws naming the other daemon's pid.
int lock_data_dir(const std::string& data_dir) {
  std::error_code ec;
  fs::create_directories(data_dir, ec);
  const std::string path = (fs::path(data_dir) / "sweepbenchd.lock").string();
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error(path + ": cannot open: " + std::strerror(errno));
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int e = errno;
    char buf[32] = {};
    const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
    ::close(fd);
    if (e == EWOULDBLOCK) {
      std::string pid = n > 0 ? std::string(buf, static_cast<std::size_t>(n)) : "unknown";
      while (!pid.empty() && (pid.back() == '\n' || pid.back() == ' ')) pid.pop_back();
      throw std::runtime_error("another sweepbenchd (pid " + pid + ") owns data_dir " + data_dir +
                               " (" + path + " is locked): refusing to start");
    }
    throw std::runtime_error(path + ": flock: " + std::strerror(e));
  }
  const std::string pid = std::to_string(::getpid()) + "\n";
  // A full disk must not keep the daemon from starting: the pid is only for messages.
  if (::ftruncate(fd, 0) != 0 || ::pwrite(fd, pid.data(), pid.size(), 0) < 0)
    spdlog::warn("{}: cannot write the pid: {}", path, std::strerror(errno));
  return fd;
}

// A control socket that answers belongs to a live daemon (perhaps with another data_dir):
// never take it over. Throws naming its owner's pid (SO_PEERCRED).
void refuse_live_socket(const std::string& path) {
  sockaddr_un addr{};
  if (path.size() >= sizeof(addr.sun_path)) return;  // ControlSocket names that error
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return;
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path.c_str(), sizeof(addr.sun_path) - 1);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0) {
    ucred cred{};
    socklen_t len = sizeof cred;
    const bool known = ::getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cred, &len) == 0;
    ::close(fd);
    throw std::runtime_error("control socket " + path + " is served by another process (pid " +
                             (known ? std::to_string(cred.pid) : std::string("unknown")) +
                             "): refusing to start");
  }
  ::close(fd);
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

struct DaemonOptions {
  std::string bench_path, endpoints, socket_path, socket_group, log_level = "info";
};

// The command line into o; an exit status when the daemon is not to start (0 after --help, 2 on
// a usage error, CLI11's message printed).
std::optional<int> parse_command_line(int argc, char** argv, DaemonOptions& o) {
  CLI::App app{"sweepbenchd: runs IMU frequency-response acceptance tests on a bench"};
  app.add_option("--bench", o.bench_path, "bench config JSON (config/benches/)")->required();
  app.add_option("--endpoints", o.endpoints, "benchsim endpoints file (overrides from_endpoints)");
  app.add_option("--socket", o.socket_path,
                 "control socket path (default <data_dir>/sweepbenchd.sock)");
  app.add_option("--socket-group", o.socket_group, "group owning the control socket (mode 0660)");
  app.add_option("--log-level", o.log_level, "trace, debug, info, warn, error");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  return std::nullopt;
}

// Signals are taken from a signalfd in the main loop; block them before any thread starts
// so no driver thread receives them. Returns the signalfd (SIGTERM, SIGINT).
int block_signals() {
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  signal(SIGPIPE, SIG_IGN);
  return signalfd(-1, &signals, SFD_CLOEXEC);
}

// The control socket as the run controller's events reach it: the controller exists before
// the socket and outlives it, so an event finds it under the mutex, or none.
struct EventRelay {
  std::mutex mutex;
  std::unique_ptr<daemon::ControlSocket> control;

  void publish(const nlohmann::json& event) {
    std::lock_guard lock(mutex);
    if (control) control->publish(event);
  }
};

// Once the bench is ours and before the run controller exists: the runs a previous daemon left
// unfinished marked interrupted, then every run the results index lacks (those, and runs whose
// daemon died between report and index) indexed and queued for the fleet database as a run's
// end does. Before the controller, because its results sender delivers what it finds queued
// when it starts; so `sweepbench history` shows them as soon as the daemon is up.
void settle_runs_left(const daemon::BenchConfig& bench) {
  const std::string runs_dir = (fs::path(bench.data_dir) / "runs").string();
  const int marked = mark_interrupted_runs(runs_dir);
  if (marked > 0) spdlog::warn("{} interrupted run(s) marked", marked);
  daemon::results::ResultsService::index_runs_left(bench, runs_dir);
}

// Start-up once the bench is ours and its runs settled: self-check, the control socket
// listening. false (logged, in STATUS) when it failed.
bool start_service(daemon::RunController& controller, EventRelay& relay, const DaemonOptions& o) {
  try {
    daemon::notify_status("self-check");
    controller.self_check();
    std::lock_guard lock(relay.mutex);
    relay.control =
        std::make_unique<daemon::ControlSocket>(o.socket_path, o.socket_group, controller);
    relay.control->start();
  } catch (const std::exception& e) {
    spdlog::error("start-up failed: {}", e.what());
    daemon::notify_status(std::string("start-up failed: ") + e.what());
    return false;
  }
  return true;
}

// Until SIGTERM or SIGINT: keep-alives at half the watchdog interval; STATUS follows the run
// state. On the signal the active run is aborted (the table stops, the recorder flushes) and
// this returns once the controller is idle.
void serve_until_signal(int sig_fd, daemon::RunController& controller) {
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
      return;
    }
    daemon::notify_watchdog();
    const std::string s = status_line(controller.status());
    if (s != last_status) {
      daemon::notify_status(s);
      last_status = s;
    }
  }
}

// STOPPING=1 should reach the manager before we exit; a manager that does not read gets 1 s.
void flush_notifications() {
  if (!daemon::notify_flush(std::chrono::seconds(1)))
    spdlog::warn("systemd notifications still queued at exit (the manager is not reading)");
  if (const auto n = daemon::notify_dropped(); n > 0)
    spdlog::warn("{} systemd notifications dropped (the manager was not reading)", n);
}

}  // namespace

int main(int argc, char** argv) {
  DaemonOptions o;
  if (const auto code = parse_command_line(argc, argv, o)) return *code;
  spdlog::set_level(spdlog::level::from_str(o.log_level));
  spdlog::set_pattern("%Y-%m-%dT%H:%M:%S.%e %^%l%$ %v");
  const int sig_fd = block_signals();

  daemon::BenchConfig bench;
  try {
    bench = daemon::load_bench_config(o.bench_path, o.endpoints);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 2;
  }
  if (o.socket_path.empty())
    o.socket_path = (fs::path(bench.data_dir) / "sweepbenchd.sock").string();

  // Before anything touches the bench (the self-check stops the table): is it someone else's?
  int lock_fd = -1;
  try {
    lock_fd = lock_data_dir(bench.data_dir);
    refuse_live_socket(o.socket_path);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    daemon::notify_status(std::string("start-up refused: ") + e.what());
    return 1;
  }

  settle_runs_left(bench);
  EventRelay relay;
  daemon::RunController controller(bench,
                                   [&](const nlohmann::json& event) { relay.publish(event); });
  if (!start_service(controller, relay, o)) return 1;
  spdlog::info("sweepbenchd {} ready: bench {}, socket {}", SWEEPBENCH_VERSION, bench.name,
               o.socket_path);
  daemon::notify_ready("idle; bench " + bench.name);

  serve_until_signal(sig_fd, controller);
  {
    std::lock_guard lock(relay.mutex);
    relay.control.reset();
  }
  flush_notifications();
  spdlog::info("sweepbenchd stopped");
  ::close(lock_fd);
  return 0;
}
