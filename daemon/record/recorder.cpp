#include "daemon/record/recorder.h"

#include "daemon/record/disk.h"
#include "drivers/crc32.h"
#include "drivers/monotonic_clock.h"

#include <fcntl.h>
#include <unistd.h>

#include <bit>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace sweepbench::daemon {

// The file format is little-endian; records are copied field by field into it, which is the
// identity on the little-endian hosts we run on. A big-endian port would byte-swap here.
static_assert(std::endian::native == std::endian::little, "stream files are little-endian");

namespace {

namespace fs = std::filesystem;
constexpr char kFileMagic[8] = {'S', 'W', 'B', 'S', 'T', 'R', 'M', '1'};
constexpr std::uint32_t kFormatVersion = 1;
using drivers::crc32_ieee;
using drivers::monotonic_ns;

template <typename T>
void put(std::uint8_t* p, std::size_t offset, T v) {
  std::memcpy(p + offset, &v, sizeof v);
}
template <typename T>
T get(const std::uint8_t* p, std::size_t offset) {
  T v;
  std::memcpy(&v, p + offset, sizeof v);
  return v;
}

void write_all(int fd, const void* data, std::size_t size, const std::string& path) {
  const auto* p = static_cast<const std::uint8_t*>(data);
  while (size > 0) {
    const ssize_t n = ::write(fd, p, size);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw DiskWriteError(path, "write failed", errno);
    }
    p += n;
    size -= static_cast<std::size_t>(n);
  }
}

void encode_rate(const drivers::RateSample& s, std::uint8_t* r) {
  std::memset(r, 0, kRateRecordBytes);
  put(r, 0, s.counter);
  put(r, 4, s.status);
  put(r, 8, s.t_host_before_ns);
  put(r, 16, s.t_host_after_ns);
  put(r, 24, s.t_kernel_ns);
  put(r, 32, s.t_strobe_ns);
  for (int i = 0; i < 3; ++i) put(r, 40 + 8 * i, s.rate_dps[i]);
}

drivers::RateSample decode_rate(const std::uint8_t* r) {
  drivers::RateSample s;
  s.counter = get<std::uint32_t>(r, 0);
  s.status = get<std::uint8_t>(r, 4);
  s.t_host_before_ns = get<std::int64_t>(r, 8);
  s.t_host_after_ns = get<std::int64_t>(r, 16);
  s.t_kernel_ns = get<std::int64_t>(r, 24);
  s.t_strobe_ns = get<std::int64_t>(r, 32);
  for (int i = 0; i < 3; ++i) s.rate_dps[i] = get<double>(r, 40 + 8 * i);
  return s;
}

void encode_angle(const drivers::AngleSample& s, std::uint8_t* r) {
  std::memset(r, 0, kAngleRecordBytes);
  put(r, 0, s.index);
  put(r, 8, s.t_host_before_ns);
  put(r, 16, s.t_host_after_ns);
  put(r, 24, s.t_device_ns);
  put(r, 32, s.raw);
  put(r, 40, s.angle_deg);
}

drivers::AngleSample decode_angle(const std::uint8_t* r) {
  drivers::AngleSample s;
  s.index = get<std::uint64_t>(r, 0);
  s.t_host_before_ns = get<std::int64_t>(r, 8);
  s.t_host_after_ns = get<std::int64_t>(r, 16);
  s.t_device_ns = get<std::int64_t>(r, 24);
  s.raw = get<std::int32_t>(r, 32);
  s.angle_deg = get<double>(r, 40);
  return s;
}

std::size_t record_bytes_of(RecordKind kind) {
  return kind == RecordKind::rate ? kRateRecordBytes : kAngleRecordBytes;
}

}  // namespace

// ---- StreamWriter ----------------------------------------------------------------------------

StreamWriter::StreamWriter(std::string path, std::uint32_t stream_id, RecordKind kind,
                           const std::string& name, std::size_t block_records)
    : path_(std::move(path)),
      stream_id_(stream_id),
      kind_(kind),
      record_bytes_(record_bytes_of(kind)),
      block_records_(block_records) {
  if (block_records_ == 0 || block_records_ > 1'000'000)
    throw std::invalid_argument(path_ + ": block_records must be 1..1000000");
  if (name.size() >= 32) throw std::invalid_argument(path_ + ": stream name longer than 31 bytes");
  fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_APPEND | O_CLOEXEC, 0644);
  if (fd_ < 0) throw std::runtime_error(path_ + ": cannot create: " + std::strerror(errno));
  std::uint8_t header[kStreamHeaderBytes] = {};
  std::memcpy(header, kFileMagic, 8);
  put(header, 8, kFormatVersion);
  put(header, 12, stream_id_);
  put(header, 16, static_cast<std::uint32_t>(kind_));
  put(header, 20, static_cast<std::uint32_t>(record_bytes_));
  put(header, 24, static_cast<std::uint32_t>(block_records_));
  std::memcpy(header + 28, name.data(), name.size());
  put(header, 60, crc32_ieee(header, 60));
  write_all(fd_, header, sizeof header, path_);
  committed_bytes_ = sizeof header;
  block_.reserve(kBlockHeaderBytes + block_records_ * record_bytes_ + 4);
  block_.resize(kBlockHeaderBytes);
}

StreamWriter::~StreamWriter() {
  try {
    flush();
  } catch (const std::exception&) {
    // Destructors must not throw; the reader will report the missing tail.
  }
  if (fd_ >= 0) ::close(fd_);
}

void StreamWriter::add_record(const std::uint8_t* record) {
  if (failed_) throw DiskWriteError(path_, "stream stopped after an earlier write failure", failed_errno_);
  if (pending_ == 0) block_first_ = records_;
  block_.insert(block_.end(), record, record + record_bytes_);
  ++pending_;
  ++records_;
  if (pending_ == block_records_) write_block();
}

void StreamWriter::append(const drivers::RateSample* samples, std::size_t count) {
  if (kind_ != RecordKind::rate) throw std::logic_error(path_ + ": not a rate stream");
  std::uint8_t r[kRateRecordBytes];
  for (std::size_t i = 0; i < count; ++i) {
    encode_rate(samples[i], r);
    add_record(r);
  }
}

void StreamWriter::append(const drivers::AngleSample* samples, std::size_t count) {
  if (kind_ != RecordKind::angle) throw std::logic_error(path_ + ": not an angle stream");
  std::uint8_t r[kAngleRecordBytes];
  for (std::size_t i = 0; i < count; ++i) {
    encode_angle(samples[i], r);
    add_record(r);
  }
}

void StreamWriter::write_block() {
  if (pending_ == 0) return;
  put(block_.data(), 0, kBlockMagic);
  put(block_.data(), 4, stream_id_);
  put(block_.data(), 8, static_cast<std::uint32_t>(pending_));
  put(block_.data(), 12, std::uint32_t{0});
  put(block_.data(), 16, block_first_);
  const std::uint32_t crc = crc32_ieee(block_.data(), block_.size());
  const auto* c = reinterpret_cast<const std::uint8_t*>(&crc);
  block_.insert(block_.end(), c, c + 4);
  // One write per block: a crash cuts at most the block being written.
  try {
    write_all(fd_, block_.data(), block_.size(), path_);
  } catch (const DiskWriteError& e) {
    // A short write (the disk filled) left part of a block: cut the file back to its last
    // complete block, so it reads back intact, and refuse further records (their order would
    // have a hole).
    (void)!::ftruncate(fd_, static_cast<off_t>(committed_bytes_));
    failed_ = true;
    failed_errno_ = e.errnum();
    records_ = block_first_;  // what the file holds
    block_.resize(kBlockHeaderBytes);
    pending_ = 0;
    throw;
  }
  committed_bytes_ += block_.size();
  block_.resize(kBlockHeaderBytes);
  pending_ = 0;
}

void StreamWriter::flush() {
  if (fd_ < 0 || failed_) return;
  write_block();
  if (fdatasync(fd_) != 0) throw DiskWriteError(path_, "fdatasync", errno);
}

// ---- Recorder --------------------------------------------------------------------------------

Recorder::Recorder(std::string run_dir, nlohmann::json config,
                   const std::vector<StreamInfo>& streams, Options options)
    : run_dir_(std::move(run_dir)), options_(options) {
  std::error_code ec;
  if (fs::exists(run_dir_) && !fs::is_empty(run_dir_, ec))
    throw std::runtime_error(run_dir_ + ": run directory exists and is not empty");
  fs::create_directories(fs::path(run_dir_) / "streams", ec);
  if (ec) throw std::runtime_error(run_dir_ + ": cannot create: " + ec.message());
  nlohmann::json stream_list = nlohmann::json::object();
  std::uint32_t id = 1;
  for (const auto& s : streams) {
    const std::string rel = "streams/" + s.name + ".sbs";
    streams_.emplace_back(
        s.name, std::make_unique<StreamWriter>((fs::path(run_dir_) / rel).string(), id, s.kind,
                                               s.name, options_.block_records));
    nlohmann::json d = s.description;
    d["file"] = rel;
    d["kind"] = s.kind == RecordKind::rate ? "rate" : "angle";
    d["stream_id"] = id;
    stream_list[s.name] = d;
    ++id;
  }
  config["streams"] = stream_list;
  // Compact: its size is linear in what it holds, however deeply a test config nests.
  write_file_atomically((fs::path(run_dir_) / "config.json").string(), config.dump() + '\n');
  const std::string events = (fs::path(run_dir_) / "events.jsonl").string();
  events_fd_ = ::open(events.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_APPEND | O_CLOEXEC, 0644);
  if (events_fd_ < 0) throw std::runtime_error(events + ": cannot create: " + std::strerror(errno));
  last_flush_ = std::chrono::steady_clock::now();
}

Recorder::~Recorder() {
  try {
    flush();
  } catch (const std::exception&) {
  }
  if (events_fd_ >= 0) ::close(events_fd_);
}

StreamWriter& Recorder::stream(const std::string& name) {
  for (auto& [n, w] : streams_)
    if (n == name) return *w;
  throw std::out_of_range("recorder: no stream '" + name + "'");
}

void Recorder::event(const std::string& kind, nlohmann::json fields) {
  nlohmann::json line = {{"t_ns", monotonic_ns()}, {"event", kind}};
  for (auto& [k, v] : fields.items()) line[k] = v;
  std::lock_guard lock(events_mutex_);
  events_pending_ += line.dump() + "\n";
}

bool Recorder::maybe_flush() {
  if (std::chrono::steady_clock::now() - last_flush_ < options_.flush_interval) return false;
  flush();
  return true;
}

void Recorder::flush() {
  for (auto& [n, w] : streams_) w->flush();
  std::string events;
  {
    std::lock_guard lock(events_mutex_);
    events.swap(events_pending_);
  }
  if (events_fd_ >= 0) {
    const std::string path = run_dir_ + "/events.jsonl";
    try {
      // Whole lines or none: a short write is cut back so a retry appends cleanly.
      const off_t before = ::lseek(events_fd_, 0, SEEK_END);
      try {
        if (!events.empty()) write_all(events_fd_, events.data(), events.size(), path);
      } catch (const DiskWriteError&) {
        if (before >= 0) (void)!::ftruncate(events_fd_, before);
        throw;
      }
      if (fdatasync(events_fd_) != 0) throw DiskWriteError(path, "fdatasync", errno);
    } catch (const DiskWriteError&) {
      // Kept for the next flush (after the run has freed its reserve, say).
      std::lock_guard lock(events_mutex_);
      events_pending_.insert(0, events);
      throw;
    }
  }
  last_flush_ = std::chrono::steady_clock::now();
  ++flushes_;
}

// ---- reading -----------------------------------------------------------------------------------

namespace {

template <typename Sample, typename Decode>
void read_stream(const std::string& path, RecordKind want, StreamFileReport& report,
                 std::vector<Sample>& out, Decode decode) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open");
  std::ostringstream ss;
  ss << in.rdbuf();
  const std::string data = ss.str();
  const auto* p = reinterpret_cast<const std::uint8_t*>(data.data());
  report.path = path;
  report.file_bytes = data.size();
  if (data.size() < kStreamHeaderBytes || std::memcmp(p, kFileMagic, 8) != 0)
    throw std::runtime_error(path + ": not a sweepbench stream file (bad magic)");
  if (get<std::uint32_t>(p, 60) != crc32_ieee(p, 60))
    throw std::runtime_error(path + ": stream file header CRC mismatch");
  if (get<std::uint32_t>(p, 8) != kFormatVersion)
    throw std::runtime_error(path + ": format version " + std::to_string(get<std::uint32_t>(p, 8)) +
                             " (this build reads " + std::to_string(kFormatVersion) + ")");
  report.stream_id = get<std::uint32_t>(p, 12);
  report.kind = static_cast<RecordKind>(get<std::uint32_t>(p, 16));
  const std::size_t record_bytes = get<std::uint32_t>(p, 20);
  const char* name = reinterpret_cast<const char*>(p + 28);
  report.name.assign(name, strnlen(name, 32));
  if (report.kind != want || record_bytes != record_bytes_of(want))
    throw std::runtime_error(path + ": holds " +
                             (report.kind == RecordKind::rate ? "rate" : "angle/other") +
                             " records, expected " + (want == RecordKind::rate ? "rate" : "angle"));
  std::size_t pos = kStreamHeaderBytes;
  report.intact_bytes = pos;
  auto stop = [&](const std::string& why) {
    report.complete = false;
    report.problem =
        "block " + std::to_string(report.blocks) + " at byte " + std::to_string(pos) + ": " + why;
  };
  while (pos < data.size()) {
    if (data.size() - pos < kBlockHeaderBytes + 4) {
      stop("truncated header (" + std::to_string(data.size() - pos) + " bytes left)");
      break;
    }
    const std::uint8_t* b = p + pos;
    if (get<std::uint32_t>(b, 0) != kBlockMagic) {
      stop("bad block magic");
      break;
    }
    const std::uint32_t count = get<std::uint32_t>(b, 8);
    const std::uint64_t first = get<std::uint64_t>(b, 16);
    const std::size_t block_bytes = kBlockHeaderBytes + std::size_t{count} * record_bytes + 4;
    if (count == 0 || count > 1'000'000) {
      stop("bad record count " + std::to_string(count));
      break;
    }
    if (data.size() - pos < block_bytes) {
      stop("truncated (" + std::to_string(data.size() - pos) + " of " +
           std::to_string(block_bytes) + " bytes)");
      break;
    }
    if (get<std::uint32_t>(b, block_bytes - 4) != crc32_ieee(b, block_bytes - 4)) {
      stop("CRC mismatch");
      break;
    }
    if (get<std::uint32_t>(b, 4) != report.stream_id || first != report.records) {
      stop("block out of sequence (first record " + std::to_string(first) + ", expected " +
           std::to_string(report.records) + ")");
      break;
    }
    for (std::uint32_t i = 0; i < count; ++i)
      out.push_back(decode(b + kBlockHeaderBytes + std::size_t{i} * record_bytes));
    report.records += count;
    ++report.blocks;
    pos += block_bytes;
    report.intact_bytes = pos;
  }
}

}  // namespace

RateStream read_rate_stream(const std::string& path) {
  RateStream s;
  read_stream(path, RecordKind::rate, s.report, s.samples, decode_rate);
  return s;
}

AngleStream read_angle_stream(const std::string& path) {
  AngleStream s;
  read_stream(path, RecordKind::angle, s.report, s.samples, decode_angle);
  return s;
}

}  // namespace sweepbench::daemon
