// Runs benchsim as a child process for tests that talk to it as independent clients.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "tests/support/short_scenario.h"

namespace sweepbench::sim::testing {

inline std::string benchsim_binary() { return std::string(SWEEPBENCH_BINARY_DIR) + "/sim/benchsim"; }

// A scratch directory removed at the end of the test.
class ScratchDir {
 public:
  ScratchDir() {
    char tmpl[] = "/tmp/benchsim-test-XXXXXX";
    if (mkdtemp(tmpl) == nullptr) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~ScratchDir() {
    if (std::getenv("SWEEPBENCH_KEEP_SCRATCH") != nullptr) return;  // for a post-mortem
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path write(const std::string& name, const std::string& text) const {
    std::ofstream(path_ / name) << text;
    return path_ / name;
  }

 private:
  std::filesystem::path path_;
};

struct RunResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};

// Runs benchsim to completion with `args`, capturing stdout and stderr.
inline RunResult run_benchsim(const std::vector<std::string>& args, const ScratchDir& dir) {
  const auto out_file = dir.path() / "stdout.txt";
  const auto err_file = dir.path() / "stderr.txt";
  const pid_t pid = fork();
  if (pid == 0) {
    const int o = open(out_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int e = open(err_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(o, 1);
    dup2(e, 2);
    std::vector<char*> argv;
    std::string bin = benchsim_binary();
    argv.push_back(bin.data());
    std::vector<std::string> copy = args;
    for (auto& a : copy) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(bin.c_str(), argv.data());
    _exit(127);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  RunResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::stringstream o, e;
  o << std::ifstream(out_file).rdbuf();
  e << std::ifstream(err_file).rdbuf();
  r.out = o.str();
  r.err = e.str();
  return r;
}

// benchsim in live mode; the endpoints are parsed once it listens. SIGTERM at destruction.
class LiveBenchsim {
 public:
  LiveBenchsim(const std::string& scenario_json, const ScratchDir& dir) {
    const auto scenario = dir.write("scenario.json", scenario_json);
    const auto endpoints = dir.path() / "endpoints.json";
    err_file_ = dir.path() / "live-stderr.txt";
    pid_ = fork();
    if (pid_ == 0) {
      const int e = open(err_file_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int o = open("/dev/null", O_WRONLY);
      dup2(o, 1);
      dup2(e, 2);
      execl(benchsim_binary().c_str(), "benchsim", "--scenario", scenario.c_str(), "--endpoints",
            endpoints.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    for (int i = 0; i < 200 && !std::filesystem::exists(endpoints); ++i) {
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        throw std::runtime_error("benchsim exited early: " + stderr_text());
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    std::ifstream in(endpoints);
    if (!in) throw std::runtime_error("benchsim wrote no endpoints: " + stderr_text());
    in >> endpoints_;
  }
  ~LiveBenchsim() { terminate(); }
  // SIGTERM and wait; returns the exit code.
  int terminate() {
    if (pid_ <= 0) return exit_code_;
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return exit_code_;
  }
  const nlohmann::json& endpoints() const { return endpoints_; }
  // A scenario with imus: endpoints()["imus"], one object per position in scenario order
  // (docs/benchsim.md); throws when the scenario has none.
  const nlohmann::json& imus() const { return endpoints_.at("imus"); }
  // The entry of `position` in imus(); throws std::out_of_range when there is none.
  const nlohmann::json& imu(const std::string& position) const {
    for (const auto& e : imus())
      if (e.at("position") == position) return e;
    throw std::out_of_range("benchsim endpoints: no imus position " + position);
  }
  std::string stderr_text() const {
    std::stringstream s;
    s << std::ifstream(err_file_).rdbuf();
    return s.str();
  }

 private:
  std::filesystem::path err_file_;
  pid_t pid_ = -1;
  int exit_code_ = -1;
  nlohmann::json endpoints_;
};

// The shared short scenario (tests/support/short_scenario.h) cut to a 2 s sweep with short pre-
// and postroll and no transport latency, serving the IMU on CAN and the GPIO socket too.
inline nlohmann::json short_scenario() {
  return ::sweepbench::testing::short_scenario("benchsim-test", R"({
    "sweep": {"duration_s": 2, "preroll_s": 0.3, "postroll_s": 0.2},
    "imu": {"latency_s": null, "jitter_s": null},
    "transports": {"imu_can": {}},
    "gpio": {}
  })");
}

}  // namespace sweepbench::sim::testing
