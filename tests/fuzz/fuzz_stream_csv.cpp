// libFuzzer target: the stream CSV reader on arbitrary bytes (through a file, as users give it).
#include <cstdint>
#include <cstdio>
#include <string>
#include <unistd.h>

#include "daemon/record/csv_stream.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path = "/tmp/sweepbench-fuzz-csv-" + std::to_string(getpid()) + ".csv";
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return 0;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  try {
    const auto s = sweepbench::daemon::read_stream_csv(path, 1);
    for (std::size_t i = 1; i < s.t_s.size(); ++i)
      if (!(s.t_s[i] > s.t_s[i - 1])) __builtin_trap();  // promised: strictly increasing
  } catch (const sweepbench::daemon::InputError&) {
  }
  return 0;
}
