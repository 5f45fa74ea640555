#include "daemon/cli/cli_client.h"

#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "daemon/service/control_request.h"

namespace sweepbench::daemon {

using Json = nlohmann::json;

struct ClientCommands {
  std::string socket_path;
  bool json = false;
  CLI::App* run = nullptr;
  std::string test_file;
  bool wait = false;
  std::string operator_name;               // the request's "operator" ("" = none)
  std::string expired_calibration_reason;  // its "override": {"expired_calibration": ...}
  CLI::App* status = nullptr;
  CLI::App* abort = nullptr;
  CLI::App* confirm = nullptr;
  CLI::App* list = nullptr;
  CLI::App* report = nullptr;
  std::string run_id;
  CLI::App* reset = nullptr;
};

namespace {

// `run --wait` and `report`: the verdict's exit status (cli_client.h).
constexpr int kExitPass = 0;
constexpr int kExitFail = 1;
constexpr int kExitError = 2;
constexpr int kExitInvalid = 3;
constexpr int kExitRetest = 4;

class Connection {
 public:
  explicit Connection(const std::string& path) : path_(path) {
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    if (path.size() >= sizeof addr.sun_path) throw std::runtime_error(path + ": path too long");
    std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
    if (fd_ < 0 || ::connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0)
      throw std::runtime_error("cannot reach sweepbenchd at " + path + ": " + std::strerror(errno) +
                               " (is the daemon running? --socket or $SWEEPBENCH_SOCKET)");
  }
  ~Connection() {
    if (fd_ >= 0) ::close(fd_);
  }
  void send(const Json& j) {
    const std::string line = j.dump(-1, ' ', false, Json::error_handler_t::replace) + "\n";
    std::size_t done = 0;
    while (done < line.size()) {
      const ssize_t n = ::send(fd_, line.data() + done, line.size() - done, MSG_NOSIGNAL);
      if (n <= 0) throw std::runtime_error(path_ + ": send: " + std::strerror(errno));
      done += static_cast<std::size_t>(n);
    }
  }
  // Next line as JSON; throws when the daemon closes the connection.
  Json receive() {
    while (true) {
      const auto pos = buf_.find('\n');
      if (pos != std::string::npos) {
        const std::string line = buf_.substr(0, pos);
        buf_.erase(0, pos + 1);
        return Json::parse(line);
      }
      char tmp[65536];
      const ssize_t n = ::read(fd_, tmp, sizeof tmp);
      if (n <= 0) throw std::runtime_error(path_ + ": the daemon closed the connection");
      buf_.append(tmp, static_cast<std::size_t>(n));
    }
  }
  Json request(const Json& j) {
    send(j);
    return receive();
  }

 private:
  std::string path_;
  int fd_ = -1;
  std::string buf_;
};

std::string num(const Json& v, const char* format) {
  if (!v.is_number()) return "--";
  char b[32];
  std::snprintf(b, sizeof b, format, v.get<double>());
  return b;
}

// A limit's outcome as the summary shows it: failures and what needs attention in capitals.
const char* outcome_word(const Json& v) {
  const std::string o = v.value("outcome", "");
  if (o == "pass") return "pass";
  if (o == "fail") return "FAIL";
  if (o == "indeterminate") return "RETEST";
  if (o == "not_evaluated") return "N/E";
  return v.value("pass", false) ? "pass" : "FAIL";  // a report from before outcomes
}

// A report's steps: per step its verdict and figures, the failed validity checks and every
// limit's line, indented by `pad`.
void print_steps(const Json& report, const std::string& pad) {
  for (const auto& st : report.value("steps", Json::array())) {
    std::printf("%saxis %s (sign %+d): ", pad.c_str(), st.value("axis", "?").c_str(),
                st.value("sign", 1));
    if (!st.value("analysed", false)) {
      std::printf("not analysed\n");
      continue;
    }
    if (!st.value("swept", true))
      std::printf("%s, sweep skipped: the unit failed at rest\n", st.value("verdict", "?").c_str());
    else
      std::printf("%s, bandwidth %s Hz, phase there %s deg\n", st.value("verdict", "?").c_str(),
                  num(st.value("bandwidth_hz", Json()), "%.3f").c_str(),
                  num(st.value("phase_at_bandwidth_deg", Json()), "%.2f").c_str());
    // A failed validity check (the measurement is bad: the step is invalid) first.
    for (const auto& c : st.value("validity", Json::array()))
      if (!c.value("ok", true))
        std::printf("%s  %-4s %-24s %s\n", pad.c_str(), "INV", c.value("check", "?").c_str(),
                    c.value("text", "").c_str());
    // One line per limit: outcome, limit, margin +- its guard (guard_sigma x sigma), the text.
    for (const auto& v : st.value("verdicts", Json::array())) {
      std::string margin = "n/a";
      if (v.value("evaluated", false)) {
        margin = num(v["margin"], "%.4g");
        if (v["sigma"].is_number() && v["guard_sigma"].is_number())
          margin += " (guard " +
                    num(Json(v["sigma"].get<double>() * v["guard_sigma"].get<double>()), "%.3g") +
                    ")";
      }
      std::printf("%s  %-4s %-24s margin %s  %s\n", pad.c_str(), outcome_word(v),
                  v.value("limit", "?").c_str(), margin.c_str(), v.value("text", "").c_str());
    }
  }
}

Json read_json_file(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) return Json();
  return Json::parse(in, nullptr, false);
}

// The run's line, then per unit of a several-unit run one verdict line ("unit <serial> at
// <position>: <verdict> (<state>)[: reason]") and its steps from its own report (run_dir is
// local: the socket is).
void print_summary(const Json& report, const std::filesystem::path& run_dir) {
  std::printf("run %s: %s (%s)%s%s\n", report.value("run_id", "?").c_str(),
              report.value("verdict", "error").c_str(), report.value("state", "?").c_str(),
              report.value("reason", "").empty() ? "" : ": ", report.value("reason", "").c_str());
  print_steps(report, "  ");
  for (const auto& u : report.value("units", Json::array())) {
    const std::string reason = u.value("reason", "");
    std::printf("  unit %s at %s: %s (%s)%s%s\n", u.value("serial_number", "?").c_str(),
                u.value("position", "?").c_str(), u.value("verdict", "error").c_str(),
                u.value("state", "?").c_str(), reason.empty() ? "" : ": ", reason.c_str());
    const Json unit = read_json_file(run_dir / u.value("report", ""));
    if (unit.is_object()) print_steps(unit, "    ");
  }
}

int exit_for(const std::string& verdict) {
  if (verdict == "pass") return kExitPass;
  if (verdict == "fail") return kExitFail;
  if (verdict == "invalid") return kExitInvalid;
  if (verdict == "retest") return kExitRetest;
  return kExitError;
}

int do_run(ClientCommands& c) {
  const Json test = read_test_file(c.test_file);
  Connection conn(c.socket_path);
  Json request{{"cmd", "run"}, {"test", test}, {"source", c.test_file}, {"subscribe", c.wait}};
  if (!c.operator_name.empty()) request["operator"] = c.operator_name;
  if (!c.expired_calibration_reason.empty())
    request["override"] = {{"expired_calibration", c.expired_calibration_reason}};
  const Json reply = conn.request(request);
  if (!reply.value("ok", false)) throw std::runtime_error(reply.value("error", "run refused"));
  const std::string run_id = reply["run_id"];
  if (!c.wait) {
    if (c.json)
      std::printf("%s\n", reply.dump().c_str());
    else
      std::printf("run %s started (%s)\n", run_id.c_str(), reply.value("run_dir", "").c_str());
    return kExitPass;
  }
  const bool tty = ::isatty(2);
  while (true) {
    const Json e = conn.receive();
    if (e.value("run_id", "") != run_id) continue;
    const std::string kind = e.value("event", "");
    if (kind == "progress" && !c.json) {
      std::fprintf(stderr,
                   "%s[%s] %s/%s s  step %d  f %s Hz  imu %llu  adc %llu  drops %llu  bw~ %s Hz%s",
                   tty ? "\r" : "", e.value("state", "?").c_str(),
                   num(e["elapsed_s"], "%.1f").c_str(), num(e["total_s"], "%.1f").c_str(),
                   e.value("step", 0) + 1, num(e["current_freq_hz"], "%.2f").c_str(),
                   static_cast<unsigned long long>(e.value("imu_samples", 0ull)),
                   static_cast<unsigned long long>(e.value("adc_samples", 0ull)),
                   static_cast<unsigned long long>(e.value("drops", 0ull)),
                   num(e["live_bandwidth_hz"], "%.2f").c_str(), tty ? "   " : "\n");
    } else if (kind == "state" && !c.json) {
      std::fprintf(stderr, "%s%s -> %s%s%s\n", tty ? "\n" : "", e.value("from", "").c_str(),
                   e.value("to", "").c_str(), e.value("reason", "").empty() ? "" : ": ",
                   e.value("reason", "").c_str());
    } else if (kind == "awaiting_confirm") {
      std::fprintf(stderr, "%smount axis %s with sign %+d, then run `sweepbench confirm`\n",
                   tty ? "\n" : "", e.value("axis", "?").c_str(), e.value("sign", 1));
    } else if (kind == "finished") {
      const Json got = conn.request({{"cmd", "get"}, {"run_id", run_id}});
      const Json report = got.value("report", Json());
      const std::string verdict = e.value("verdict", "error");
      if (c.json) {
        std::printf("%s\n", Json({{"run_id", run_id},
                                  {"verdict", verdict},
                                  {"state", e["state"]},
                                  {"reason", e["reason"]},
                                  {"run_dir", e["run_dir"]},
                                  {"summary", e["summary"]}})
                                .dump(1)
                                .c_str());
      } else {
        const std::filesystem::path dir = e.value("run_dir", "");
        if (report.is_object())
          print_summary(report, dir);
        else
          std::printf("run %s: %s\n", run_id.c_str(), verdict.c_str());
        // Only the files that exist (the socket is local: the daemon's paths are ours): a
        // run refused at arming or faulted before its analysis has fewer, or none.
        std::vector<std::filesystem::path> dirs{dir};
        if (report.is_object())
          for (const auto& u : report.value("units", Json::array()))
            dirs.push_back(dir / "units" / u.value("serial_number", ""));
        std::string files;
        for (const auto& d : dirs)
          for (const char* name : {"report.json", "report.html", "bode.csv"})
            if (std::filesystem::exists(d / name)) files += " " + (d / name).string();
        if (files.empty())
          std::printf("no report files (%s)\n", e.value("reason", "").c_str());
        else
          std::printf("reports:%s\n", files.c_str());
      }
      return exit_for(verdict);
    }
  }
}

int simple(ClientCommands& c, const Json& request) {
  Connection conn(c.socket_path);
  const Json reply = conn.request(request);
  if (!reply.value("ok", false)) throw std::runtime_error(reply.value("error", "refused"));
  const std::string cmd = request["cmd"];
  if (c.json) {
    std::printf("%s\n", reply.dump(1).c_str());
  } else if (cmd == "status") {
    const Json& s = reply["status"];
    std::printf("%s", s.value("state", "?").c_str());
    if (s.value("active", false))
      std::printf(" %s  %s/%s s  f %s Hz%s", s.value("run_id", "").c_str(),
                  num(s.value("elapsed_s", Json()), "%.1f").c_str(),
                  num(s.value("total_s", Json()), "%.1f").c_str(),
                  num(s.value("current_freq_hz", Json()), "%.2f").c_str(),
                  s.value("awaiting_confirm", false) ? "  (waiting for confirm)" : "");
    else if (s.contains("last_run"))
      std::printf("  last run %s: %s", s["last_run"].value("run_id", "").c_str(),
                  s["last_run"].value("verdict", "").c_str());
    std::printf("\n");
  } else if (cmd == "list") {
    for (const auto& r : reply["runs"])
      std::printf("%-40s %-12s %s\n", r.value("run_id", "").c_str(), r.value("state", "").c_str(),
                  r["verdict"].is_string() ? r["verdict"].get<std::string>().c_str() : "-");
  } else if (cmd == "reset") {
    auto text = [](const Json& t) {
      return t.value("state", std::string("?")) + " (fault_code " +
             std::to_string(t.value("fault_code", 0)) + " " + t.value("fault", std::string("?")) +
             ")";
    };
    if (reply.value("reset_sent", false))
      std::printf("table reset: %s -> %s\n", text(reply["before"]).c_str(),
                  text(reply["after"]).c_str());
    else
      std::printf("table %s: nothing to reset\n", text(reply["before"]).c_str());
  } else if (cmd == "get") {
    if (reply["report"].is_object())
      print_summary(reply["report"], reply.value("run_dir", ""));
    else
      std::printf("run %s: no report (%s)\n", c.run_id.c_str(), reply.value("state", "").c_str());
  } else {
    std::printf("ok\n");
  }
  if (cmd == "get" && reply["report"].is_object())
    return exit_for(reply["report"].value("verdict", "error"));
  return kExitPass;
}

}  // namespace

Json read_test_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open (" + std::strerror(errno) + ")");
  // The daemon would refuse more than this in one request line anyway; do not read a huge file.
  std::string text(kMaxRequestBytes + 1, '\0');
  in.read(text.data(), static_cast<std::streamsize>(text.size()));
  if (in.bad()) throw std::runtime_error(path + ": cannot read");
  text.resize(static_cast<std::size_t>(in.gcount()));
  try {
    // The daemon's limits (nesting, string length, UTF-8, numbers that fit a double), so that
    // every problem is one line naming the file, not a library exception.
    Json test = parse_limited_json(text, path);
    if (!test.is_object())
      throw std::invalid_argument(path + ": expected a test config object, got " +
                                  test.type_name());
    return test;
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(e.what());
  }
}

std::string default_socket_path() {
  if (const char* env = std::getenv("SWEEPBENCH_SOCKET"); env && *env) return env;
  return "/run/sweepbench/sweepbenchd.sock";
}

ClientCommands* add_client_commands(CLI::App& app) {
  auto* c = new ClientCommands;  // lives as long as the process: CLI11 keeps pointers into it
  c->socket_path = default_socket_path();
  auto add_common = [&](CLI::App* sub) {
    sub->add_option("--socket", c->socket_path, "sweepbenchd's control socket");
    sub->add_flag("--json", c->json, "machine-readable output");
  };
  c->run = app.add_subcommand("run", "run an acceptance test on sweepbenchd");
  c->run->add_option("test", c->test_file, "test config JSON (config/tests/)")->required();
  c->run->add_flag(
      "--wait", c->wait,
      "follow the run to its verdict (exit 0 pass, 1 fail, 2 error, 3 invalid, 4 retest)");
  c->run->add_option("--operator", c->operator_name,
                     "who runs the test, recorded in the report beside the socket peer's user");
  c->run->add_option("--override-expired-calibration", c->expired_calibration_reason,
                     "run although a calibration of the bench is past due; the reason is recorded");
  add_common(c->run);
  c->status = app.add_subcommand("status", "the daemon's state and the active run");
  add_common(c->status);
  c->abort = app.add_subcommand("abort", "abort the active run (the table stops)");
  add_common(c->abort);
  c->confirm = app.add_subcommand("confirm", "confirm the next axis step is mounted");
  add_common(c->confirm);
  c->list = app.add_subcommand("list", "list the runs in the data directory");
  add_common(c->list);
  c->report = app.add_subcommand("report", "print a run's summary");
  c->report->add_option("run_id", c->run_id, "run id (from list)")->required();
  add_common(c->report);
  c->reset = app.add_subcommand(
      "reset", "clear the table's fault or e-stop (once its cause is fixed); refused during a run");
  add_common(c->reset);
  return c;
}

int run_client_command(ClientCommands* c) {
  try {
    if (*c->run) return do_run(*c);
    if (*c->status) return simple(*c, {{"cmd", "status"}});
    if (*c->abort) return simple(*c, {{"cmd", "abort"}});
    if (*c->confirm) return simple(*c, {{"cmd", "confirm"}});
    if (*c->list) return simple(*c, {{"cmd", "list"}});
    if (*c->report) return simple(*c, {{"cmd", "get"}, {"run_id", c->run_id}});
    if (*c->reset) return simple(*c, {{"cmd", "reset"}});
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sweepbench: %s\n", e.what());
    return kExitError;
  }
  return -1;
}

}  // namespace sweepbench::daemon
