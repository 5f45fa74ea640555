#include "daemon/results/results_service.h"

#include <spdlog/spdlog.h>

#include <filesystem>

#include "daemon/results/history_index.h"
#include "daemon/results/outbox_sender.h"

namespace sweepbench::daemon::results {

ResultsService::ResultsService(const BenchConfig& bench)
    : index_file_(HistoryIndex::file_in(bench.data_dir)) {
  if (bench.results.postgres) {
    sender_ = std::make_unique<OutboxSender>(index_file_, *bench.results.postgres);
    sender_->start();
  }
}

ResultsService::~ResultsService() {
  if (sender_) sender_->stop();
}

void ResultsService::run_ended(const std::string& run_dir, const std::string& runs_dir) {
  std::lock_guard lock(mutex_);
  try {
    if (!index_) {
      std::filesystem::create_directories(std::filesystem::path(index_file_).parent_path());
      index_ = std::make_unique<HistoryIndex>(index_file_, SqliteDb::Mode::read_write);
    }
    index_->record(read_run_record(run_dir), sender_ != nullptr);
    const RebuildResult caught = index_->catch_up(runs_dir, sender_ != nullptr);
    if (caught.indexed > 0) spdlog::info("results index: {} earlier run(s) added", caught.indexed);
    for (const auto& e : caught.errors) spdlog::warn("results index: {}", e);
  } catch (const std::exception& e) {
    index_.reset();
    spdlog::error("results index: run {}: {} (`sweepbench history --rebuild` recovers it)", run_dir,
                  e.what());
  }
  if (sender_) sender_->notify();
}

}  // namespace sweepbench::daemon::results
