#include "daemon/service/sd_notify.h"

#include <systemd/sd-daemon.h>

#include <condition_variable>
#include <cstdlib>
#include <deque>
#include <mutex>
#include <thread>

#include "drivers/threads.h"

namespace sweepbench::daemon {

namespace {

// libsystemd's sd_notify() sends on a blocking datagram socket: when the manager does not read
// (hung, or its queue full) the sender blocks. The daemon's main loop, which also serves the
// control socket (abort!), must never wait on that, so messages go through a queue to one
// sender thread. The queue is bounded; when it is full the oldest message is dropped (STATUS
// and WATCHDOG are only ever superseded; READY and STOPPING are kept).
class Sender {
 public:
  static Sender& instance() {
    static Sender* s = new Sender;  // never destroyed: the thread may be blocked at exit
    return *s;
  }
  bool post(std::string text) {
    if (std::getenv("NOTIFY_SOCKET") == nullptr) return false;
    {
      std::lock_guard lock(mutex_);
      if (!thread_started_) {
        std::thread([this] {
          (void)drivers::apply_thread_spec(drivers::ThreadId::sd_notify);  // names it only
          run();
        }).detach();
        thread_started_ = true;
      }
      if (queue_.size() >= kCapacity) {
        for (auto it = queue_.begin(); it != queue_.end(); ++it) {
          if (it->rfind("READY=1", 0) != 0 && it->rfind("STOPPING=1", 0) != 0) {
            queue_.erase(it);
            ++dropped_;
            break;
          }
        }
      }
      queue_.push_back(std::move(text));
    }
    cv_.notify_one();
    return true;
  }
  std::uint64_t dropped() const {
    std::lock_guard lock(mutex_);
    return dropped_;
  }
  bool flush(std::chrono::milliseconds timeout) {
    std::unique_lock lock(mutex_);
    return idle_cv_.wait_for(lock, timeout, [&] { return queue_.empty() && !sending_; });
  }

 private:
  static constexpr std::size_t kCapacity = 64;
  void run() {
    std::unique_lock lock(mutex_);
    while (true) {
      cv_.wait(lock, [&] { return !queue_.empty(); });
      std::string text = std::move(queue_.front());
      queue_.pop_front();
      sending_ = true;
      lock.unlock();
      // unset_environment = 0: the variables stay for later notifications.
      (void)sd_notify(0, text.c_str());
      lock.lock();
      sending_ = false;
      if (queue_.empty()) idle_cv_.notify_all();
    }
  }
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::condition_variable idle_cv_;
  std::deque<std::string> queue_;
  bool thread_started_ = false;
  bool sending_ = false;
  std::uint64_t dropped_ = 0;
};

bool send(const std::string& text) {
  return Sender::instance().post(text);
}

std::string one_line(std::string s) {
  for (char& c : s)
    if (c == '\n') c = ' ';
  return s;
}

}  // namespace

bool notify_ready(const std::string& status) {
  return send("READY=1\nSTATUS=" + one_line(status));
}
bool notify_status(const std::string& status) {
  return send("STATUS=" + one_line(status));
}
bool notify_watchdog() {
  return send("WATCHDOG=1");
}
bool notify_stopping(const std::string& status) {
  return send("STOPPING=1\nSTATUS=" + one_line(status));
}
std::uint64_t notify_dropped() {
  return Sender::instance().dropped();
}
bool notify_flush(std::chrono::milliseconds timeout) {
  return Sender::instance().flush(timeout);
}

std::optional<std::chrono::microseconds> watchdog_interval() {
  uint64_t usec = 0;
  if (sd_watchdog_enabled(0, &usec) > 0 && usec > 0) return std::chrono::microseconds(usec);
  return std::nullopt;
}

}  // namespace sweepbench::daemon
