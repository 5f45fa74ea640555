// The end-to-end daemon fixture shared by tests/e2e: benchsim live (tests/sim/benchsim_process.h),
// a bench config pointed at it, sweepbenchd started as a process with an emulated
// NOTIFY_SOCKET, and the `sweepbench` CLI run against its socket. Every wait is bounded.
#pragma once

#include <fcntl.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>

#include "tests/sim/benchsim_process.h"
#include "tests/support/modbus_test_client.h"
#include "tests/support/short_scenario.h"

namespace sweepbench::testing::daemon_e2e {

namespace fs = std::filesystem;

// One raw line to the control socket, one reply line back (or "" after timeout_ms).
inline std::string raw_request(const std::string& socket_path, const std::string& bytes,
                               int timeout_ms = 5000) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  std::strncpy(a.sun_path, socket_path.c_str(), sizeof a.sun_path - 1);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return "";
  }
  std::size_t sent = 0;
  while (sent < bytes.size()) {
    const ssize_t n = ::send(fd, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
    if (n <= 0) break;
    sent += static_cast<std::size_t>(n);
  }
  std::string reply;
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  while (reply.find('\n') == std::string::npos && std::chrono::steady_clock::now() < end) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    char buf[4096];
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n <= 0) break;
    reply.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  return reply.substr(0, reply.find('\n'));
}
using Json = nlohmann::json;
using sweepbench::sim::testing::LiveBenchsim;
using sweepbench::sim::testing::ModbusClient;
using sweepbench::sim::testing::ScratchDir;

inline const std::string kBin = std::string(SWEEPBENCH_BINARY_DIR) + "/daemon/";

inline Json scenario() {
  return ::sweepbench::testing::short_scenario("daemon-e2e");
}

inline Json shipped_test() {
  return Json::parse(
      std::ifstream(std::string(SWEEPBENCH_SOURCE_DIR) + "/config/tests/sim-short-x.json"));
}

inline std::string slurp(const fs::path& p) {
  std::stringstream s;
  s << std::ifstream(p).rdbuf();
  return s.str();
}

struct Cmd {
  int code = -1;
  std::string out;
  std::string err;
};

// The datagram socket systemd would listen on. Read continuously, as systemd does: a unix
// datagram queue holds only a few messages, and a full one blocks the sender's sd_notify.
class NotifySocket {
 public:
  explicit NotifySocket(const fs::path& path) : path_(path) {
    fd_ = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, path.c_str(), sizeof a.sun_path - 1);
    if (bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
      throw std::runtime_error("bind notify socket");
    reader_ = std::thread([this] {
      while (!stop_) {
        pollfd p{fd_, POLLIN, 0};
        if (poll(&p, 1, 50) <= 0) continue;
        char buf[4096];
        const ssize_t n = recv(fd_, buf, sizeof buf, 0);
        if (n <= 0) continue;
        std::lock_guard lock(mutex_);
        seen_.append(buf, static_cast<std::size_t>(n)).append("\n");
      }
    });
  }
  ~NotifySocket() {
    stop_ = true;
    reader_.join();
    close(fd_);
  }
  // Waits until a message containing `what` has arrived, at most timeout_ms.
  bool wait_for(const std::string& what, int timeout_ms) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    do {
      if (seen().find(what) != std::string::npos) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    } while (std::chrono::steady_clock::now() < end);
    return false;
  }
  std::string seen() const {
    std::lock_guard lock(mutex_);
    return seen_;
  }
  const fs::path& path() const { return path_; }
  void clear() {
    std::lock_guard lock(mutex_);
    seen_.clear();
  }

 private:
  fs::path path_;
  int fd_ = -1;
  std::atomic<bool> stop_{false};
  mutable std::mutex mutex_;
  std::string seen_;
  std::thread reader_;
};

class DaemonTest : public ::testing::Test {
 protected:
  // The CAN variant overrides these two.
  virtual const char* bench_file() const { return "sim-serial.json"; }
  virtual Json transports() const { return Json::parse(R"({"iio": {}})"); }
  virtual Json gpio() const { return nullptr; }  // the scenario's "gpio" section, if any
  virtual Json base_scenario() const { return scenario(); }
  virtual void adjust_bench(Json& /*bench*/) const {}

  void SetUp() override {
    Json sc = base_scenario();
    sc["transports"] = transports();
    if (!gpio().is_null()) sc["gpio"] = gpio();
    bench_ = std::make_unique<LiveBenchsim>(sc.dump(), dir_);
    const std::string src = SWEEPBENCH_SOURCE_DIR;
    Json b = Json::parse(std::ifstream(src + "/config/benches/" + bench_file()));
    b["data_dir"] = (dir_.path() / "data").string();
    b["from_endpoints"] = (dir_.path() / "endpoints.json").string();
    const auto layout = [&](Json& imu) {
      imu["layout"] = src + "/config/imus/" +
                      (imu["transport"] == "can" ? "default-can.json" : "default-serial.json");
    };
    if (b.contains("imus"))
      for (Json& imu : b["imus"]) layout(imu);
    else
      layout(b["imu"]);
    b["table"]["register_map"] = src + "/config/tables/generic.json";
    adjust_bench(b);
    dir_.write("bench.json", b.dump());
    socket_ = (dir_.path() / "d.sock").string();
    notify_ = std::make_unique<NotifySocket>(dir_.path() / "notify.sock");
    start_daemon();
  }
  void TearDown() override {
    stop_daemon(SIGTERM);
    notify_.reset();
  }

  void start_daemon() {
    const std::string log = (dir_.path() / "daemon.log").string();
    notify_->clear();  // READY=1 of a previous daemon must not count
    pid_ = fork();
    if (pid_ == 0) {
      const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      dup2(fd, 1);
      dup2(fd, 2);
      setenv("NOTIFY_SOCKET", notify_->path().c_str(), 1);
      setenv("WATCHDOG_USEC", "400000", 1);
      setenv("WATCHDOG_PID", std::to_string(getpid()).c_str(), 1);
      if (nofile_limit_ > 0) {  // as `prlimit --nofile=N` would
        const rlimit lim{static_cast<rlim_t>(nofile_limit_), static_cast<rlim_t>(nofile_limit_)};
        setrlimit(RLIMIT_NOFILE, &lim);
      }
      const std::string bench = (dir_.path() / "bench.json").string();
      execl((kBin + "sweepbenchd").c_str(), "sweepbenchd", "--bench", bench.c_str(), "--socket",
            socket_.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    ASSERT_TRUE(notify_->wait_for("READY=1", 15000)) << slurp(dir_.path() / "daemon.log");
  }
  // Returns the exit code.
  int stop_daemon(int sig) {
    if (pid_ <= 0) return exit_code_;
    kill(pid_, sig);
    int status = 0;
    for (int i = 0; i < 200; ++i) {  // 20 s bound, then kill so the suite cannot hang
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
        return exit_code_;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    ADD_FAILURE() << "sweepbenchd did not exit after signal " << sig << ":\n"
                  << slurp(dir_.path() / "daemon.log");
    kill(pid_, SIGKILL);
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return exit_code_ = -2;
  }

  Cmd cli(const std::string& args) {
    const auto out = dir_.path() / "cli.out", err = dir_.path() / "cli.err";
    const std::string cmd = "timeout 60 " + kBin + "sweepbench " + args + " --socket " + socket_ +
                            " > " + out.string() + " 2> " + err.string();
    const int rc = std::system(cmd.c_str());
    return {WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, slurp(out), slurp(err)};
  }
  std::string write_test(const Json& t) { return dir_.write("test.json", t.dump()).string(); }

  Json status() {
    const Cmd c = cli("status --json");
    return Json::parse(c.out)["status"];
  }
  // Polls status until pred or timeout; bounded.
  template <typename P>
  bool wait_status(P pred, int timeout_ms) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (std::chrono::steady_clock::now() < end) {
      if (pred(status())) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return false;
  }
  fs::path runs() const { return dir_.path() / "data" / "runs"; }
  double table(const char* point) {
    ModbusClient m(bench_->endpoints());
    return m.input(point);
  }

  ScratchDir dir_;
  std::unique_ptr<LiveBenchsim> bench_;
  std::unique_ptr<NotifySocket> notify_;
  std::string socket_;
  pid_t pid_ = -1;
  int exit_code_ = -1;
  int nofile_limit_ = 0;  // > 0: the daemon's RLIMIT_NOFILE (set before start_daemon())
};

}  // namespace sweepbench::testing::daemon_e2e
