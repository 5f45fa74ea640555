// The two-column stream CSV that `sweepbench analyze` reads and `simulate`/`capture` write
// (DESIGN.md): header `t_s,value`, then one sample per line, time in seconds on a common clock.
// The one writer is drivers/stream_csv.h (benchsim writes these files too).
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

namespace sweepbench::daemon {

// Bad input at the edge: what() is one line naming the file and, where it applies, the line:
// "ref.csv:17: value 'abc' is not a number".
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct TimedStream {
  std::string path;
  std::vector<double> t_s;
  std::vector<double> value;
};

// Reads a stream CSV. Accepts LF or CRLF line ends, surrounding spaces around fields, and
// trailing blank lines; rejects a missing or different header, a wrong number of fields, a field
// that is not a finite number, time that does not strictly increase, and fewer than
// min_samples samples. Throws InputError.
TimedStream read_stream_csv(const std::string& path, std::size_t min_samples = 16);

// Asks for transparent huge pages over the whole 2 MB pages inside [data, data + bytes), which
// the caller is about to write in full (the big sample vectors): one page fault per 2 MB instead
// of 512. Only pages that will be written should be advised, so that the peak RSS does not grow.
// A hint: does nothing where THP is off ("never"); the kernel's default here is "madvise".
void advise_huge_pages(const void* data, std::size_t bytes);

}  // namespace sweepbench::daemon
