#include "daemon/results/results_service.h"

#include <spdlog/spdlog.h>

#include <filesystem>

#include "daemon/results/history_index.h"
#include "daemon/results/outbox_sender.h"

namespace sweepbench::daemon::results {

namespace {

std::unique_ptr<HistoryIndex> open_index(const std::string& index_file) {
  std::filesystem::create_directories(std::filesystem::path(index_file).parent_path());
  return std::make_unique<HistoryIndex>(index_file, SqliteDb::Mode::read_write);
}

// The run directories under runs_dir the index lacks, recorded (and queued with `queue`);
// `except`: the run directory name just recorded.
int add_runs_left(HistoryIndex& index, const std::string& runs_dir, bool queue,
                  const std::string& except = "") {
  const RebuildResult caught = index.catch_up(runs_dir, queue, except);
  if (caught.indexed > 0) spdlog::info("results index: {} earlier run(s) added", caught.indexed);
  for (const auto& e : caught.errors) spdlog::warn("results index: {}", e);
  return caught.indexed;
}

}  // namespace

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
    if (!index_) index_ = open_index(index_file_);
    // One record, or one per unit of a several-unit run (all in one transaction); a unit whose
    // report cannot be read is logged by its file and the others are recorded.
    const RunDirResults read = read_run_results(run_dir);
    if (!read.records.empty()) index_->record(read.records, sender_ != nullptr);
    for (const auto& e : read.errors)
      spdlog::error("results index: run {}: {} (`sweepbench history --rebuild` recovers it)",
                    run_dir, e);
    add_runs_left(*index_, runs_dir, sender_ != nullptr,
                  std::filesystem::path(run_dir).filename().string());
  } catch (const std::exception& e) {
    index_.reset();
    spdlog::error("results index: run {}: {} (`sweepbench history --rebuild` recovers it)", run_dir,
                  e.what());
  }
  if (sender_) sender_->notify();
}

int ResultsService::index_runs_left(const BenchConfig& bench, const std::string& runs_dir) {
  try {
    const auto index = open_index(HistoryIndex::file_in(bench.data_dir));
    return add_runs_left(*index, runs_dir, bench.results.postgres.has_value());
  } catch (const std::exception& e) {
    spdlog::error("results index: {}: {} (`sweepbench history --rebuild` recovers its runs)",
                  runs_dir, e.what());
    return 0;
  }
}

}  // namespace sweepbench::daemon::results
