#include "drivers/device.h"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace sweepbench::drivers {

const char* to_string(LifecycleState state) {
  switch (state) {
    case LifecycleState::unconfigured: return "unconfigured";
    case LifecycleState::inactive: return "inactive";
    case LifecycleState::active: return "active";
    case LifecycleState::error: return "error";
  }
  return "?";
}

const char* to_string(IoStatus status) {
  switch (status) {
    case IoStatus::ok: return "ok";
    case IoStatus::would_block: return "would_block";
    case IoStatus::timeout: return "timeout";
    case IoStatus::bad_data: return "bad_data";
    case IoStatus::disconnected: return "disconnected";
    case IoStatus::error: return "error";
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

const std::vector<ThreadSpec>& thread_table() {
  // The one table of the system's threads. Capture threads above the recorder, the recorder
  // above analysis; the control socket and main loop run at normal priority.
  static const std::vector<ThreadSpec> table = {
      {"imu-serial", 80, -1}, {"imu-can", 80, -1},  {"adc-iio", 80, -1},
      {"gpio-events", 85, -1}, {"table-modbus", 70, -1}, {"recorder", 60, -1},
      {"analysis", 0, -1},    {"control", 0, -1},   {"main", 0, -1},
  };
  return table;
}

const ThreadSpec& thread_spec(std::string_view name) {
  for (const auto& spec : thread_table())
    if (name == spec.name) return spec;
  throw std::out_of_range("thread table has no thread named '" + std::string(name) + "'");
}

std::string apply_thread_spec(const ThreadSpec& spec) {
  std::string warning;
  char short_name[16] = {};
  std::strncpy(short_name, spec.name, sizeof short_name - 1);
  pthread_setname_np(pthread_self(), short_name);
  if (spec.fifo_priority > 0) {
    sched_param param{};
    param.sched_priority = spec.fifo_priority;
    const int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &param);
    if (rc != 0)
      warning += std::string("thread ") + spec.name + ": SCHED_FIFO " +
                 std::to_string(spec.fifo_priority) + " not applied (" + std::strerror(rc) +
                 "), running with normal scheduling; ";
  }
  if (spec.cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(spec.cpu, &set);
    const int rc = pthread_setaffinity_np(pthread_self(), sizeof set, &set);
    if (rc != 0)
      warning += std::string("thread ") + spec.name + ": CPU " + std::to_string(spec.cpu) +
                 " affinity not applied (" + std::strerror(rc) + "); ";
  }
  return warning;
}

std::string lock_memory() {
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
    return std::string("mlockall failed (") + std::strerror(errno) + "): pages may be swapped";
  return "";
}

}  // namespace sweepbench::drivers
