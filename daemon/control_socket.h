// The daemon's control socket (DESIGN.md "Control socket"): a Unix stream socket, one JSON
// object per line each way. Requests: {"cmd": "run", "test": {...}, "source": "name",
// "subscribe": bool}, {"cmd": "status"}, {"cmd": "abort"}, {"cmd": "confirm"}, {"cmd": "list"},
// {"cmd": "get", "run_id": "..."}, {"cmd": "subscribe"}. Replies: {"ok": true, ...} or
// {"ok": false, "error": "..."}. After "subscribe" (or "run" with "subscribe": true) the
// connection also receives every run event ({"event": ...}) until the client closes it.
//
// A malformed line (not JSON, not an object, unknown cmd, wrong field types) gets an error
// reply and the connection stays usable; a line longer than kMaxRequestBytes gets an error and
// the connection is closed (there is no telling where the next request starts). A subscriber
// that does not read is dropped once kMaxPendingBytes are queued for it, so one slow client
// cannot stall the daemon. One thread ("control") serves every connection with poll().
#pragma once

#include <sys/types.h>

#include <atomic>
#include <deque>
#include <functional>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

namespace sweepbench::daemon {

class RunController;

inline constexpr std::size_t kMaxRequestBytes = 1 << 20;
inline constexpr std::size_t kMaxPendingBytes = 4 << 20;

class ControlSocket {
 public:
  // Binds path (a stale socket file is replaced), sets mode 0660 and, when group is not empty,
  // that group. Throws std::runtime_error naming the path or the group.
  ControlSocket(std::string path, const std::string& group, RunController& controller);
  ~ControlSocket();
  ControlSocket(const ControlSocket&) = delete;
  ControlSocket& operator=(const ControlSocket&) = delete;

  void start();
  void stop();
  // Queues an event for every subscriber (any thread).
  void publish(const nlohmann::json& event);
  const std::string& path() const { return path_; }

  // The reply to one request line (no I/O; exposed for tests). *subscribe is set when the
  // connection should receive events from now on.
  nlohmann::json handle(const std::string& line, bool* subscribe);

 private:
  struct Client {
    int fd = -1;
    std::string in;
    std::string out;
    bool subscribed = false;
    bool close_after_write = false;
  };
  void serve();
  nlohmann::json list_runs() const;
  nlohmann::json get_run(const std::string& run_id) const;

  std::string path_;
  RunController& controller_;
  int listen_fd_ = -1;
  int wake_fd_ = -1;  // eventfd: new events or stop
  std::atomic<bool> stopping_{false};
  std::mutex events_mutex_;
  std::deque<std::string> events_;
  std::thread thread_;
};

}  // namespace sweepbench::daemon
