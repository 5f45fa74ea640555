#include <gtest/gtest.h>
#include <pthread.h>

#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <string_view>
#include <thread>

#include "drivers/threads.h"
#include "tests/drivers/test_util.h"

namespace sweepbench::drivers {
namespace {

constexpr std::size_t kThreadCount = static_cast<std::size_t>(ThreadId::sim_main) + 1;

TEST(ThreadTable, EveryThreadIdHasASpecWithANameOwnerAndPurpose) {
  ASSERT_EQ(kThreadTable.size(), kThreadCount);
  for (std::size_t i = 0; i < kThreadCount; ++i) {
    const ThreadSpec& spec = thread_spec(static_cast<ThreadId>(i));
    EXPECT_EQ(static_cast<std::size_t>(spec.id), i);
    ASSERT_NE(spec.name, nullptr);
    EXPECT_FALSE(std::string_view(spec.name).empty()) << "ThreadId " << i;
    EXPECT_LE(std::string_view(spec.name).size(), 15u) << spec.name;  // pthread_setname_np
    EXPECT_FALSE(std::string_view(spec.owner).empty()) << spec.name;
    EXPECT_FALSE(std::string_view(spec.purpose).empty()) << spec.name;
  }
}

TEST(ThreadTable, NamesAreDistinct) {
  std::set<std::string_view> names;
  for (const ThreadSpec& spec : kThreadTable)
    EXPECT_TRUE(names.insert(spec.name).second) << "duplicate thread name " << spec.name;
}

// The scheduling the daemon had before the table became constexpr: a change here is a change
// of real-time behaviour, to be made on purpose.
TEST(ThreadTable, KeepsTheDaemonsRealTimePriorities) {
  struct Expected {
    ThreadId id;
    SchedPolicy policy;
    int priority;
  };
  constexpr Expected expected[] = {
      {ThreadId::gpio_events, SchedPolicy::fifo, 85},
      {ThreadId::imu_serial, SchedPolicy::fifo, 80},
      {ThreadId::imu_can, SchedPolicy::fifo, 80},
      {ThreadId::adc_iio, SchedPolicy::fifo, 80},
      {ThreadId::table_modbus, SchedPolicy::fifo, 70},
      {ThreadId::recorder, SchedPolicy::fifo, 60},
      {ThreadId::analysis, SchedPolicy::other, 0},
      {ThreadId::control, SchedPolicy::other, 0},
      {ThreadId::sd_notify, SchedPolicy::other, 0},
      {ThreadId::daemon_main, SchedPolicy::other, 0},
  };
  for (const Expected& e : expected) {
    EXPECT_EQ(thread_spec(e.id).policy, e.policy) << thread_spec(e.id).name;
    EXPECT_EQ(thread_spec(e.id).priority, e.priority) << thread_spec(e.id).name;
  }
  for (const ThreadSpec& spec : kThreadTable) {
    EXPECT_EQ(spec.cpu, -1) << spec.name << ": nothing is pinned on a 2-core machine";
    if (std::string_view(spec.owner).substr(0, 4) == "sim/") {
      EXPECT_EQ(spec.policy, SchedPolicy::other) << spec.name << ": benchsim must not preempt";
    }
  }
}

TEST(ThreadTable, ApplyNamesTheCallingThread) {
  std::string warning = "not run";
  char name[16] = {};
  std::thread([&] {
    warning = apply_thread_spec(ThreadId::analysis);
    pthread_getname_np(pthread_self(), name, sizeof name);
  }).join();
  EXPECT_EQ(warning, "");  // normal scheduling: nothing that can be refused
  EXPECT_STREQ(name, "analysis");
}

TEST(ThreadTable, FifoThreadAppliesOrWarnsAndKeepsRunning) {
  std::string warning;
  int policy = -1;
  std::thread([&] {
    warning = apply_thread_spec(ThreadId::recorder);
    sched_param param{};
    pthread_getschedparam(pthread_self(), &policy, &param);
  }).join();
  if (warning.empty()) {
    EXPECT_EQ(policy, SCHED_FIFO);
  } else {
    EXPECT_NE(warning.find("thread recorder: SCHED_FIFO 60 not applied"), std::string::npos)
        << warning;
  }
}

// docs/architecture.md "Threads" is this table: the rows between the markers are generated from
// kThreadTable (the failure message prints them, to paste).
TEST(ThreadTable, ArchitectureDocListsEveryThreadAsInTheTable) {
  std::ostringstream rows;
  rows << "| thread | policy | priority | CPU | owner (starts it) | what it does |\n"
       << "|---|---|---|---|---|---|\n";
  for (const ThreadSpec& s : kThreadTable)
    rows << "| `" << s.name << "` | " << to_string(s.policy) << " | " << s.priority << " | "
         << (s.cpu < 0 ? std::string("any") : std::to_string(s.cpu)) << " | " << s.owner << " | "
         << s.purpose << " |\n";
  std::ifstream in(testing::source_path("docs/architecture.md"));
  ASSERT_TRUE(in) << "docs/architecture.md missing";
  std::stringstream doc;
  doc << in.rdbuf();
  const std::string text = doc.str();
  const std::string begin = "<!-- threads:begin (tests/drivers/test_thread_table.cpp) -->\n";
  const std::string end = "<!-- threads:end -->";
  const auto b = text.find(begin);
  const auto e = text.find(end);
  ASSERT_NE(b, std::string::npos) << "marker missing: " << begin;
  ASSERT_NE(e, std::string::npos) << "marker missing: " << end;
  EXPECT_EQ(text.substr(b + begin.size(), e - b - begin.size()), rows.str())
      << "docs/architecture.md's thread table should read:\n"
      << rows.str();
}

}  // namespace
}  // namespace sweepbench::drivers
