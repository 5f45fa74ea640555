// Modbus troubles the table driver absorbed (an exception, a timeout, a dropped link and its
// reconnect): each is recorded in the step's events.jsonl as
// {"event":"table_io","kind","what","detail","count"} and logged, the first kLoggedPerKind of
// each kind and then every kLogEvery-th (a table that times out on every poll must not flood
// the journal). Called from any driver thread; the recorder may come and go between steps
// (events meanwhile wait, at most kMaxPending).
#pragma once

#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "daemon/record/recorder.h"
#include "drivers/table_device.h"

namespace sweepbench::daemon {

class TableIoLog {
 public:
  static constexpr std::uint64_t kLoggedPerKind = 5;
  static constexpr std::uint64_t kLogEvery = 100;
  static constexpr std::size_t kMaxPending = 1000;

  explicit TableIoLog(std::string run_id) : run_id_(std::move(run_id)) {}

  void record(const drivers::TableIoEvent& e);
  // Events from now on (and those that came while none was attached) go to `recorder`.
  void attach(Recorder* recorder);
  void detach();

 private:
  std::string run_id_;
  std::mutex mutex_;
  Recorder* recorder_ = nullptr;
  std::vector<nlohmann::json> pending_;
};

}  // namespace sweepbench::daemon
