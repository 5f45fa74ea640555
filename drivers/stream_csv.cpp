#include "drivers/stream_csv.h"

#include <cerrno>
#include <charconv>
#include <cstring>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>

namespace sweepbench::drivers {
namespace {

constexpr std::size_t kBufferBytes = 1 << 16;
// Longest line: two shortest-form doubles (at most 24 characters each), ',' and '\n'.
constexpr std::size_t kMaxLineBytes = 64;
constexpr std::string_view kHeader = "t_s,value\n";

}  // namespace

StreamCsvWriter::StreamCsvWriter(std::filesystem::path file)
    : file_(std::move(file)), f_(std::fopen(file_.c_str(), "wb")), buf_(kBufferBytes) {
  if (!f_) fail(errno);
  std::memcpy(buf_.data(), kHeader.data(), kHeader.size());
  used_ = kHeader.size();
}

StreamCsvWriter::~StreamCsvWriter() {
  if (f_) std::fclose(f_);
}

void StreamCsvWriter::append(double t_s, double value) {
  if (buf_.size() - used_ < kMaxLineBytes) flush_buffer();
  char* const end = buf_.data() + buf_.size();
  auto r = std::to_chars(buf_.data() + used_, end, t_s);
  if (r.ec != std::errc{} || r.ptr == end) fail(EOVERFLOW);
  *r.ptr++ = ',';
  r = std::to_chars(r.ptr, end, value);
  if (r.ec != std::errc{} || r.ptr == end) fail(EOVERFLOW);
  *r.ptr++ = '\n';
  used_ = static_cast<std::size_t>(r.ptr - buf_.data());
}

void StreamCsvWriter::close() {
  if (!f_) return;
  flush_buffer();
  if (std::fflush(f_) != 0) fail(errno);
  std::FILE* f = f_;
  f_ = nullptr;
  if (std::fclose(f) != 0) fail(errno);
}

void StreamCsvWriter::flush_buffer() {
  if (used_ && std::fwrite(buf_.data(), 1, used_, f_) != used_) fail(errno);
  used_ = 0;
}

void StreamCsvWriter::fail(int err) const {
  throw std::runtime_error(file_.string() + ": cannot write stream CSV: " + std::strerror(err));
}

}  // namespace sweepbench::drivers
