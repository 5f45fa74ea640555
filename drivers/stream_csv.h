// Writer of the two-column stream CSV that `sweepbench analyze` reads (daemon/record/csv_stream.h) and
// benchsim and the tests write: header `t_s,value`, then one "t_s,value" line per sample.
// Both numbers are written in the shortest form that reads back to the same double
// (std::to_chars without a precision), so a file round-trips bit for bit through the reader's
// std::from_chars and no writer decides for the analysis how many digits matter.
#pragma once

#include <cstddef>
#include <cstdio>
#include <filesystem>
#include <vector>

namespace sweepbench::drivers {

// One file, written front to back through a 64 KiB buffer (formatting, not I/O, is the cost).
class StreamCsvWriter {
 public:
  // Creates (truncates) `file` and writes the header. Throws std::runtime_error naming the file.
  explicit StreamCsvWriter(std::filesystem::path file);
  // Closes the file if close() was not called; a failure there is not reported (call close()).
  ~StreamCsvWriter();
  StreamCsvWriter(const StreamCsvWriter&) = delete;
  StreamCsvWriter& operator=(const StreamCsvWriter&) = delete;

  void append(double t_s, double value);
  // Writes what is buffered and closes the file. Throws std::runtime_error naming the file.
  void close();

 private:
  void flush_buffer();
  [[noreturn]] void fail(int err) const;

  std::filesystem::path file_;
  std::FILE* f_ = nullptr;
  std::vector<char> buf_;
  std::size_t used_ = 0;
};

}  // namespace sweepbench::drivers
