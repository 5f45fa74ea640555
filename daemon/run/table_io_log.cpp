#include "daemon/run/table_io_log.h"

#include <spdlog/spdlog.h>

namespace sweepbench::daemon {

void TableIoLog::record(const drivers::TableIoEvent& e) {
  if (e.count <= kLoggedPerKind || e.count % kLogEvery == 0)
    spdlog::warn("run {}: table: {} #{} {}: {}", run_id_, drivers::to_string(e.kind), e.count,
                 e.what, e.detail);
  nlohmann::json fields = {{"kind", drivers::to_string(e.kind)},
                           {"what", e.what},
                           {"detail", e.detail},
                           {"count", e.count}};
  std::lock_guard lock(mutex_);
  if (recorder_ != nullptr)
    recorder_->event("table_io", std::move(fields));
  else if (pending_.size() < kMaxPending)
    pending_.push_back(std::move(fields));
}

void TableIoLog::attach(Recorder* recorder) {
  std::lock_guard lock(mutex_);
  recorder_ = recorder;
  for (auto& f : pending_) recorder_->event("table_io", std::move(f));
  pending_.clear();
}

void TableIoLog::detach() {
  std::lock_guard lock(mutex_);
  recorder_ = nullptr;
}

}  // namespace sweepbench::daemon
