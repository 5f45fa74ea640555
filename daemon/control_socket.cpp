#include "daemon/control_socket.h"

#include <fcntl.h>
#include <grp.h>
#include <poll.h>
#include <spdlog/spdlog.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>

#include "daemon/run_controller.h"

namespace sweepbench::daemon {

namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

Json error_reply(const std::string& message) {
  return {{"ok", false}, {"error", message}};
}

// Run ids are directory names under runs/: refuse anything that could leave it.
bool safe_run_id(const std::string& id) {
  if (id.empty() || id.size() > 200 || id[0] == '.') return false;
  for (char c : id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.'))
      return false;
  return true;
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
}

ControlSocket::~ControlSocket() {
  stop();
  if (listen_fd_ >= 0) ::close(listen_fd_);
  if (wake_fd_ >= 0) ::close(wake_fd_);
  ::unlink(path_.c_str());
}

void ControlSocket::start() {
  thread_ = std::thread(&ControlSocket::serve, this);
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
    events_.push_back(event.dump() + "\n");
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
      // No report and not running: the daemon died during it (daemon/run_controller.h).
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

Json ControlSocket::handle(const std::string& line, bool* subscribe) {
  Json req;
  try {
    req = Json::parse(line);
  } catch (const Json::parse_error& e) {
    return error_reply(std::string("malformed request (not JSON): ") + e.what());
  }
  if (!req.is_object() || !req.contains("cmd") || !req["cmd"].is_string())
    return error_reply("malformed request: expected an object with a string \"cmd\"");
  const std::string cmd = req["cmd"];
  try {
    if (cmd == "status") return {{"ok", true}, {"status", controller_.status()}};
    if (cmd == "run") {
      if (!req.contains("test") || !req["test"].is_object())
        return error_reply("run: \"test\" must be the test config object");
      const std::string source = req.value("source", std::string("request"));
      const std::string id = controller_.start(req["test"], source);
      if (req.value("subscribe", false)) *subscribe = true;
      return {{"ok", true},
              {"run_id", id},
              {"run_dir", (fs::path(controller_.runs_dir()) / id).string()}};
    }
    if (cmd == "abort") {
      const bool any = controller_.abort("operator abort");
      return any ? Json{{"ok", true}} : error_reply("abort: no run is active");
    }
    if (cmd == "confirm") {
      const bool any = controller_.confirm();
      return any ? Json{{"ok", true}} : error_reply("confirm: no run is waiting for confirmation");
    }
    if (cmd == "list") return {{"ok", true}, {"runs", list_runs()}};
    if (cmd == "get") {
      if (!req.contains("run_id") || !req["run_id"].is_string())
        return error_reply("get: \"run_id\" (string) is required");
      return get_run(req["run_id"]);
    }
    if (cmd == "subscribe") {
      *subscribe = true;
      return {{"ok", true}, {"subscribed", true}};
    }
  } catch (const std::exception& e) {
    return error_reply(cmd + ": " + e.what());
  }
  return error_reply("unknown cmd '" + cmd +
                     "' (run, status, abort, confirm, list, get, subscribe)");
}

void ControlSocket::serve() {
  std::vector<Client> clients;
  std::vector<pollfd> fds;
  while (!stopping_) {
    fds.clear();
    fds.push_back({listen_fd_, POLLIN, 0});
    fds.push_back({wake_fd_, POLLIN, 0});
    for (const auto& c : clients)
      fds.push_back({c.fd, static_cast<short>(POLLIN | (c.out.empty() ? 0 : POLLOUT)), 0});
    if (::poll(fds.data(), fds.size(), 500) < 0 && errno != EINTR) {
      spdlog::error("control socket: poll: {}", std::strerror(errno));
      break;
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
      const short re = fds[i + 2].revents;
      bool dead = false;
      if (re & POLLIN) {
        char buf[65536];
        const ssize_t n = ::read(c.fd, buf, sizeof buf);
        if (n <= 0) {
          if (n == 0 || (errno != EAGAIN && errno != EINTR)) dead = true;
        } else {
          c.in.append(buf, static_cast<std::size_t>(n));
          std::size_t pos;
          while ((pos = c.in.find('\n')) != std::string::npos) {
            const std::string line = c.in.substr(0, pos);
            c.in.erase(0, pos + 1);
            if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
            bool sub = false;
            const Json reply = handle(line, &sub);
            if (sub) c.subscribed = true;
            c.out += reply.dump() + "\n";
          }
          if (c.in.size() > kMaxRequestBytes) {
            c.out += error_reply("request longer than " + std::to_string(kMaxRequestBytes) +
                                 " bytes: closing the connection")
                         .dump() +
                     "\n";
            c.in.clear();
            c.close_after_write = true;
          }
        }
      } else if (re & (POLLHUP | POLLERR)) {
        dead = true;
      }
      if (!dead && !c.out.empty()) {
        const ssize_t n = ::send(c.fd, c.out.data(), c.out.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
        if (n > 0)
          c.out.erase(0, static_cast<std::size_t>(n));
        else if (n < 0 && errno != EAGAIN && errno != EINTR)
          dead = true;
      }
      if (c.out.size() > kMaxPendingBytes) {
        spdlog::warn("control socket: dropping a client that does not read");
        dead = true;
      }
      if (c.close_after_write && c.out.empty()) dead = true;
      if (dead) {
        ::close(c.fd);
        c.fd = -1;
      }
    }
    std::erase_if(clients, [](const Client& c) { return c.fd < 0; });
    if (fds[0].revents & POLLIN) {
      while (true) {
        const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC | SOCK_NONBLOCK);
        if (fd < 0) break;
        Client c;
        c.fd = fd;
        clients.push_back(std::move(c));
      }
    }
  }
  for (auto& c : clients) ::close(c.fd);
}

}  // namespace sweepbench::daemon
