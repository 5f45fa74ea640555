#include "daemon/cli/table_check_command.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "daemon/config/bench_config.h"
#include "daemon/session/bench_devices.h"
#include "drivers/table_conformance.h"

namespace sweepbench::daemon {
namespace {

namespace fs = std::filesystem;

// A daemon that owns this bench holds an flock on <data_dir>/sweepbenchd.lock (docs/daemon.md
// "One daemon per bench"): the check would fight it for the table.
void refuse_if_daemon_owns(const BenchConfig& bench) {
  const fs::path lock = fs::path(bench.data_dir) / "sweepbenchd.lock";
  const int fd = ::open(lock.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return;
  const bool locked = ::flock(fd, LOCK_EX | LOCK_NB) != 0;
  if (!locked) ::flock(fd, LOCK_UN);
  ::close(fd);
  if (locked)
    throw std::runtime_error("sweepbenchd owns this bench (" + lock.string() +
                             " is locked): stop it first, the check drives the table itself");
}

}  // namespace

int table_check_command(const TableCheckArgs& args) {
  try {
    const BenchConfig bench = load_bench_config(args.bench_path, args.endpoints_path);
    if (!bench.table) throw std::runtime_error(args.bench_path + ": the bench has no table");
    refuse_if_daemon_owns(bench);
    drivers::TableCheckOptions o;
    o.table = table_driver_config(*bench.table);
    o.estop = !args.skip_estop;
    const drivers::TableCheckReport report = drivers::check_table_conformance(o);
    if (args.json) {
      nlohmann::json rules = nlohmann::json::array();
      for (const auto& r : report.rules)
        rules.push_back({{"rule", r.rule}, {"outcome", r.outcome}, {"detail", r.detail}});
      std::printf("%s\n", nlohmann::json({{"table", report.endpoint},
                                          {"conforms", report.conforms()},
                                          {"rules", rules}})
                              .dump(1)
                              .c_str());
    } else {
      std::printf("table-check: %s\n", report.endpoint.c_str());
      std::size_t failed = 0;
      for (const auto& r : report.rules) {
        if (r.outcome == "fail") ++failed;
        std::printf("%-8s %-34s %s\n",
                    r.outcome == "pass" ? "pass" : r.outcome == "fail" ? "FAIL" : "skipped",
                    r.rule.c_str(), r.detail.c_str());
      }
      std::printf("%s\n", report.conforms()
                              ? "the table conforms to docs/table-interface.md"
                              : ("the table does not conform: " + std::to_string(failed) +
                                 " rule(s) failed")
                                    .c_str());
    }
    return report.conforms() ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sweepbench table-check: %s\n", e.what());
    return 2;
  }
}

}  // namespace sweepbench::daemon
