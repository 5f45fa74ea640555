#include "drivers/imu_stream_driver.h"

#include <poll.h>
#include <time.h>

#include <algorithm>

namespace sweepbench::drivers {

namespace {
constexpr int kPollMs = 50;  // bounds how long deactivate() waits for the thread
}

ImuStreamDriver::ImuStreamDriver(std::string name, ThreadId thread_id, ImuStreamOptions options,
                                 std::vector<std::string> transport_counter_names)
    : name_(std::move(name)),
      thread_id_(thread_id),
      options_(options),
      counters_(counter_names(std::move(transport_counter_names))),
      ring_(options.ring_capacity) {}

ImuStreamDriver::~ImuStreamDriver() {
  // Subclasses call deactivate() in their destructors (the virtual transport must still exist);
  // this only guards against a thread left running by a subclass that forgot.
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
}

std::vector<std::string> ImuStreamDriver::counter_names(std::vector<std::string> transport) {
  std::vector<std::string> names = {"frames",     "samples",  "lost_samples", "overruns",
                                    "reconnects", "timeouts", "disconnects",  "read_errors"};
  names.insert(names.end(), transport.begin(), transport.end());
  return names;
}

std::string ImuStreamDriver::thread_warning() const {
  std::lock_guard lock(warning_mutex_);
  return thread_warning_;
}

DeviceStatus ImuStreamDriver::configure() {
  if (state_ == LifecycleState::active)
    return DeviceStatus::failure(name_ + ": configure while active");
  DeviceStatus status = open_transport();
  state_ = status.ok ? LifecycleState::inactive : LifecycleState::error;
  return status;
}

DeviceStatus ImuStreamDriver::activate() {
  if (state_ != LifecycleState::inactive)
    return DeviceStatus::failure(name_ + ": activate in state " + to_string(state_.load()));
  stopping_ = false;
  link_status_ = IoStatus::ok;
  last_frame_ns_ = monotonic_ns();
  thread_ = std::thread([this] { run(); });
  state_ = LifecycleState::active;
  return DeviceStatus::success();
}

DeviceStatus ImuStreamDriver::deactivate() {
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
  close_transport();
  if (state_ == LifecycleState::active) state_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

void ImuStreamDriver::deliver(const RateSample& sample, std::uint32_t lost_before) {
  if (lost_before) counters_.add(kLostSamples, lost_before);
  if (ring_.try_push(sample)) {
    counters_.add(kSamples);
  } else {
    counters_.add(kOverruns);
  }
}

void ImuStreamDriver::set_link(IoStatus status, const std::string& message) {
  const IoStatus before = link_status_.exchange(status);
  if (status == before || status == IoStatus::ok) return;
  lost_events_.fetch_add(1);
  if (on_lost_) on_lost_(status, message);
}

bool ImuStreamDriver::reopen_with_backoff() {
  int wait_ms = options_.reopen_min_ms;
  while (!stopping_) {
    // Sleep in poll-sized slices so deactivate() is not held up by a long backoff.
    for (int slept = 0; slept < wait_ms && !stopping_; slept += kPollMs) {
      timespec ts{0, static_cast<long>(std::min(kPollMs, wait_ms - slept)) * 1'000'000L};
      nanosleep(&ts, nullptr);
    }
    if (stopping_) return false;
    if (open_transport().ok) {
      reset_decoder();
      counters_.add(kReconnects);
      last_frame_ns_ = monotonic_ns();
      return true;
    }
    wait_ms = std::min(wait_ms * 2, options_.reopen_max_ms);
  }
  return false;
}

void ImuStreamDriver::run() {
  {
    const std::string warning = apply_thread_spec(thread_id_);
    std::lock_guard lock(warning_mutex_);
    thread_warning_ = warning;
  }
  while (!stopping_) {
    pollfd pfd{transport_fd(), POLLIN, 0};
    const int rc = poll(&pfd, 1, kPollMs);
    IoStatus io = IoStatus::would_block;
    if (rc > 0 && (pfd.revents & (POLLIN | POLLHUP | POLLERR))) {
      io = read_available();
      // POLLHUP without data: the peer is gone (a pty whose master closed reports this).
      if (io == IoStatus::would_block && (pfd.revents & (POLLHUP | POLLERR)) &&
          !(pfd.revents & POLLIN))
        io = IoStatus::disconnected;
    } else if (rc < 0 && errno != EINTR) {
      io = IoStatus::error;
    }
    const std::int64_t now = monotonic_ns();
    const std::int64_t stall_ns = std::int64_t{options_.stall_timeout_ms} * 1'000'000;
    if (io == IoStatus::ok) {
      // Recovered only once a frame came (bytes of garbage do not make a stream).
      if (link_status_ != IoStatus::ok && now - last_frame_ns_ <= stall_ns)
        link_status_ = IoStatus::ok;
      if (const int wait_us = read_wait_us(); wait_us > 0) {
        const timespec ts{0, static_cast<long>(wait_us) * 1000};
        nanosleep(&ts, nullptr);
      }
    } else if (io == IoStatus::disconnected) {
      counters_.add(kDisconnects);
      const std::string transport = transport_name();
      set_link(IoStatus::disconnected,
               name_ + ": stream lost: the transport " + (transport.empty() ? "" : transport + " ") +
                   "hung up (peer closed, or the interface went down)");
      close_transport();
      if (!reopen_with_backoff()) break;
      continue;
    } else if (io == IoStatus::error) {
      counters_.add(kReadErrors);
    }
    if (now - last_frame_ns_ > stall_ns && link_status_ == IoStatus::ok) {
      counters_.add(kTimeouts);
      set_link(IoStatus::timeout, name_ + ": stream lost: no frame for " +
                                      std::to_string(options_.stall_timeout_ms) + " ms");
    }
  }
}

}  // namespace sweepbench::drivers
