#include "drivers/device.h"

#include <stdexcept>

#include <sys/mman.h>

#include <cerrno>
#include <cstring>

namespace sweepbench::drivers {

const char* to_string(LifecycleState state) {
  switch (state) {
    case LifecycleState::unconfigured:
      return "unconfigured";
    case LifecycleState::inactive:
      return "inactive";
    case LifecycleState::active:
      return "active";
    case LifecycleState::error:
      return "error";
  }
  return "?";
}

const char* to_string(IoStatus status) {
  switch (status) {
    case IoStatus::ok:
      return "ok";
    case IoStatus::would_block:
      return "would_block";
    case IoStatus::timeout:
      return "timeout";
    case IoStatus::bad_data:
      return "bad_data";
    case IoStatus::disconnected:
      return "disconnected";
    case IoStatus::error:
      return "error";
  }
  return "?";
}

Counters::Counters(std::vector<std::string> names)
    : names_(std::move(names)), values_(new std::atomic<std::uint64_t>[names_.size()]) {
  for (std::size_t i = 0; i < names_.size(); ++i) values_[i].store(0);
}

std::vector<std::pair<std::string, std::uint64_t>> Counters::snapshot() const {
  std::vector<std::pair<std::string, std::uint64_t>> out;
  out.reserve(names_.size());
  for (std::size_t i = 0; i < names_.size(); ++i) out.emplace_back(names_[i], get(i));
  return out;
}

std::string lock_memory() {
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
    return std::string("mlockall failed (") + std::strerror(errno) + "): pages may be swapped";
  return "";
}

void throw_if_failed(const DeviceStatus& status) {
  if (!status.ok) throw std::runtime_error(status.message);
}

}  // namespace sweepbench::drivers
