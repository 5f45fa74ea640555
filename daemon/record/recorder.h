// The run directory (DESIGN.md "Run directory"; byte layout in docs/run-directory.md):
//   <run>/config.json    the bench config as run, the capture parameters and the stream list
//   <run>/streams/*.sbs  raw sample streams: append-only, block-checksummed (CRC-32)
//   <run>/events.jsonl   one JSON object per line: {"t_ns": CLOCK_MONOTONIC, "event": ...}
//
// Promises:
// - Samples are written in blocks of at most block_records records; a block reaches the file
//   whole (header, records, CRC-32 trailer) in one write(). flush() closes the current partial
//   block and fdatasync()s streams and events; maybe_flush() does so once flush_interval has
//   passed (default 0.5 s, so at least once a second). A crash loses at most what came after
//   the last flush; everything before it reads back intact.
// - A write the disk refuses (ENOSPC, EIO) throws DiskWriteError (daemon/record/disk.h). The stream
//   file is cut back to its last complete block and takes no more records (append throws
//   again; flush does nothing); events not yet written stay queued for the next flush.
// - The reader verifies the file header and every block's CRC and stops at the first block
//   that is truncated or corrupt, keeping everything before it and saying where it stopped.
// Thread-safety: one thread writes samples and flushes; event() may be called from any thread.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "drivers/samples.h"

namespace sweepbench::daemon {

enum class RecordKind : std::uint32_t { rate = 1, angle = 2 };

inline constexpr std::size_t kRateRecordBytes = 64;
inline constexpr std::size_t kAngleRecordBytes = 48;
inline constexpr std::size_t kStreamHeaderBytes = 64;
inline constexpr std::size_t kBlockHeaderBytes = 24;
inline constexpr std::uint32_t kBlockMagic = 0x4B4C4253;  // "SBLK" little-endian

// One stream file. Not thread-safe: one writer thread.
class StreamWriter {
 public:
  // Creates `path` (must not exist) and writes its header. Throws std::runtime_error naming it.
  StreamWriter(std::string path, std::uint32_t stream_id, RecordKind kind, const std::string& name,
               std::size_t block_records);
  ~StreamWriter();
  StreamWriter(const StreamWriter&) = delete;
  StreamWriter& operator=(const StreamWriter&) = delete;

  void append(const drivers::RateSample* samples, std::size_t count);
  void append(const drivers::AngleSample* samples, std::size_t count);
  // Writes the partial block (if any) and fdatasync()s.
  void flush();
  std::uint64_t records() const { return records_; }
  const std::string& path() const { return path_; }

 private:
  void add_record(const std::uint8_t* record);
  void write_block();

  std::string path_;
  std::uint32_t stream_id_;
  RecordKind kind_;
  std::size_t record_bytes_;
  std::size_t block_records_;
  int fd_ = -1;
  std::vector<std::uint8_t> block_;  // header + records of the block being filled
  std::size_t pending_ = 0;
  std::uint64_t records_ = 0;  // written to the file or pending
  std::uint64_t block_first_ = 0;
  std::uint64_t committed_bytes_ = 0;  // header + complete blocks on disk
  bool failed_ = false;                // a write failed: the file ends at committed_bytes_
  int failed_errno_ = 0;
};

class Recorder {
 public:
  struct Options {
    std::size_t block_records = 1024;
    std::chrono::milliseconds flush_interval{500};
  };
  struct StreamInfo {
    std::string name;
    RecordKind kind;
    nlohmann::json description;  // stored in config.json "streams"
  };

  // Creates run_dir (it must not exist, or be an empty directory) with streams/, the stream
  // files, events.jsonl, and config.json = config plus {"streams": {...}}. Throws
  // std::runtime_error naming the path.
  Recorder(std::string run_dir, nlohmann::json config, const std::vector<StreamInfo>& streams,
           Options options);
  Recorder(std::string run_dir, nlohmann::json config, const std::vector<StreamInfo>& streams)
      : Recorder(std::move(run_dir), std::move(config), streams, Options{}) {}
  ~Recorder();

  StreamWriter& stream(const std::string& name);
  // Appends {"t_ns": now, ...fields} to events.jsonl (written at the next flush). Any thread.
  void event(const std::string& kind, nlohmann::json fields = nlohmann::json::object());
  // Flushes if flush_interval passed since the last flush. Returns whether it flushed.
  bool maybe_flush();
  void flush();
  std::uint64_t flushes() const { return flushes_; }
  const std::string& run_dir() const { return run_dir_; }

 private:
  std::string run_dir_;
  Options options_;
  std::vector<std::pair<std::string, std::unique_ptr<StreamWriter>>> streams_;
  int events_fd_ = -1;
  std::mutex events_mutex_;
  std::string events_pending_;
  std::chrono::steady_clock::time_point last_flush_;
  std::uint64_t flushes_ = 0;
};

// What the reader found in one stream file.
struct StreamFileReport {
  std::string path;
  std::string name;
  RecordKind kind = RecordKind::rate;
  std::uint32_t stream_id = 0;
  std::uint64_t blocks = 0;        // intact blocks
  std::uint64_t records = 0;       // in intact blocks
  std::uint64_t intact_bytes = 0;  // header + intact blocks: the file is good up to here
  std::uint64_t file_bytes = 0;
  bool complete = true;  // false: a truncated or corrupt block follows intact_bytes
  std::string problem;   // why reading stopped, naming the block and byte offset
};

struct RateStream {
  StreamFileReport report;
  std::vector<drivers::RateSample> samples;
};
struct AngleStream {
  StreamFileReport report;
  std::vector<drivers::AngleSample> samples;
};

// Throw std::runtime_error naming the file if it cannot be read, its header is bad, or it
// holds the other kind of record. A bad block is not an error: see StreamFileReport.
RateStream read_rate_stream(const std::string& path);
AngleStream read_angle_stream(const std::string& path);

}  // namespace sweepbench::daemon
