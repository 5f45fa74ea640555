// A stand-in for sweepbenchd's results side, as a process a test can kill -9
// (tests/results/test_fleet.cpp): the daemon's ResultsService (daemon/results/results_service.h)
// for a bench with results.postgres, each RUN_DIR indexed and queued as the daemon does when
// a run ends, then the sender thread left running until the process is killed.
//   results_sender_probe DATA_DIR CONNINFO_FILE [RUN_DIR...]
// Prints "queued" once every RUN_DIR is in the outbox.
#include <unistd.h>

#include <cstdio>
#include <filesystem>

#include "daemon/results/results_service.h"

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s DATA_DIR CONNINFO_FILE [RUN_DIR...]\n", argv[0]);
    return 2;
  }
  sweepbench::daemon::BenchConfig bench;
  bench.name = "probe";
  bench.data_dir = argv[1];
  sweepbench::daemon::PostgresSinkConfig pg;
  pg.conninfo_file = argv[2];
  pg.retry_initial_s = 0.1;
  pg.retry_max_s = 0.5;
  bench.results.postgres = pg;
  sweepbench::daemon::results::ResultsService service(bench);
  const std::string runs_dir = (std::filesystem::path(argv[1]) / "runs").string();
  for (int i = 3; i < argc; ++i) service.run_ended(argv[i], runs_dir);
  std::printf("queued\n");
  std::fflush(stdout);
  while (true) ::pause();
}
