// The daemon's control socket (DESIGN.md "Control socket"): a Unix stream socket, one JSON
// object per line each way. Requests: {"cmd": "run", "test": {...}, "source": "name",
// "subscribe": bool, "operator": "name", "override": {"expired_calibration": "reason"}},
// {"cmd": "status"}, {"cmd": "abort"}, {"cmd": "confirm"}, {"cmd": "list"},
// {"cmd": "get", "run_id": "..."}, {"cmd": "subscribe"}. Replies: {"ok": true, ...} or
// {"ok": false, "error": "..."}. After "subscribe" (or "run" with "subscribe": true) the
// connection also receives every run event ({"event": ...}) until the client closes it.
//
// Every byte from a client is hostile. Request lines are parsed by parse_control_request()
// (daemon/service/control_request.h: size, nesting, string and array limits, UTF-8, number range,
// field types, checked before nlohmann's parser sees the line); every exception a request can
// raise is answered {"ok": false, "error": "..."} with the text escaped to printable ASCII, and
// the connection stays usable. A line longer than kMaxRequestBytes gets an error and the
// connection is closed (there is no telling where the next request starts). A subscriber that
// does not read is dropped once kMaxPendingBytes are queued for it, so one slow client cannot
// stall the daemon; anything unexpected while serving one client drops that client (logged),
// never the control thread.
//
// Connections: at most kMaxConnections at once; one more is accepted, told
// {"ok":false,"error":"too many connections (64): ..."} and closed. When the process is out of
// file descriptors (EMFILE/ENFILE) a reserve descriptor (/dev/null, opened at construction) is
// given up for a moment to accept the client, send it an error line and close it, so the
// listener never stays readable with nobody taking its connections (that spun the thread at
// ~100 % CPU). If even that fails, the listener is left out of poll() for kAcceptPause.
// One thread ("control") serves every connection with poll().
//
// Who runs a test: each connection's peer uid is read at accept (SO_PEERCRED) and a run request
// carries it, resolved to a user name (getpwuid_r), with the request's own "operator" text into
// the run's traceability (daemon/report/traceability.h).
#pragma once

#include <poll.h>
#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <deque>
#include <functional>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "daemon/service/control_request.h"

namespace sweepbench::daemon {

class RunController;

// kMaxRequestBytes and the other per-request limits: daemon/service/control_request.h.
// Output queued for one client before it is dropped as not reading.
inline constexpr std::size_t kMaxPendingBytes = 4 << 20;
// Clients served at once; the next one is refused with an error line.
inline constexpr std::size_t kMaxConnections = 64;
// How long the listener is left alone when a connection cannot even be accepted to be refused
// (no file descriptor at all): it stays readable, and polling it would spin.
inline constexpr std::chrono::milliseconds kAcceptPause{200};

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
  // Never throws (but std::bad_alloc): every failure is an error reply. peer_uid: the
  // connection's peer (SO_PEERCRED), nullopt when unknown.
  nlohmann::json handle(std::string_view line, bool* subscribe,
                        std::optional<uid_t> peer_uid = std::nullopt);

 private:
  struct Client {
    int fd = -1;
    std::string in;
    std::string out;
    bool subscribed = false;
    bool close_after_write = false;
    std::optional<uid_t> peer_uid;  // SO_PEERCRED at accept
  };
  void serve();
  // One poll() round; *accept_paused_until is when the listener is polled again.
  void serve_once(std::vector<Client>& clients, std::vector<pollfd>& fds,
                  std::chrono::steady_clock::time_point* accept_paused_until);
  // Reads, answers and writes for one client; true when it is to be closed.
  bool serve_client(Client& client, short revents);
  void answer_lines(Client& client);
  // Accepts pending connections; false when accepting must pause (see kAcceptPause).
  bool accept_clients(std::vector<Client>& clients);
  nlohmann::json execute(const ControlRequest& request, bool* subscribe,
                         std::optional<uid_t> peer_uid);
  nlohmann::json list_runs() const;
  nlohmann::json get_run(const std::string& run_id) const;

  std::string path_;
  RunController& controller_;
  int listen_fd_ = -1;
  int wake_fd_ = -1;     // eventfd: new events or stop
  int reserve_fd_ = -1;  // /dev/null, given up to accept-and-refuse when out of descriptors
  std::chrono::steady_clock::time_point last_accept_warning_{};
  std::atomic<bool> stopping_{false};
  std::mutex events_mutex_;
  std::deque<std::string> events_;
  std::thread thread_;
};

}  // namespace sweepbench::daemon
