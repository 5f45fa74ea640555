#include "drivers/gpio_lines.h"

#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <nlohmann/json.hpp>
#include <system_error>

namespace sweepbench::drivers {
namespace {

std::string errno_text(int e) { return std::strerror(e); }

void apply_gpio_thread_spec() {
  const std::string warning = apply_thread_spec(ThreadId::gpio_events);
  if (!warning.empty()) std::fprintf(stderr, "sweepbench: %s\n", warning.c_str());
}

}  // namespace

const char* to_string(GpioLine line) {
  switch (line) {
    case GpioLine::estop: return "estop";
    case GpioLine::imu_strobe: return "imu_strobe";
  }
  return "?";
}

GpioLines::GpioLines(GpioConfig config)
    : config_(std::move(config)),
      counters_({"estop_edges", "strobe_edges", "strobe_dropped", "bad_events"}),
      strobe_ring_(config_.strobe_ring_capacity) {}

void GpioLines::deliver(const GpioEdge& edge) {
  if (edge.line == GpioLine::estop) {
    counters_.add(estop_edges);
    if (estop_callback_) estop_callback_(edge);
    return;
  }
  counters_.add(strobe_edges);
  if (!strobe_ring_.try_push(edge)) counters_.add(strobe_dropped);
}

// ---- SimGpio ---------------------------------------------------------------------------------

SimGpio::SimGpio(GpioConfig config) : GpioLines(std::move(config)) {}

SimGpio::~SimGpio() {
  deactivate();
  if (fd_ >= 0) close(fd_);
  if (wake_fd_ >= 0) close(wake_fd_);
}

DeviceStatus SimGpio::configure() {
  if (lifecycle_.load() == LifecycleState::active)
    return DeviceStatus::failure("gpio: configure() while active");
  const std::string& path = config_.sim_socket_path;
  auto fail = [&](std::string m) {
    lifecycle_ = LifecycleState::error;
    if (fd_ >= 0) close(fd_);
    fd_ = -1;
    return DeviceStatus::failure("gpio: sim socket " + path + ": " + std::move(m));
  };
  if (fd_ >= 0) close(fd_);
  fd_ = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.size() >= sizeof addr.sun_path) return fail("path too long");
  std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
  if (fd_ < 0 || connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0)
    return fail("cannot connect: " + errno_text(errno));
  // The hello says which lines exist; read it here so a wrong peer fails configure().
  std::string got;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(2000);
  while (got.find('\n') == std::string::npos) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    pollfd p{fd_, POLLIN, 0};
    if (left.count() <= 0 || poll(&p, 1, static_cast<int>(left.count())) <= 0)
      return fail("no hello within 2 s");
    char buf[4096];
    const ssize_t r = read(fd_, buf, sizeof buf);
    if (r <= 0) return fail("closed before the hello");
    got.append(buf, static_cast<std::size_t>(r));
  }
  const std::size_t eol = got.find('\n');
  try {
    const auto hello = nlohmann::json::parse(got.substr(0, eol));
    if (hello.at("class") != "hello") return fail("first message is not a hello: " + hello.dump());
    if (hello.value("clock", "") != "monotonic")
      return fail("hello clock is not monotonic: " + hello.dump());
    for (const char* needed : {"estop", "imu_strobe", "table_enable"}) {
      bool found = false;
      for (const auto& l : hello.at("lines")) found = found || l.at("name") == needed;
      if (!found) return fail(std::string("hello has no line '") + needed + "'");
    }
  } catch (const std::exception& e) {
    return fail(std::string("bad hello: ") + e.what());
  }
  pending_ = got.substr(eol + 1);
  if (wake_fd_ < 0) wake_fd_ = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  lifecycle_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

DeviceStatus GpioLines::activate() {
  if (lifecycle_.load() != LifecycleState::inactive)
    return DeviceStatus::failure(std::string("gpio: activate() in state ") +
                                 to_string(lifecycle_.load()));
  stopping_ = false;
  thread_ = std::thread([this] { run(); });
  lifecycle_ = LifecycleState::active;
  return DeviceStatus::success();
}

DeviceStatus SimGpio::deactivate() {
  if (lifecycle_.load() != LifecycleState::active) return DeviceStatus::success();
  const DeviceStatus off = set_table_enable(false);  // the safe state, while the reader runs
  stopping_ = true;
  const std::uint64_t one = 1;
  if (write(wake_fd_, &one, sizeof one) < 0) { /* the thread also wakes every 100 ms */ }
  if (thread_.joinable()) thread_.join();
  lifecycle_ = LifecycleState::inactive;
  if (!off.ok) return DeviceStatus::failure("gpio: deactivated, but " + off.message);
  return DeviceStatus::success();
}

void SimGpio::handle_line(const std::string& line) {
  if (line.empty()) return;
  nlohmann::json msg;
  try {
    msg = nlohmann::json::parse(line);
    const std::string cls = msg.at("class");
    if (cls == "edge") {
      GpioEdge e;
      const std::string name = msg.at("line");
      const std::string edge = msg.at("edge");
      if (name == "estop") e.line = GpioLine::estop;
      else if (name == "imu_strobe") e.line = GpioLine::imu_strobe;
      else throw std::runtime_error("unknown line");
      e.edge = edge == "falling" ? GpioEdgeType::falling : GpioEdgeType::rising;
      // The sim's e-stop is active low; its strobe pulses rise at the sample instant.
      e.asserting = e.line == GpioLine::estop ? e.edge == GpioEdgeType::falling
                                              : e.edge == GpioEdgeType::rising;
      e.t_ns = msg.at("t_ns").get<std::int64_t>();
      e.seq = msg.at("seq").get<std::uint64_t>();
      deliver(e);
      return;
    }
    if (cls == "value" || cls == "error") {
      std::lock_guard lock(reply_mutex_);
      if (cls == "value") {
        table_enable_value_ = msg.at("value").get<int>();
        last_error_reply_.clear();
      } else {
        last_error_reply_ = msg.value("message", "error");
      }
      ++replies_;
      reply_cv_.notify_all();
      return;
    }
  } catch (const std::exception&) {
  }
  counters_.add(bad_events);
}

void SimGpio::run() {
  apply_gpio_thread_spec();
  std::string buffer = std::move(pending_);
  auto drain = [&] {
    std::size_t eol;
    while ((eol = buffer.find('\n')) != std::string::npos) {
      handle_line(buffer.substr(0, eol));
      buffer.erase(0, eol + 1);
    }
  };
  drain();
  char chunk[8192];
  while (!stopping_) {
    pollfd p[2] = {{fd_, POLLIN, 0}, {wake_fd_, POLLIN, 0}};
    if (poll(p, 2, 100) <= 0) continue;
    if ((p[0].revents & (POLLIN | POLLHUP | POLLERR)) == 0) continue;
    const ssize_t r = read(fd_, chunk, sizeof chunk);
    if (r <= 0) {
      if (r < 0 && errno == EINTR) continue;
      lifecycle_ = LifecycleState::error;  // benchsim went away: no more e-stop edges
      std::lock_guard lock(reply_mutex_);
      last_error_reply_ = "socket closed by benchsim";
      reply_cv_.notify_all();
      return;
    }
    buffer.append(chunk, static_cast<std::size_t>(r));
    drain();
  }
}

DeviceStatus SimGpio::send_line(const std::string& line) {
  std::lock_guard lock(write_mutex_);
  const std::string out = line + "\n";
  std::size_t off = 0;
  while (off < out.size()) {
    const ssize_t w = send(fd_, out.data() + off, out.size() - off, MSG_NOSIGNAL);
    if (w < 0) {
      if (errno == EINTR) continue;
      return DeviceStatus::failure("gpio: sim socket " + config_.sim_socket_path +
                                   ": write failed: " + errno_text(errno));
    }
    off += static_cast<std::size_t>(w);
  }
  return DeviceStatus::success();
}

DeviceStatus SimGpio::set_table_enable(bool on) {
  if (lifecycle_.load() != LifecycleState::active)
    return DeviceStatus::failure("gpio: table_enable: the sim backend needs activate() first");
  std::uint64_t before;
  {
    std::lock_guard lock(reply_mutex_);
    before = replies_;
  }
  const DeviceStatus sent = send_line(std::string(R"({"cmd":"set","line":"table_enable","value":)") +
                                      (on ? "1" : "0") + "}");
  if (!sent.ok) return sent;
  std::unique_lock lock(reply_mutex_);
  if (!reply_cv_.wait_for(lock, std::chrono::milliseconds(config_.reply_timeout_ms),
                          [&] { return replies_ != before || lifecycle_ == LifecycleState::error; }))
    return DeviceStatus::failure("gpio: table_enable: no reply from " + config_.sim_socket_path +
                                 " within " + std::to_string(config_.reply_timeout_ms) + " ms");
  if (!last_error_reply_.empty())
    return DeviceStatus::failure("gpio: table_enable: " + last_error_reply_);
  if (table_enable_value_ != (on ? 1 : 0))
    return DeviceStatus::failure("gpio: table_enable reads back " +
                                 std::to_string(table_enable_value_.value_or(-1)) + ", not " +
                                 (on ? "1" : "0"));
  return DeviceStatus::success();
}

// ---- LibgpiodGpio ----------------------------------------------------------------------------

LibgpiodGpio::LibgpiodGpio(GpioConfig config) : GpioLines(std::move(config)) {}

LibgpiodGpio::~LibgpiodGpio() { deactivate(); }

DeviceStatus LibgpiodGpio::configure() {
  const std::string& path = config_.chip_path;
  try {
    chip_.open(path, gpiod::chip::OPEN_BY_PATH);
  } catch (const std::system_error& e) {
    lifecycle_ = LifecycleState::error;
    return DeviceStatus::failure("gpio: cannot open " + path + ": " + errno_text(e.code().value()));
  } catch (const std::exception& e) {
    lifecycle_ = LifecycleState::error;
    return DeviceStatus::failure("gpio: cannot open " + path + ": " + e.what());
  }
  auto request = [&](int offset, const char* what, int type, gpiod::line& out) -> std::string {
    if (offset < 0) return "";
    try {
      out = chip_.get_line(static_cast<unsigned>(offset));
      gpiod::line_request req;
      req.consumer = std::string("sweepbench-") + what;
      req.request_type = type;
      out.request(req, 0);
      return "";
    } catch (const std::exception& e) {
      return "gpio: " + path + ": cannot request line " + std::to_string(offset) + " (" + what +
             "): " + e.what();
    }
  };
  for (const std::string& err :
       {request(config_.estop_offset, "estop", gpiod::line_request::EVENT_BOTH_EDGES, estop_line_),
        request(config_.imu_strobe_offset, "imu_strobe", gpiod::line_request::EVENT_BOTH_EDGES,
                strobe_line_),
        request(config_.table_enable_offset, "table_enable",
                gpiod::line_request::DIRECTION_OUTPUT, enable_line_)}) {
    if (!err.empty()) {
      lifecycle_ = LifecycleState::error;
      return DeviceStatus::failure(err);
    }
  }
  lifecycle_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

DeviceStatus LibgpiodGpio::deactivate() {
  if (lifecycle_.load() != LifecycleState::active) return DeviceStatus::success();
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
  lifecycle_ = LifecycleState::inactive;
  return set_table_enable(false);
}

DeviceStatus LibgpiodGpio::set_table_enable(bool on) {
  if (!enable_line_) return DeviceStatus::failure("gpio: table_enable is not wired (no offset)");
  try {
    enable_line_.set_value(on ? 1 : 0);
  } catch (const std::exception& e) {
    return DeviceStatus::failure("gpio: " + config_.chip_path + ": table_enable line " +
                                 std::to_string(config_.table_enable_offset) + ": " + e.what());
  }
  return DeviceStatus::success();
}

void LibgpiodGpio::run() {
  apply_gpio_thread_spec();
  gpiod::line_bulk lines;
  if (estop_line_) lines.append(estop_line_);
  if (strobe_line_) lines.append(strobe_line_);
  if (lines.empty()) return;
  std::uint64_t seq[2] = {0, 0};
  while (!stopping_) {
    try {
      // The timeout only bounds how late deactivate() is seen; events wake it at once.
      gpiod::line_bulk ready = lines.event_wait(std::chrono::milliseconds(100));
      if (!ready) continue;
      for (auto& line : ready) {
        for (const gpiod::line_event& ev : line.event_read_multiple()) {
          GpioEdge e;
          e.line = line == estop_line_ ? GpioLine::estop : GpioLine::imu_strobe;
          e.edge = ev.event_type == gpiod::line_event::FALLING_EDGE ? GpioEdgeType::falling
                                                                    : GpioEdgeType::rising;
          e.asserting = e.line == GpioLine::estop
                            ? (e.edge == GpioEdgeType::falling) == config_.estop_active_low
                            : e.edge == GpioEdgeType::rising;
          e.t_ns = ev.timestamp.count();
          e.seq = ++seq[e.line == GpioLine::estop ? 0 : 1];
          deliver(e);
        }
      }
    } catch (const std::exception& e) {
      std::fprintf(stderr, "sweepbench: gpio: %s: event read failed: %s\n",
                   config_.chip_path.c_str(), e.what());
      counters_.add(bad_events);
      lifecycle_ = LifecycleState::error;
      return;
    }
  }
}

}  // namespace sweepbench::drivers
