// The sender of the bench's outbox (daemon/results/history_index.h) to the fleet database
// (daemon/results/pg_sink.h): one thread, its own SQLite connection and its own libpq
// connection. A run is queued in the same SQLite transaction as its history row; the sender
// delivers the pending entries oldest first, each in one PostgreSQL transaction keyed by the
// run UUID (a second delivery changes nothing), and removes an entry only after the server
// committed it. So every run arrives at least once and is stored once; a run never waits for
// the database.
//
// Failures: a connection that cannot be made or is lost (server down, network, bad password)
// and a schema that is not this software's (none, older, newer) stop every delivery for a
// backoff that starts at retry_initial_s and doubles up to retry_max_s; a run the server
// refuses on a live connection waits on its own backoff while the others go on. Every failure
// is written to the outbox entries it kept (attempts, last_error, next_attempt_utc) and to the
// sink status, so `sweepbench outbox` shows what is pending and why. At start-up (a restart
// after a crash or a kill) every pending entry is due at once.
#pragma once

#include <chrono>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "daemon/config/bench_config.h"

namespace sweepbench::daemon::results {

class HistoryIndex;
class PgConnection;

class OutboxSender {
 public:
  OutboxSender(std::string index_file, PostgresSinkConfig config);
  ~OutboxSender();  // stop()
  OutboxSender(const OutboxSender&) = delete;
  OutboxSender& operator=(const OutboxSender&) = delete;

  void start();
  // A run was queued: deliver it now unless the sink is backing off.
  void notify();
  // Ends the thread after the delivery in progress (none is cut half way: it is a transaction).
  void stop();

 private:
  using Clock = std::chrono::steady_clock;
  struct Backoff {
    Clock::time_point next{};
    double delay_s = 0;
  };
  void loop();
  // One pass over the due entries; returns when the next pass is due.
  Clock::time_point pass(HistoryIndex& index);
  bool connect(HistoryIndex& index);
  void sink_failed(HistoryIndex& index, const std::string& error);
  double next_delay(double delay_s) const;
  bool wait_until(Clock::time_point t);  // false: stopping

  std::string index_file_;
  PostgresSinkConfig config_;
  std::unique_ptr<PgConnection> pg_;
  Backoff sink_;
  std::map<std::string, Backoff> entries_;  // per-run backoff (refused on a live connection)

  std::mutex mutex_;
  std::condition_variable cv_;
  bool stopping_ = false;
  bool notified_ = false;
  std::thread thread_;
};

}  // namespace sweepbench::daemon::results
