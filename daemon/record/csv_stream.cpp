#include "daemon/record/csv_stream.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string_view>

#include "daemon/record/decimal_double.h"

namespace sweepbench::daemon {
namespace {

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r'))
    s.remove_suffix(1);
  return s;
}

std::string shown(std::string_view s) {
  constexpr std::size_t kMax = 40;
  std::string out(s.substr(0, kMax));
  for (char& c : out)
    if (static_cast<unsigned char>(c) < 0x20) c = '?';
  if (s.size() > kMax) out += "...";
  return out;
}

[[noreturn]] void fail(const std::string& path, std::size_t line, const std::string& what) {
  throw InputError(path + ":" + std::to_string(line) + ": " + what);
}

double parse_number(std::string_view field, const std::string& path, std::size_t line,
                    const char* name) {
  field = trim(field);
  double v = 0.0;
  const auto [end, ec] = std::from_chars(field.data(), field.data() + field.size(), v);
  if (field.empty() || ec != std::errc() || end != field.data() + field.size())
    fail(path, line, std::string(name) + " '" + shown(field) + "' is not a number");
  if (!std::isfinite(v))
    fail(path, line, std::string(name) + " '" + shown(field) + "' is not finite");
  return v;
}

// The file mapped read-only for as long as this lives: mapped, not copied, because in a fresh
// process page faults and copies, not the parsing, would otherwise dominate (12 MB for the
// paper's reference). Throws InputError naming the file.
class MappedFile {
 public:
  explicit MappedFile(const std::string& path) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) throw InputError(path + ": cannot open file: " + std::strerror(errno));
    struct stat st {};
    if (::fstat(fd, &st) != 0) {
      const int e = errno;
      ::close(fd);
      throw InputError(path + ": cannot stat file: " + std::strerror(e));
    }
    size_ = static_cast<std::size_t>(st.st_size);
    if (size_ > 0) {
      map_ = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, 0);
      if (map_ == MAP_FAILED) {
        const int e = errno;
        map_ = nullptr;
        ::close(fd);
        throw InputError(path + ": cannot read file: " + std::strerror(e));
      }
      data_ = static_cast<const char*>(map_);
    }
    ::close(fd);
  }
  ~MappedFile() {
    if (map_) ::munmap(map_, size_);
  }
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;

  std::string_view text() const { return {data_, size_}; }

  // Gives back the pages wholly before offset, once that is another kReleaseChunk on: the text
  // already parsed is not read again, and holding all of it while the samples' vectors fill
  // would count both in the peak RSS (14 + 8 MB for the paper's reference).
  void release_before(std::size_t offset) {
    static const auto page = static_cast<std::size_t>(::sysconf(_SC_PAGESIZE));
    constexpr std::size_t kReleaseChunk = std::size_t{1} << 20;
    const std::size_t end = offset / page * page;
    if (map_ == nullptr || end < released_ + kReleaseChunk) return;
    ::madvise(static_cast<char*>(map_) + released_, end - released_, MADV_DONTNEED);
    released_ = end;
  }

 private:
  void* map_ = nullptr;
  std::size_t size_ = 0;
  std::size_t released_ = 0;  // [0, released_) given back
  const char* data_ = "";
};

// The header line (content: trimmed, not empty) must name the two columns; a UTF-8 byte order
// mark before it is skipped.
void check_header(std::string_view content, const std::string& path, std::size_t line_no) {
  std::string_view h = content;
  if (h.size() >= 3 && h.substr(0, 3) == "\xEF\xBB\xBF") h.remove_prefix(3);  // UTF-8 BOM
  const std::size_t comma = h.find(',');
  if (comma == std::string_view::npos || trim(h.substr(0, comma)) != "t_s" ||
      trim(h.substr(comma + 1)) != "value")
    fail(path, line_no, "header '" + shown(content) + "' is not 't_s,value'");
}

// One data line (content: trimmed, not empty) appended to out; its time must be after the
// previous sample's.
void add_sample(std::string_view content, const std::string& path, std::size_t line_no,
                TimedStream& out) {
  const std::size_t comma = content.find(',');
  if (comma == std::string_view::npos)
    fail(path, line_no, "expected 2 fields 't_s,value', found 1");
  if (content.find(',', comma + 1) != std::string_view::npos)
    fail(path, line_no, "expected 2 fields 't_s,value', found more");
  const double t = parse_number(content.substr(0, comma), path, line_no, "time");
  const double v = parse_number(content.substr(comma + 1), path, line_no, "value");
  if (!out.t_s.empty() && !(t > out.t_s.back())) {
    char msg[160];
    std::snprintf(msg, sizeof msg, "time %.9g s does not increase (previous sample %.9g s)", t,
                  out.t_s.back());
    fail(path, line_no, msg);
  }
  out.t_s.push_back(t);
  out.value.push_back(v);
}

// The common line, "t,v" with LF or CRLF and numbers in the writer's shape, in one scan: parsed,
// checked for increasing time and appended, returning the start of the next line. nullptr (and
// nothing appended) for anything else, which the general path then reads (or names the error
// of) exactly as before: spaces, other number shapes, a third field, time not increasing.
const char* add_plain_sample(const char* p, const char* end, TimedStream& out) {
  double t = 0.0, v = 0.0;
  const char* next = parse_decimal_pair_line(p, end, t, v);
  if (next == nullptr || (!out.t_s.empty() && !(t > out.t_s.back()))) return nullptr;
  out.t_s.push_back(t);
  out.value.push_back(v);
  return next;
}

// Lines in text (memchr is vectorised; std::count is not at -O2).
std::size_t count_lines(std::string_view text) {
  std::size_t lines = 1;
  const char* p = text.data();
  const char* const end = p + text.size();
  while (const void* nl = std::memchr(p, '\n', static_cast<std::size_t>(end - p))) {
    ++lines;
    p = static_cast<const char*>(nl) + 1;
  }
  return lines;
}

// Room for the samples, to size the vectors once: the lines of the first 256 kB scaled to the
// whole file, with a quarter to spare (a pass over all of it cost 3 % of the paper case; the
// writer's lines only grow longer as time gains digits). Should the file's later lines be
// shorter, the vectors simply grow.
std::size_t expected_lines(std::string_view text) {
  constexpr std::size_t kSample = std::size_t{1} << 18;
  if (text.size() <= 2 * kSample) return count_lines(text);
  const std::size_t sampled = count_lines(text.substr(0, kSample));
  return sampled * (text.size() / kSample + 1) / 4 * 5 + 16;
}

}  // namespace

void advise_huge_pages(const void* data, std::size_t bytes) {
  constexpr std::uintptr_t kHuge = std::uintptr_t{1} << 21;
  const auto begin = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t first = (begin + kHuge - 1) & ~(kHuge - 1);
  const std::uintptr_t last = (begin + bytes) & ~(kHuge - 1);
  if (last > first)
    ::madvise(reinterpret_cast<void*>(first), static_cast<std::size_t>(last - first),
              MADV_HUGEPAGE);
}

TimedStream read_stream_csv(const std::string& path, std::size_t min_samples) {
  MappedFile file(path);
  const std::string_view text = file.text();
  // The vectors are sized once, for the same reason the file is mapped.
  TimedStream out;
  out.path = path;
  const std::size_t lines = expected_lines(text);
  out.t_s.reserve(lines);
  out.value.reserve(lines);
  // The part that will surely be filled: the estimate without its quarter to spare, less 10 %.
  const std::size_t surely_filled_bytes = lines / 5 * 4 / 10 * 9 * sizeof(double);
  advise_huge_pages(out.t_s.data(), surely_filled_bytes);
  advise_huge_pages(out.value.data(), surely_filled_bytes);
  const char* const text_end = text.data() + text.size();
  std::size_t pos = 0;
  std::size_t line_no = 0;
  bool header_seen = false;
  std::size_t blank_since = 0;  // first blank line of the current run of blank lines
  while (pos < text.size()) {
    ++line_no;
    if (header_seen && !blank_since) {
      if (const char* next = add_plain_sample(text.data() + pos, text_end, out)) {
        pos = static_cast<std::size_t>(next - text.data());
        file.release_before(pos);
        continue;
      }
    }
    const auto* nl =
        static_cast<const char*>(std::memchr(text.data() + pos, '\n', text.size() - pos));
    const std::size_t eol =
        nl == nullptr ? text.size() : static_cast<std::size_t>(nl - text.data());
    const std::string_view line(text.data() + pos, eol - pos);
    pos = nl == nullptr ? text.size() : eol + 1;
    const std::string_view content = trim(line);
    if (content.empty()) {
      if (!blank_since) blank_since = line_no;
      continue;
    }
    if (blank_since) fail(path, blank_since, "blank line inside the data");
    if (!header_seen) {
      check_header(content, path, line_no);
      header_seen = true;
      continue;
    }
    add_sample(content, path, line_no, out);
  }
  if (!header_seen) throw InputError(path + ":1: empty file (expected the header 't_s,value')");
  if (out.t_s.size() < min_samples)
    throw InputError(path + ": too short: " + std::to_string(out.t_s.size()) +
                     " samples (at least " + std::to_string(min_samples) + " needed)");
  return out;
}

}  // namespace sweepbench::daemon
