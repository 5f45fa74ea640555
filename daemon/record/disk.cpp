#include "daemon/record/disk.h"

#include <fcntl.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <utility>

namespace sweepbench::daemon {

namespace fs = std::filesystem;

DiskWriteError::DiskWriteError(const std::string& path, const std::string& what_failed, int errnum)
    : std::runtime_error(path + ": " + what_failed + ": " + std::strerror(errnum)),
      path_(path),
      errnum_(errnum) {}

bool DiskWriteError::disk_full() const { return errnum_ == ENOSPC || errnum_ == EDQUOT; }

void write_file_atomically(const std::string& path, std::string_view text) {
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw DiskWriteError(path, "cannot create file", errno);
  auto fail = [&](const char* what) {
    const int e = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    throw DiskWriteError(path, what, e);
  };
  const char* p = text.data();
  std::size_t left = text.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      fail("write failed");
    }
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  // Without the sync a crash after the rename can leave an empty file under the final name.
  if (::fsync(fd) != 0) fail("fsync failed");
  if (::close(fd) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    throw DiskWriteError(path, "close failed", e);
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    throw DiskWriteError(path, "cannot rename into place", e);
  }
}

std::optional<DiskSpace> disk_space(const std::string& path) {
  fs::path p = path.empty() ? fs::path(".") : fs::path(path);
  struct statvfs st {};
  // The data directory may not exist yet: ask about the folder it will be created in.
  while (::statvfs(p.c_str(), &st) != 0) {
    if (errno != ENOENT || !p.has_parent_path() || p.parent_path() == p) return std::nullopt;
    p = p.parent_path();
  }
  DiskSpace d;
  d.free_bytes = static_cast<std::uint64_t>(st.f_bavail) * st.f_frsize;
  d.total_bytes = static_cast<std::uint64_t>(st.f_blocks) * st.f_frsize;
  return d;
}

std::string no_space_reason(const std::string& data_dir) {
  const auto d = disk_space(data_dir);
  return "no space left on device (data_dir " + data_dir + ", " +
         (d ? std::to_string(d->free_bytes) : std::string("unknown")) + " bytes free)";
}

SpaceReserve::SpaceReserve(std::string path, std::uint64_t bytes) : path_(std::move(path)) {
  if (bytes == 0) return;
  const int fd = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) return;
  const int rc = ::posix_fallocate(fd, 0, static_cast<off_t>(bytes));
  ::close(fd);
  if (rc != 0) {
    ::unlink(path_.c_str());
    return;
  }
  held_ = true;
}

SpaceReserve::~SpaceReserve() { release(); }

SpaceReserve::SpaceReserve(SpaceReserve&& other) noexcept
    : path_(std::move(other.path_)), held_(std::exchange(other.held_, false)) {}

SpaceReserve& SpaceReserve::operator=(SpaceReserve&& other) noexcept {
  if (this != &other) {
    release();
    path_ = std::move(other.path_);
    held_ = std::exchange(other.held_, false);
  }
  return *this;
}

void SpaceReserve::release() {
  if (!held_) return;
  ::unlink(path_.c_str());
  held_ = false;
}

}  // namespace sweepbench::daemon
