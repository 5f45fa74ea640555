// `sweepbench table-check`'s rules (drivers/table_conformance.h, docs/table-interface.md
// "Conformance") against benchsim: the conforming table passes every rule, and each
// non-conforming knob (faults.table.nonconforming, docs/benchsim.md) fails exactly its rule.
#include <gtest/gtest.h>

#include <map>

#include "drivers/table_conformance.h"
#include "tests/sim/benchsim_process.h"
#include "tests/support/modbus_test_client.h"

namespace sweepbench::drivers {
namespace {

using sim::testing::LiveBenchsim;
using sim::testing::ScratchDir;

TableCheckReport check(const nlohmann::json& scenario, const ScratchDir& dir) {
  LiveBenchsim bench(scenario.dump(), dir);
  TableCheckOptions o;
  o.table.host = bench.endpoints()["modbus_tcp"]["host"];
  o.table.port = bench.endpoints()["modbus_tcp"]["port"];
  TableCheckReport report = check_table_conformance(o);
  // The check leaves the table at rest with the watchdog off.
  sim::testing::ModbusClient m(bench.endpoints());
  EXPECT_NE(m.input("state"), 1.0);
  return report;
}

std::map<std::string, TableRuleResult> by_rule(const TableCheckReport& r) {
  std::map<std::string, TableRuleResult> out;
  for (const auto& rule : r.rules) out[rule.rule] = rule;
  return out;
}

std::string dump(const TableCheckReport& r) {
  std::string s;
  for (const auto& rule : r.rules) s += rule.outcome + " " + rule.rule + ": " + rule.detail + "\n";
  return s;
}

TEST(TableConformance, BenchsimConformsToEveryRule) {
  ScratchDir dir;
  const TableCheckReport r = check(sim::testing::short_scenario(), dir);
  EXPECT_TRUE(r.conforms()) << dump(r);
  const auto rules = by_rule(r);
  for (const char* name :
       {"register_map", "limits_readable", "heartbeat_advances_every_100_ms",
        "at_rest_before_the_check", "freq_zero_at_rest", "stop_at_rest_stays_at_rest",
        "command_reads_back_0", "refuses_bad_parameters", "reset_clears_fault",
        "refuses_beyond_f_max", "start_runs_from_elapsed_0", "start_while_running_is_ignored",
        "stop_ends_idle", "freq_zero_after_stop", "sweep_ends_done_with_elapsed_held",
        "estop_at_rest", "reset_clears_estop", "comm_loss_stops_the_table"}) {
    ASSERT_EQ(rules.count(name), 1u) << name << "\n" << dump(r);
    EXPECT_EQ(rules.at(name).outcome, "pass") << name << ": " << rules.at(name).detail;
  }
}

struct Deviation {
  const char* knob;  // faults.table.nonconforming
  const char* rule;  // the one rule it breaks
};

class TableNonConforming : public ::testing::TestWithParam<Deviation> {};

TEST_P(TableNonConforming, ExactlyTheBrokenRuleIsReported) {
  ScratchDir dir;
  nlohmann::json scenario = sim::testing::short_scenario();
  scenario["faults"] = {{"table", {{"nonconforming", {GetParam().knob}}}}};
  const TableCheckReport r = check(scenario, dir);
  EXPECT_FALSE(r.conforms());
  std::vector<std::string> failed;
  for (const auto& rule : r.rules)
    if (rule.outcome == "fail") failed.push_back(rule.rule);
  EXPECT_EQ(failed, std::vector<std::string>{GetParam().rule}) << dump(r);
}

INSTANTIATE_TEST_SUITE_P(
    Knobs, TableNonConforming,
    ::testing::Values(Deviation{"command_not_cleared", "command_reads_back_0"},
                      Deviation{"stop_ends_done", "stop_ends_idle"},
                      Deviation{"start_restarts", "start_while_running_is_ignored"},
                      Deviation{"reset_keeps_estop", "reset_clears_estop"},
                      Deviation{"freq_held_at_rest", "freq_zero_after_stop"},
                      Deviation{"heartbeat_frozen", "heartbeat_advances_every_100_ms"},
                      Deviation{"ignore_keepalive", "comm_loss_stops_the_table"}),
    [](const ::testing::TestParamInfo<Deviation>& p) { return std::string(p.param.knob); });

}  // namespace
}  // namespace sweepbench::drivers
