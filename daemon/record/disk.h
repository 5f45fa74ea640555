// Files the daemon and the CLI write, and the disk they land on.
//
// - write_file_atomically(): the whole file or nothing under its name (a .tmp beside it, fsync,
//   rename). On any failure the .tmp is removed and DiskWriteError says which file and why, with
//   the system's words ("No space left on device").
// - disk_space(): free and total bytes of the file system holding a path (statvfs; free is what
//   an unprivileged writer may use, f_bavail).
// - SpaceReserve: bytes held back on the data disk (a preallocated file) for the files a run
//   writes when it ends (report.json, report.html, bode.csv). A run that fills the disk, or a
//   disk that another process fills during a run, still gets its report: the reserve is
//   released just before the report is written.
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

namespace sweepbench::daemon {

// A write that the file system refused. what(): "<path>: <what failed>: <strerror>".
class DiskWriteError : public std::runtime_error {
 public:
  DiskWriteError(const std::string& path, const std::string& what_failed, int errnum);
  const std::string& path() const { return path_; }
  int errnum() const { return errnum_; }
  // ENOSPC or EDQUOT: the disk (or the quota) is full.
  bool disk_full() const;

 private:
  std::string path_;
  int errnum_;
};

// Throws DiskWriteError; never leaves `path`.tmp behind.
void write_file_atomically(const std::string& path, std::string_view text);

struct DiskSpace {
  std::uint64_t free_bytes = 0;   // available to this process (f_bavail * f_frsize)
  std::uint64_t total_bytes = 0;  // f_blocks * f_frsize
};
// nullopt when `path` (or the nearest existing parent) cannot be stat'ed.
std::optional<DiskSpace> disk_space(const std::string& path);

// "no space left on device (data_dir /var/lib/sweepbench, 12288 bytes free)": the reason a run
// ends with when its disk fills.
std::string no_space_reason(const std::string& data_dir);

class SpaceReserve {
 public:
  SpaceReserve() = default;
  // Preallocates `bytes` in `path` (posix_fallocate). A reserve that cannot be had (the disk is
  // already fuller than that) is empty: held() is false and the run goes on without it.
  SpaceReserve(std::string path, std::uint64_t bytes);
  ~SpaceReserve();
  SpaceReserve(SpaceReserve&& other) noexcept;
  SpaceReserve& operator=(SpaceReserve&& other) noexcept;
  SpaceReserve(const SpaceReserve&) = delete;
  SpaceReserve& operator=(const SpaceReserve&) = delete;

  bool held() const { return held_; }
  // Deletes the file (idempotent): its space is free for what comes next.
  void release();

 private:
  std::string path_;
  bool held_ = false;
};

}  // namespace sweepbench::daemon
