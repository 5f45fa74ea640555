#include "daemon/results/outbox_sender.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <ctime>
#include <filesystem>

#include "daemon/results/history_index.h"
#include "drivers/threads.h"
#include "daemon/results/pg_sink.h"

namespace sweepbench::daemon::results {

namespace {

// Entries read per pass: a long outage's backlog goes out in passes of this many.
constexpr int kBatch = 50;

double wall_now_s() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

std::chrono::steady_clock::duration seconds(double s) {
  return std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(s));
}

}  // namespace

OutboxSender::OutboxSender(std::string index_file, PostgresSinkConfig config)
    : index_file_(std::move(index_file)), config_(std::move(config)) {}

OutboxSender::~OutboxSender() {
  stop();
}

void OutboxSender::start() {
  if (thread_.joinable()) return;
  thread_ = std::thread([this] {
    const std::string warning = drivers::apply_thread_spec(drivers::ThreadId::results_outbox);
    if (!warning.empty()) spdlog::warn("{}", warning);
    loop();
  });
}

void OutboxSender::notify() {
  {
    std::lock_guard lock(mutex_);
    notified_ = true;
  }
  cv_.notify_all();
}

void OutboxSender::stop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

bool OutboxSender::wait_until(Clock::time_point t) {
  std::unique_lock lock(mutex_);
  cv_.wait_until(lock, t, [&] { return stopping_ || notified_; });
  notified_ = false;
  return !stopping_;
}

double OutboxSender::next_delay(double delay_s) const {
  return delay_s <= 0 ? config_.retry_initial_s : std::min(2 * delay_s, config_.retry_max_s);
}

void OutboxSender::loop() {
  std::unique_ptr<HistoryIndex> index;
  double open_delay_s = 0;
  while (true) {
    {
      std::lock_guard lock(mutex_);
      if (stopping_) break;
    }
    try {
      if (!index) {
        // The daemon creates data_dir at its self-check, which may come after this thread.
        std::filesystem::create_directories(std::filesystem::path(index_file_).parent_path());
        index = std::make_unique<HistoryIndex>(index_file_, SqliteDb::Mode::read_write);
        index->make_all_due();
      }
      const Clock::time_point next = pass(*index);
      if (!wait_until(next)) break;
    } catch (const std::exception& e) {
      // The local index itself failed (disk, permissions): nothing is lost, try again later.
      spdlog::error("results outbox: {}", e.what());
      index.reset();
      open_delay_s = next_delay(open_delay_s);
      if (!wait_until(Clock::now() + seconds(open_delay_s))) break;
    }
  }
  pg_.reset();
}

void OutboxSender::sink_failed(HistoryIndex& index, const std::string& error) {
  pg_.reset();
  sink_.delay_s = next_delay(sink_.delay_s);
  sink_.next = Clock::now() + seconds(sink_.delay_s);
  const double now = wall_now_s();
  const std::string now_text = utc_text(now), next_text = utc_text(now + sink_.delay_s);
  index.sink_attempt(now_text, error);
  for (const auto& e : index.pending())
    index.attempt_failed(e.run_uuid, error, now_text, next_text);
  spdlog::warn("results outbox: {} (retry in {:.1f} s)", error, sink_.delay_s);
}

bool OutboxSender::connect(HistoryIndex& index) {
  if (pg_ && pg_->alive()) return true;
  try {
    pg_ = std::make_unique<PgConnection>(read_conninfo(config_));
    check_fleet_schema(*pg_);
    return true;
  } catch (const std::exception& e) {
    sink_failed(index, e.what());
    return false;
  }
}

OutboxSender::Clock::time_point OutboxSender::pass(HistoryIndex& index) {
  const auto idle = Clock::now() + std::chrono::hours(1);  // until notified
  if (Clock::now() < sink_.next) return sink_.next;
  const auto entries = index.due(kBatch);
  Clock::time_point next = idle;
  bool any_due = false;
  for (const auto& e : entries) {
    const auto it = entries_.find(e.run_uuid);
    if (it != entries_.end() && Clock::now() < it->second.next) {
      next = std::min(next, it->second.next);
      continue;
    }
    any_due = true;
    if (!connect(index)) return sink_.next;
    try {
      const RunRecord run =
          run_record_from_json(nlohmann::json::parse(e.payload), "outbox entry of run " + e.run_id);
      const bool inserted = deliver(*pg_, run);
      index.delivered(e.run_uuid, utc_text(wall_now_s()));
      entries_.erase(e.run_uuid);
      sink_.delay_s = 0;
      spdlog::info("results outbox: run {} {}", e.run_id,
                   inserted ? "delivered" : "was there already (acknowledged)");
    } catch (const PgError& ex) {
      if (ex.connection_lost()) {
        sink_failed(index, ex.what());
        return sink_.next;
      }
      auto& b = entries_[e.run_uuid];
      b.delay_s = next_delay(b.delay_s);
      b.next = Clock::now() + seconds(b.delay_s);
      next = std::min(next, b.next);
      const double now = wall_now_s();
      index.attempt_failed(e.run_uuid, ex.what(), utc_text(now), utc_text(now + b.delay_s));
      // A schema changed under us (a newer bench migrated) is the sink's problem, not the run's.
      try {
        check_fleet_schema(*pg_);
      } catch (const std::exception& schema) {
        sink_failed(index, schema.what());
        return sink_.next;
      }
    } catch (const std::exception& ex) {  // a payload that does not parse: the entry's problem
      auto& b = entries_[e.run_uuid];
      b.delay_s = next_delay(b.delay_s);
      b.next = Clock::now() + seconds(b.delay_s);
      next = std::min(next, b.next);
      const double now = wall_now_s();
      index.attempt_failed(e.run_uuid, ex.what(), utc_text(now), utc_text(now + b.delay_s));
    }
  }
  // A full batch: more may be waiting.
  if (any_due && static_cast<int>(entries.size()) == kBatch) return Clock::now();
  return next;
}

}  // namespace sweepbench::daemon::results
