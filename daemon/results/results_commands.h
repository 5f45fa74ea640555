// The CLI's results commands (daemon/cli/sweepbench_main.cpp defines their options):
//   sweepbench history [--serial S] [--part P] [--position POS] [--since DATE] [--verdict V]
//                      [--station ST] [--test NAME] [--axis A] [--json] [--rebuild [--requeue]]
//   sweepbench stats --part P [--metric M] [--since DATE] ... [--json] [--html OUT]
//                    [--postgres CONNINFO [--by-station]]
//   sweepbench outbox [--json]
//   sweepbench db migrate [--postgres CONNINFO]
// each with [--data-dir DIR | --bench BENCH.json] (default /var/lib/sweepbench).
//
// They read the bench's index (<data_dir>/results.sqlite) directly, not through the daemon:
// the history is there when the daemon is stopped or the data directory was copied off a
// bench, SQLite lets readers and the daemon's writer share the file (WAL), and the control
// protocol stays about runs (docs/results.md "Where history runs").
// Exit status: 0 done, 2 bad input or an error (one line naming what and where).
#pragma once

#include <string>

#include "daemon/results/history_index.h"

namespace sweepbench::daemon::results {

// Where the data lives: --data-dir, else --bench's data_dir (and results.postgres).
struct ResultsSource {
  std::string data_dir;
  std::string bench_file;
  std::string postgres;  // --postgres CONNINFO (stats, db migrate)
};

struct HistoryOptions {
  ResultsSource source;
  HistoryFilter filter;  // since/verdict as given (checked here)
  bool json = false;
  bool rebuild = false;
  bool requeue = false;
};

struct StatsOptions {
  ResultsSource source;
  HistoryFilter filter;
  std::string metric = "bandwidth_hz";
  bool json = false;
  std::string html_path;
  bool by_station = false;  // fleet: the statistics per station too
};

int history_command(HistoryOptions options);
int stats_command(StatsOptions options);
int outbox_command(const ResultsSource& source, bool json);
int db_migrate_command(const ResultsSource& source);

}  // namespace sweepbench::daemon::results
