// `sweepbench table-check --bench BENCH.json [--endpoints FILE] [--skip-estop] [--json]`: the
// table of a bench config against docs/table-interface.md (drivers/table_conformance.h), one
// line per rule. Exit 0 when no rule fails, 1 when one does, 2 when the check cannot run (bad
// config, table unreachable, the bench's daemon running).
#pragma once

#include <string>

namespace sweepbench::daemon {

struct TableCheckArgs {
  std::string bench_path;
  std::string endpoints_path;  // overrides the bench's from_endpoints
  bool skip_estop = false;
  bool json = false;
};

int table_check_command(const TableCheckArgs& args);

}  // namespace sweepbench::daemon
