#include "daemon/service/control_socket.h"

#include <fcntl.h>
#include <grp.h>
#include <poll.h>
#include <spdlog/spdlog.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <thread>

#include "daemon/run/run_controller.h"
#include "drivers/threads.h"

namespace sweepbench::daemon {

namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

// One error line to a connection that is not going to be served, then close it. The socket is
// fresh, so the line fits its send buffer; if it does not, the client only misses the reason.
void refuse_connection(int fd, const std::string& message) {
  const std::string line = serialize_reply(error_reply(message));
  (void)!::send(fd, line.data(), line.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
  ::close(fd);
}

const char* command_name(ControlCommand command) {
  switch (command) {
    case ControlCommand::run:
      return "run";
    case ControlCommand::status:
      return "status";
    case ControlCommand::abort:
      return "abort";
    case ControlCommand::confirm:
      return "confirm";
    case ControlCommand::list:
      return "list";
    case ControlCommand::get:
      return "get";
    case ControlCommand::subscribe:
      return "subscribe";
    case ControlCommand::reset:
      return "reset";
  }
  return "?";
}

}  // namespace

ControlSocket::ControlSocket(std::string path, const std::string& group_name,
                             RunController& controller)
    : path_(std::move(path)), controller_(controller) {
  sockaddr_un addr{};
  if (path_.size() >= sizeof(addr.sun_path))
    throw std::runtime_error("control socket " + path_ + ": path too long");
  std::error_code ec;
  fs::create_directories(fs::path(path_).parent_path(), ec);
  struct stat st {};
  if (lstat(path_.c_str(), &st) == 0) {
    if (!S_ISSOCK(st.st_mode))
      throw std::runtime_error("control socket " + path_ + ": exists and is not a socket");
    ::unlink(path_.c_str());  // stale from a previous daemon
  }
  listen_fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  if (listen_fd_ < 0)
    throw std::runtime_error("control socket: socket(): " + std::string(std::strerror(errno)));
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path_.c_str(), sizeof(addr.sun_path) - 1);
  // Bind with a restrictive umask so the socket never exists with wider permissions.
  const mode_t old_umask = ::umask(0117);
  const int rc = ::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
  ::umask(old_umask);
  if (rc != 0 || ::listen(listen_fd_, 16) != 0) {
    const std::string e = std::strerror(errno);
    ::close(listen_fd_);
    throw std::runtime_error("control socket " + path_ + ": " + e);
  }
  ::chmod(path_.c_str(), 0660);
  if (!group_name.empty()) {
    const struct group* g = ::getgrnam(group_name.c_str());
    if (g == nullptr)
      throw std::runtime_error("control socket " + path_ + ": no group '" + group_name + "'");
    if (::chown(path_.c_str(), static_cast<uid_t>(-1), g->gr_gid) != 0)
      throw std::runtime_error("control socket " + path_ + ": chown to group '" + group_name +
                               "': " + std::strerror(errno));
  }
  wake_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  reserve_fd_ = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
}

ControlSocket::~ControlSocket() {
  stop();
  if (listen_fd_ >= 0) ::close(listen_fd_);
  if (wake_fd_ >= 0) ::close(wake_fd_);
  if (reserve_fd_ >= 0) ::close(reserve_fd_);
  ::unlink(path_.c_str());
}

void ControlSocket::start() {
  thread_ = std::thread([this] {
    // Normal scheduling: this only names the thread, so there is no warning to report.
    (void)drivers::apply_thread_spec(drivers::ThreadId::control);
    serve();
  });
}

void ControlSocket::stop() {
  stopping_ = true;
  const std::uint64_t one = 1;
  if (wake_fd_ >= 0) (void)!::write(wake_fd_, &one, sizeof one);
  if (thread_.joinable()) thread_.join();
}

void ControlSocket::publish(const Json& event) {
  {
    std::lock_guard lock(events_mutex_);
    events_.push_back(serialize_reply(event));
  }
  const std::uint64_t one = 1;
  (void)!::write(wake_fd_, &one, sizeof one);
}

Json ControlSocket::list_runs() const {
  Json runs = Json::array();
  std::error_code ec;
  const Json status = controller_.status();
  const std::string active_id =
      status.value("active", false) ? status.value("run_id", std::string()) : "";
  std::vector<fs::path> dirs;
  for (const auto& e : fs::directory_iterator(controller_.runs_dir(), ec))
    if (e.is_directory()) dirs.push_back(e.path());
  std::sort(dirs.begin(), dirs.end());
  for (const auto& d : dirs) {
    const std::string id = d.filename().string();
    Json r = {{"run_id", id}};
    std::ifstream in(d / "report.json");
    if (id == active_id) {
      r["state"] = status["state"];
      r["verdict"] = nullptr;
    } else if (in) {
      try {
        const Json rep = Json::parse(in);
        r["state"] = rep.value("state", "unknown");
        r["verdict"] = rep.value("verdict", "error");
        r["reason"] = rep.value("reason", "");
        if (rep.contains("unit") && rep["unit"].is_object())
          r["serial_number"] = rep["unit"].value("serial_number", "");
      } catch (const std::exception&) {
        r["state"] = "unreadable";
        r["verdict"] = nullptr;
      }
    } else {
      // No report and not running: the daemon died during it (daemon/run/run_controller.h).
      r["state"] = "interrupted";
      r["verdict"] = nullptr;
    }
    runs.push_back(r);
  }
  return runs;
}

Json ControlSocket::get_run(const std::string& run_id) const {
  if (!safe_run_id(run_id)) return error_reply("get: bad run_id '" + run_id + "'");
  const fs::path dir = fs::path(controller_.runs_dir()) / run_id;
  if (!fs::is_directory(dir)) return error_reply("get: no run '" + run_id + "'");
  std::ifstream in(dir / "report.json");
  if (!in)
    return {{"ok", true},
            {"run_id", run_id},
            {"run_dir", dir.string()},
            {"report", nullptr},
            {"state", "interrupted"}};
  try {
    return {
        {"ok", true}, {"run_id", run_id}, {"run_dir", dir.string()}, {"report", Json::parse(in)}};
  } catch (const std::exception& e) {
    return error_reply("get: " + (dir / "report.json").string() + ": " + e.what());
  }
}

Json ControlSocket::handle(std::string_view line, bool* subscribe, std::optional<uid_t> peer_uid) {
  try {
    ParsedControlRequest parsed = parse_control_request(line);
    if (!parsed.request) return std::move(parsed.error);
    return execute(*parsed.request, subscribe, peer_uid);
  } catch (const std::exception& e) {
    return error_reply(std::string("request: ") + e.what());
  } catch (...) {
    return error_reply("request: unexpected error");
  }
}

Json ControlSocket::execute(const ControlRequest& req, bool* subscribe,
                            std::optional<uid_t> peer_uid) {
  try {
    switch (req.command) {
      case ControlCommand::status:
        return {{"ok", true}, {"status", controller_.status()}};
      case ControlCommand::run: {
        RunRequestInfo info;
        if (peer_uid) {
          info.operator_identity.uid = static_cast<std::uint32_t>(*peer_uid);
          info.operator_identity.user = user_name(static_cast<std::uint32_t>(*peer_uid));
        }
        info.operator_identity.stated = req.operator_name;
        info.expired_calibration_override = req.expired_calibration_override;
        // Up front, before the run exists: a table waiting for the operator (fault, e-stop).
        if (const std::string why = controller_.table_refusal(); !why.empty())
          return error_reply("run: " + why);
        const std::string id = controller_.start(req.test, req.source, info);
        if (req.subscribe) *subscribe = true;
        return {{"ok", true},
                {"run_id", id},
                {"run_dir", (fs::path(controller_.runs_dir()) / id).string()}};
      }
      case ControlCommand::abort:
        return controller_.abort("operator abort") ? Json{{"ok", true}}
                                                   : error_reply("abort: no run is active");
      case ControlCommand::confirm:
        return controller_.confirm() ? Json{{"ok", true}}
                                     : error_reply("confirm: no run is waiting for confirmation");
      case ControlCommand::list:
        return {{"ok", true}, {"runs", list_runs()}};
      case ControlCommand::get:
        return get_run(req.run_id);
      case ControlCommand::subscribe:
        *subscribe = true;
        return {{"ok", true}, {"subscribed", true}};
      case ControlCommand::reset: {
        std::string who = "a client";
        if (peer_uid) {
          const auto name = user_name(static_cast<std::uint32_t>(*peer_uid));
          who = "uid " + std::to_string(*peer_uid) + (name ? " (" + *name + ")" : "");
        }
        Json reply = controller_.reset_table(who);
        reply["ok"] = true;
        return reply;
      }
    }
  } catch (const std::exception& e) {
    return error_reply(std::string(command_name(req.command)) + ": " + e.what());
  }
  return error_reply("request: unknown command");
}

void ControlSocket::serve() {
  std::vector<Client> clients;
  std::vector<pollfd> fds;
  std::chrono::steady_clock::time_point accept_paused_until{};
  while (!stopping_) {
    try {
      serve_once(clients, fds, &accept_paused_until);
    } catch (const std::exception& e) {
      // Only a failure outside any one client gets here (e.g. std::bad_alloc building the poll
      // set): log it and go on, after a pause so that a persistent failure does not spin.
      spdlog::error("control socket: {}", escape_bytes(e.what()));
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    } catch (...) {
      spdlog::error("control socket: unexpected error");
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  for (auto& c : clients) ::close(c.fd);
}

void ControlSocket::serve_once(std::vector<Client>& clients, std::vector<pollfd>& fds,
                               std::chrono::steady_clock::time_point* accept_paused_until) {
  const auto now = std::chrono::steady_clock::now();
  const bool accepting = now >= *accept_paused_until;
  int timeout_ms = 500;
  if (!accepting)
    timeout_ms = static_cast<int>(
        std::chrono::ceil<std::chrono::milliseconds>(*accept_paused_until - now).count());
  fds.clear();
  // A negative fd is ignored by poll(): the listener while accepting is paused.
  fds.push_back({accepting ? listen_fd_ : -1, POLLIN, 0});
  fds.push_back({wake_fd_, POLLIN, 0});
  for (const auto& c : clients)
    fds.push_back({c.fd, static_cast<short>(POLLIN | (c.out.empty() ? 0 : POLLOUT)), 0});
  if (::poll(fds.data(), fds.size(), timeout_ms) < 0) {
    if (errno == EINTR) return;
    throw std::runtime_error(std::string("poll: ") + std::strerror(errno));
  }
  if (fds[1].revents & POLLIN) {
    std::uint64_t n;
    (void)!::read(wake_fd_, &n, sizeof n);
    std::deque<std::string> events;
    {
      std::lock_guard lock(events_mutex_);
      events.swap(events_);
    }
    for (auto& c : clients)
      if (c.subscribed)
        for (const auto& e : events) c.out += e;
  }
  for (std::size_t i = 0; i < clients.size(); ++i) {
    Client& c = clients[i];
    bool dead = true;
    try {
      dead = serve_client(c, fds[i + 2].revents);
    } catch (const std::exception& e) {
      spdlog::error("control socket: dropping a client: {}", escape_bytes(e.what()));
    } catch (...) {
      spdlog::error("control socket: dropping a client: unexpected error");
    }
    if (dead) {
      ::close(c.fd);
      c.fd = -1;
    }
  }
  std::erase_if(clients, [](const Client& c) { return c.fd < 0; });
  if (accepting && (fds[0].revents & POLLIN) && !accept_clients(clients))
    *accept_paused_until = std::chrono::steady_clock::now() + kAcceptPause;
}

bool ControlSocket::serve_client(Client& c, short revents) {
  if (revents & POLLIN) {
    char buf[65536];
    const ssize_t n = ::read(c.fd, buf, sizeof buf);
    if (n == 0) return true;
    if (n < 0) {
      if (errno != EAGAIN && errno != EINTR) return true;
    } else {
      c.in.append(buf, static_cast<std::size_t>(n));
      answer_lines(c);
    }
  } else if (revents & (POLLHUP | POLLERR | POLLNVAL)) {
    return true;
  }
  if (!c.out.empty()) {
    const ssize_t n = ::send(c.fd, c.out.data(), c.out.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n > 0)
      c.out.erase(0, static_cast<std::size_t>(n));
    else if (n < 0 && errno != EAGAIN && errno != EINTR)
      return true;
  }
  if (c.out.size() > kMaxPendingBytes) {
    spdlog::warn("control socket: dropping a client that does not read");
    return true;
  }
  return c.close_after_write && c.out.empty();
}

void ControlSocket::answer_lines(Client& c) {
  // Walk the buffer by offset and erase once: erasing per line would move the rest of a
  // megabyte buffer for each of thousands of short lines.
  std::size_t start = 0;
  std::size_t pos;
  bool too_long = false;
  while (!c.close_after_write && c.out.size() <= kMaxPendingBytes &&
         (pos = c.in.find('\n', start)) != std::string::npos) {
    if (pos - start > kMaxRequestBytes) {  // answered below, as if its '\n' had not come
      too_long = true;
      break;
    }
    const std::string_view line(c.in.data() + start, pos - start);
    start = pos + 1;
    if (line.find_first_not_of(" \t\r") == std::string_view::npos) continue;
    bool sub = false;
    c.out += serialize_reply(handle(line, &sub, c.peer_uid));
    if (sub) c.subscribed = true;
  }
  c.in.erase(0, start);
  if (!c.close_after_write && (too_long || c.in.size() > kMaxRequestBytes)) {
    c.out += serialize_reply(error_reply("request longer than " + std::to_string(kMaxRequestBytes) +
                                         " bytes: closing the connection"));
    c.in.clear();
    c.close_after_write = true;
  }
  // Nothing more is read from a connection that is closing or has queued more output than it
  // may: its remaining input is dropped with it.
  if (c.close_after_write || c.out.size() > kMaxPendingBytes) c.in.clear();
}

bool ControlSocket::accept_clients(std::vector<Client>& clients) {
  // Bounded, so that a flood of connections cannot keep the other clients waiting.
  for (std::size_t round = 0; round < kMaxConnections; ++round) {
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC | SOCK_NONBLOCK);
    if (fd >= 0) {
      if (clients.size() >= kMaxConnections) {
        refuse_connection(fd, "too many connections (" + std::to_string(kMaxConnections) +
                                  "): the daemon serves at most that many at once; try again "
                                  "later");
        continue;
      }
      Client c;
      c.fd = fd;
      ucred cred{};
      socklen_t cred_len = sizeof cred;
      if (::getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cred, &cred_len) == 0 &&
          cred_len == sizeof cred)
        c.peer_uid = cred.uid;
      clients.push_back(std::move(c));
      continue;
    }
    const int err = errno;
    if (err == EAGAIN || err == EWOULDBLOCK) return true;
    if (err == EINTR || err == ECONNABORTED) continue;
    if ((err == EMFILE || err == ENFILE) && reserve_fd_ >= 0) {
      // Give up the reserve for a moment to take the connection off the queue with an answer.
      ::close(reserve_fd_);
      const int extra = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC | SOCK_NONBLOCK);
      const int extra_err = errno;
      if (extra >= 0)
        refuse_connection(extra, std::string("out of file descriptors (") + std::strerror(err) +
                                     "): the daemon cannot serve this connection; try again "
                                     "later");
      reserve_fd_ = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
      if (extra >= 0) continue;
      // accept() fails with EMFILE before it looks at the queue: with a descriptor to spare
      // it tells whether anyone is actually waiting.
      if (extra_err == EAGAIN || extra_err == EWOULDBLOCK) return true;
    }
    const auto now = std::chrono::steady_clock::now();
    if (now - last_accept_warning_ > std::chrono::seconds(10)) {
      spdlog::warn("control socket: accept: {}{}: pausing new connections", std::strerror(err),
                   reserve_fd_ < 0 ? " (no reserve descriptor)" : "");
      last_accept_warning_ = now;
    }
    // Try to get the reserve back for next time.
    if (reserve_fd_ < 0) reserve_fd_ = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
    return false;
  }
  return true;
}

}  // namespace sweepbench::daemon
