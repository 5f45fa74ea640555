#include "sim/sim_gpio.h"

#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "drivers/threads.h"

namespace sweepbench::sim {
namespace {
constexpr std::size_t kMaxPendingBytes = 1 << 20;
}

SimGpio::SimGpio(BenchWorld& world, GpioSpec spec, std::string socket_path)
    : world_(world), spec_(spec), path_(std::move(socket_path)) {
  sockaddr_un addr{};
  if (path_.size() >= sizeof addr.sun_path)
    throw std::runtime_error("gpio: socket path too long: " + path_);
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path_.c_str(), sizeof addr.sun_path - 1);
  unlink(path_.c_str());
  listen_fd_ = socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (listen_fd_ < 0 || bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
      listen(listen_fd_, 8) != 0)
    throw std::runtime_error("gpio: cannot listen on " + path_ + ": " + std::strerror(errno));
}

SimGpio::~SimGpio() {
  stop();
  if (listen_fd_ >= 0) close(listen_fd_);
  unlink(path_.c_str());
}

void SimGpio::start() {
  thread_ = std::thread([this] {
    (void)drivers::apply_thread_spec(drivers::ThreadId::sim_gpio);
    run();
  });
}

void SimGpio::stop() {
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
}

void SimGpio::publish_edge(const char* line, const char* edge, std::int64_t t_ns,
                           std::uint64_t seq) {
  char buf[160];
  std::snprintf(buf, sizeof buf,
                "{\"class\":\"edge\",\"line\":\"%s\",\"edge\":\"%s\",\"t_ns\":%lld,\"seq\":%llu}\n",
                line, edge, static_cast<long long>(t_ns), static_cast<unsigned long long>(seq));
  std::lock_guard<std::mutex> lock(mutex_);
  queued_ += buf;
}

void SimGpio::press_estop(std::int64_t t_ns) {
  world_.press_estop();
  publish_edge("estop", "falling", t_ns, ++estop_seq_);
}

std::string SimGpio::handle_request(const std::string& line) {
  nlohmann::json reply;
  try {
    const nlohmann::json req = nlohmann::json::parse(line);
    const std::string cmd = req.at("cmd").get<std::string>();
    const std::string name = req.at("line").get<std::string>();
    if (cmd == "press" && name == "estop") {
      press_estop(drivers::monotonic_ns());
      return {};
    }
    if (name != "table_enable") throw std::invalid_argument("no output line '" + name + "'");
    if (cmd == "set") {
      const int v = req.at("value").get<int>();
      if (v != 0 && v != 1) throw std::invalid_argument("value must be 0 or 1");
      table_enable_ = v;
    } else if (cmd != "get") {
      throw std::invalid_argument("unknown cmd '" + cmd + "' (press, set, get)");
    }
    reply = {{"class", "value"}, {"line", name}, {"value", table_enable_.load()}};
  } catch (const std::exception& e) {
    reply = {{"class", "error"}, {"message", e.what()}};
  }
  return reply.dump() + "\n";
}

void SimGpio::run() {
  const std::string hello =
      R"({"class":"hello","clock":"monotonic","lines":[{"name":"estop","direction":"input"},)"
      R"({"name":"imu_strobe","direction":"input"},{"name":"table_enable","direction":"output"}]})"
      "\n";
  std::vector<Client> clients;
  bool estop_done = false;
  SteadyTicker ticker(2'000'000);
  while (!stopping_) {
    ticker.wait();
    const double t_s = world_.now_s();
    if (!estop_done && t_s >= spec_.estop_at_s) {
      estop_done = true;
      press_estop(world_.monotonic_ns(spec_.estop_at_s));
    }
    for (;;) {
      const int fd = accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) break;
      clients.push_back(Client{fd, {}, hello});
    }
    std::string events;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      events.swap(queued_);
    }
    for (auto it = clients.begin(); it != clients.end();) {
      bool drop = false;
      char buf[1024];
      for (;;) {
        const ssize_t r = recv(it->fd, buf, sizeof buf, 0);
        if (r > 0) {
          it->in.append(buf, static_cast<std::size_t>(r));
          continue;
        }
        if (r == 0 || (errno != EAGAIN && errno != EWOULDBLOCK)) drop = true;
        break;
      }
      for (std::size_t nl; (nl = it->in.find('\n')) != std::string::npos;) {
        it->out += handle_request(it->in.substr(0, nl));
        it->in.erase(0, nl + 1);
      }
      it->out += events;
      if (!it->out.empty() && !drop) {
        const ssize_t w = ::send(it->fd, it->out.data(), it->out.size(), MSG_NOSIGNAL);
        if (w > 0) it->out.erase(0, static_cast<std::size_t>(w));
        else if (errno != EAGAIN && errno != EWOULDBLOCK) drop = true;
      }
      if (drop || it->out.size() > kMaxPendingBytes || it->in.size() > kMaxPendingBytes) {
        close(it->fd);
        it = clients.erase(it);
      } else {
        ++it;
      }
    }
  }
  for (Client& c : clients) close(c.fd);
}

}  // namespace sweepbench::sim
