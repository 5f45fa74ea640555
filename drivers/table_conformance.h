// `sweepbench table-check`: does a vibration table behave as docs/table-interface.md says? One
// pass over the rules of that page against a connected table (or benchsim), each rule reported
// with what was seen. Nothing moves beyond a tiny test motion: a linear sweep of at most
// 0.1 deg (less where the table's limits ask it: at most half of each limit), at 2-3 Hz or
// below 0.6 f_max_hz, about 1 s long; a start the table must refuse (beyond f_max_hz) is sent
// with an amplitude that keeps even an accepted one inside every limit, and stopped at once.
// The table is stopped on every way out, and comm_timeout_ms is left 0.
//
// The table must be at rest (idle or done) at the start; otherwise only the rules that need
// no motion are checked (the others are "skipped", naming the state). Talks raw Modbus
// (libmodbus) through the register map, so it can send what the driver would never send (a
// start with bad parameters, a start while running), and it writes no keep-alive: do not run
// it while a daemon drives the same table.
#pragma once

#include <string>
#include <vector>

#include "drivers/motion_limits.h"
#include "drivers/table_driver.h"

namespace sweepbench::drivers {

struct TableCheckOptions {
  TableDriverConfig table;    // host, port, register_map_file, unit_id, response_timeout_ms
  MotionLimits bench_limits;  // the tiny motion also stays inside these
  bool estop = true;          // exercise the e-stop command at rest (and reset it)
  int comm_timeout_ms = 300;  // for the comm-loss rule (when the map has the points); 0 = skip
};

struct TableRuleResult {
  std::string rule;     // e.g. "command_reads_back_0" (docs/table-interface.md "Conformance")
  std::string outcome;  // "pass", "fail" or "skipped"
  std::string detail;   // what was seen, in words and numbers
};

struct TableCheckReport {
  std::string endpoint;  // "tcp 127.0.0.1:5020, map 'generic'"
  std::vector<TableRuleResult> rules;
  bool conforms() const;  // no rule failed (skipped rules do not fail)
};

// Runs every rule in order. Throws std::runtime_error when the map cannot be loaded or the
// table cannot be reached at all; a rule that fails is a result, not an exception.
TableCheckReport check_table_conformance(const TableCheckOptions& options);

}  // namespace sweepbench::drivers
