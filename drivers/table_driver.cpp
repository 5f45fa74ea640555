#include "drivers/table_driver.h"

#include <modbus/modbus.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include "drivers/monotonic_clock.h"

namespace sweepbench::drivers {
namespace {

namespace tp = table_points;

std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

// Every point the driver reads, in the order of the snapshot.
constexpr std::string_view kInputPoints[] = {
    tp::state,     tp::fault_code,    tp::heartbeat,    tp::current_freq_hz, tp::elapsed_s,
    tp::angle_deg, tp::max_angle_deg, tp::max_rate_dps, tp::max_accel_dps2,  tp::f_max_hz};

}  // namespace

static_assert(static_cast<std::size_t>(TableIoEvent::Kind::reconnect) + 1 == TableIoEvent::kKinds,
              "kKinds counts every Kind (io_event_counts_ is indexed by it)");

const char* to_string(TableIoEvent::Kind kind) noexcept {
  switch (kind) {
    case TableIoEvent::Kind::exception:
      return "exception";
    case TableIoEvent::Kind::timeout:
      return "timeout";
    case TableIoEvent::Kind::bad_data:
      return "bad_data";
    case TableIoEvent::Kind::disconnect:
      return "disconnect";
    case TableIoEvent::Kind::error:
      return "error";
    case TableIoEvent::Kind::connect_failed:
      return "connect_failed";
    case TableIoEvent::Kind::reconnect:
      return "reconnect";
  }
  return "unknown";
}

// Holds io_mutex_; the IO events raised meanwhile are handed to the callback only after the
// mutex is released, on this same thread, so the callback may call back into the driver.
class TableDriver::IoLock {
 public:
  explicit IoLock(TableDriver& driver) : driver_(driver), lock_(driver.io_mutex_) {
    driver_.io_events_ = &events_;
  }
  ~IoLock() {
    driver_.io_events_ = nullptr;
    lock_.unlock();
    if (events_.empty() || !driver_.io_event_callback_) return;
    for (const TableIoEvent& e : events_) {
      // A throwing logger must not take the table's safety paths (stop, e-stop) down with it.
      try {
        driver_.io_event_callback_(e);
      } catch (...) {
      }
    }
  }
  IoLock(const IoLock&) = delete;
  IoLock& operator=(const IoLock&) = delete;

 private:
  TableDriver& driver_;
  std::unique_lock<std::mutex> lock_;
  std::vector<TableIoEvent> events_;
};

// ---- errors ----------------------------------------------------------------------------------

std::string TableDriver::modbus_error_text(int e) {
  switch (e) {
    case EMBXILFUN: return "modbus exception 1 (illegal function: the table does not support it)";
    case EMBXILADD: return "modbus exception 2 (illegal data address: not in the table's map)";
    case EMBXILVAL: return "modbus exception 3 (illegal data value)";
    case EMBXSFAIL: return "modbus exception 4 (slave device failure)";
    case EMBXACK: return "modbus exception 5 (acknowledge: the table is still processing)";
    case EMBXSBUSY: return "modbus exception 6 (slave device busy)";
    case EMBXNACK: return "modbus exception 7 (negative acknowledge)";
    case EMBXMEMPAR: return "modbus exception 8 (memory parity error)";
    case EMBXGPATH: return "modbus exception 10 (gateway path unavailable)";
    case EMBXGTAR: return "modbus exception 11 (gateway target failed to respond)";
    case EMBBADCRC: return "bad CRC in the reply";
    case EMBBADDATA: return "invalid data in the reply";
    case EMBBADEXC: return "invalid exception code in the reply";
    case EMBMDATA: return "too many data";
    case EMBBADSLAVE: return "reply from the wrong unit id";
    case ETIMEDOUT: return "no reply within the response timeout";
    case ECONNRESET: return "connection closed by the table";
    case ECONNREFUSED: return "connection refused";
    case EPIPE: return "connection broken";
    default: return std::string(modbus_strerror(e));
  }
}

IoStatus TableDriver::modbus_error_status(int e) {
  switch (e) {
    case ETIMEDOUT: return IoStatus::timeout;
    case EMBBADCRC:
    case EMBBADDATA:
    case EMBBADEXC:
    case EMBMDATA:
    case EMBBADSLAVE: return IoStatus::bad_data;
    case ECONNRESET:
    case ECONNREFUSED:
    case EPIPE:
    case EBADF:
    case ENOTCONN:
    case EIO:
    case ENOENT:
    case EHOSTUNREACH:
    case ENETUNREACH: return IoStatus::disconnected;
    default: return IoStatus::error;
  }
}

// ---- lifecycle -------------------------------------------------------------------------------

TableDriver::TableDriver(TableDriverConfig config)
    : config_(std::move(config)),
      counters_({"requests", "errors", "timeouts", "reconnects", "heartbeat_stalls", "stops_sent",
                 "estops_sent", "keepalives_sent"}) {}

TableDriver::~TableDriver() {
  if (lifecycle_.load() == LifecycleState::active) {
    deactivate();
  } else {
    IoLock lock(*this);
    if (ctx_ != nullptr) {
      std::string error;
      command_locked(TableCommand::stop, error);  // best effort: the last exit path
    }
  }
  std::lock_guard lock(io_mutex_);  // no events from here: nothing is requested
  disconnect_locked();
  if (ctx_ != nullptr) modbus_free(ctx_);
  ctx_ = nullptr;
}

std::string TableDriver::endpoint() const {
  const std::string map_name = map_ ? map_->name() : std::string("?");
  if (config_.transport == TableDriverConfig::Transport::tcp)
    return "table '" + map_name + "' @ tcp " + config_.host + ":" + std::to_string(config_.port);
  return "table '" + map_name + "' @ rtu " + config_.serial_device;
}

std::vector<std::pair<std::string, std::uint64_t>> TableDriver::counters() const {
  return counters_.snapshot();
}

int TableDriver::keepalive_period_ms() const {
  if (!keepalive_supported_.load() || config_.keepalive_timeout_ms <= 0) return 0;
  // A quarter of the timeout leaves three lost or late writes before the table trips.
  return std::clamp(config_.keepalive_timeout_ms / 4, 1, std::max(1, config_.poll_period_ms));
}

DeviceStatus TableDriver::configure() {
  if (lifecycle_.load() == LifecycleState::active)
    return DeviceStatus::failure("table: configure() while active");
  const int keepalive_ms = config_.keepalive_timeout_ms;
  if (keepalive_ms < 0 || keepalive_ms > 65535) {
    lifecycle_ = LifecycleState::error;
    return DeviceStatus::failure("table: keepalive_timeout_ms " + std::to_string(keepalive_ms) +
                                 ": must be 0 (off) or 1..65535 ms (the u16 register)");
  }
  if (keepalive_ms > 0 && keepalive_ms <= config_.response_timeout_ms) {
    lifecycle_ = LifecycleState::error;
    return DeviceStatus::failure("table: keepalive_timeout_ms " + std::to_string(keepalive_ms) +
                                 " must exceed response_timeout_ms " +
                                 std::to_string(config_.response_timeout_ms) +
                                 " (one unanswered request would stop the table)");
  }
  try {
    map_ = config_.register_map_file.empty() ? RegisterMap::generic()
                                             : RegisterMap::load(config_.register_map_file);
    require_vibration_table_points(*map_);
    keepalive_supported_ = has_keepalive_points(*map_);
  } catch (const std::exception& e) {
    lifecycle_ = LifecycleState::error;
    return DeviceStatus::failure(std::string("table: ") + e.what());
  }
  int first = 65535, end = 0;
  for (auto point : kInputPoints) {
    const RegisterPoint& p = map_->at(point);
    first = std::min<int>(first, p.address);
    end = std::max<int>(end, p.address + static_cast<int>(p.words()));
  }
  input_first_ = static_cast<std::uint16_t>(first);
  input_count_ = static_cast<std::uint16_t>(end - first);

  std::string error;
  {
    IoLock lock(*this);
    disconnect_locked();
    if (ctx_ != nullptr) modbus_free(ctx_);
    ctx_ = nullptr;
    if (!connect_locked(config_.connect_attempts, error, "configure")) {
      lifecycle_ = LifecycleState::error;
      return DeviceStatus::failure(error);
    }
  }
  TableSnapshot s;
  if (read_status(s) != IoStatus::ok) {
    lifecycle_ = LifecycleState::error;
    return DeviceStatus::failure(s.last_error);
  }
  lifecycle_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

DeviceStatus TableDriver::activate() {
  if (lifecycle_.load() != LifecycleState::inactive)
    return DeviceStatus::failure(std::string("table: activate() in state ") +
                                 to_string(lifecycle_.load()) + " (configure first)");
  {
    std::lock_guard lock(wake_mutex_);
    stopping_ = false;
  }
  thread_ = std::thread([this] { poll_loop(); });
  lifecycle_ = LifecycleState::active;
  return DeviceStatus::success();
}

DeviceStatus TableDriver::deactivate() {
  if (lifecycle_.load() != LifecycleState::active) return DeviceStatus::success();
  // The table first: joining may wait for one poll request.
  const DeviceStatus stopped = stop();
  {
    std::lock_guard lock(wake_mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
  lifecycle_ = LifecycleState::inactive;
  if (!stopped.ok) return DeviceStatus::failure("table: deactivated, but " + stopped.message);
  return DeviceStatus::success();
}

// ---- transport -------------------------------------------------------------------------------

bool TableDriver::connect_locked(int attempts, std::string& error, const std::string& what) {
  if (connected_) return true;
  if (ctx_ == nullptr) {
    ctx_ = config_.transport == TableDriverConfig::Transport::tcp
               ? modbus_new_tcp(config_.host.c_str(), config_.port)
               : modbus_new_rtu(config_.serial_device.c_str(), config_.baud, config_.parity, 8,
                                config_.stop_bits);
    if (ctx_ == nullptr) {
      error = endpoint() + ": cannot create the libmodbus context: " + modbus_strerror(errno);
      return false;
    }
    const int unit = config_.unit_id >= 0 ? config_.unit_id : map_->unit_id();
    modbus_set_slave(ctx_, unit);
    const int ms = std::max(1, config_.response_timeout_ms);
    modbus_set_response_timeout(ctx_, static_cast<std::uint32_t>(ms / 1000),
                                static_cast<std::uint32_t>((ms % 1000) * 1000));
  }
  int backoff_ms = std::max(1, config_.backoff_initial_ms);
  for (int attempt = 1; attempt <= std::max(1, attempts); ++attempt) {
    if (modbus_connect(ctx_) == 0) {
      if (ever_connected_) {
        counters_.add(reconnects);
        raise_locked(TableIoEvent::Kind::reconnect, what, endpoint());
      }
      ever_connected_ = true;
      connected_ = true;
      flush_before_next_ = config_.transport == TableDriverConfig::Transport::rtu;
      return true;
    }
    const int e = errno;
    const std::string attempt_text =
        "attempt " + std::to_string(attempt) + " of " + std::to_string(std::max(1, attempts));
    error = endpoint() + ": connect failed (" + attempt_text + "): " + modbus_strerror(e);
    // The first connect's failures are configure()'s result; only a lost link's are absorbed.
    if (ever_connected_)
      raise_locked(TableIoEvent::Kind::connect_failed, what + " (" + attempt_text + ")",
                   modbus_strerror(e));
    if (attempt < attempts) {
      std::this_thread::sleep_for(std::chrono::milliseconds(backoff_ms));
      backoff_ms = std::min(backoff_ms * 2, std::max(1, config_.backoff_max_ms));
    }
  }
  return false;
}

void TableDriver::disconnect_locked() {
  if (ctx_ != nullptr && connected_) modbus_close(ctx_);
  connected_ = false;
}

IoStatus TableDriver::request_locked(const std::function<int()>& op, const std::string& what,
                                     std::string& error) {
  if (ctx_ == nullptr) {
    error = "table: " + what + ": not configured";
    return IoStatus::error;
  }
  if (!connected_ && !connect_locked(1, error, "reconnecting for " + what))
    return IoStatus::disconnected;
  if (flush_before_next_) {
    modbus_flush(ctx_);
    flush_before_next_ = false;
  }
  counters_.add(requests);
  if (op() >= 0) return IoStatus::ok;
  const int e = errno;
  const IoStatus status = modbus_error_status(e);
  error = endpoint() + ": " + what + ": " + modbus_error_text(e);
  counters_.add(errors);
  if (status == IoStatus::timeout) counters_.add(timeouts);
  TableIoEvent::Kind kind = TableIoEvent::Kind::error;
  if (e >= EMBXILFUN && e <= EMBXGTAR)
    kind = TableIoEvent::Kind::exception;
  else if (status == IoStatus::timeout)
    kind = TableIoEvent::Kind::timeout;
  else if (status == IoStatus::bad_data)
    kind = TableIoEvent::Kind::bad_data;
  else if (status == IoStatus::disconnected)
    kind = TableIoEvent::Kind::disconnect;
  raise_locked(kind, what, modbus_error_text(e));
  const bool tcp = config_.transport == TableDriverConfig::Transport::tcp;
  if (status == IoStatus::disconnected || (tcp && (status == IoStatus::timeout ||
                                                   status == IoStatus::bad_data))) {
    // A late reply would be taken for the next request's: a fresh TCP connection drops it.
    disconnect_locked();
  } else if (status == IoStatus::timeout || status == IoStatus::bad_data) {
    flush_before_next_ = true;  // RTU: discard whatever arrives late on the line
  }
  return status;
}

IoStatus TableDriver::read_inputs_locked(TableSnapshot& out) {
  std::vector<std::uint16_t> regs(input_count_, 0);
  std::string error;
  IoStatus st = IoStatus::ok;
  if (input_count_ <= MODBUS_MAX_READ_REGISTERS) {
    const std::string what = "reading input registers " + std::to_string(input_first_) + ".." +
                             std::to_string(input_first_ + input_count_ - 1) +
                             " (state..f_max_hz)";
    st = request_locked(
        [&] { return modbus_read_input_registers(ctx_, input_first_, input_count_, regs.data()); },
        what, error);
  } else {
    for (auto point : kInputPoints) {
      const RegisterPoint& p = map_->at(point);
      st = request_locked(
          [&] {
            return modbus_read_input_registers(ctx_, p.address, static_cast<int>(p.words()),
                                               regs.data() + (p.address - input_first_));
          },
          "reading input '" + p.name + "' (address " + std::to_string(p.address) + ")", error);
      if (st != IoStatus::ok) break;
    }
  }
  out.connected = connected_;
  out.io = st;
  if (st != IoStatus::ok) {
    out.last_error = error;
    return st;
  }
  auto value = [&](std::string_view point) {
    const RegisterPoint& p = map_->at(point);
    return decode(p, regs.data() + (p.address - input_first_));
  };
  out.state_raw = static_cast<std::uint16_t>(value(tp::state));
  out.state = table_state_from_register(out.state_raw);
  out.fault_code = static_cast<std::uint16_t>(value(tp::fault_code));
  out.heartbeat = static_cast<std::uint16_t>(value(tp::heartbeat));
  out.current_freq_hz = value(tp::current_freq_hz);
  out.elapsed_s = value(tp::elapsed_s);
  out.angle_deg = value(tp::angle_deg);
  out.table_limits = {value(tp::max_angle_deg), value(tp::max_rate_dps),
                      value(tp::max_accel_dps2), value(tp::f_max_hz)};
  out.read_ns = monotonic_ns();
  return IoStatus::ok;
}

IoStatus TableDriver::write_point_locked(std::string_view point, double value,
                                         std::string& error) {
  const RegisterPoint& p = map_->at(point);
  std::vector<std::uint16_t> regs;
  try {
    regs = encode(p, value);
  } catch (const std::exception& e) {
    error = endpoint() + ": " + e.what();
    return IoStatus::error;
  }
  const std::string what = "writing holding '" + p.name + "' (address " +
                           std::to_string(p.address) + ") = " + number(value);
  return request_locked(
      [&] {
        return regs.size() == 1 ? modbus_write_register(ctx_, p.address, regs[0])
                                : modbus_write_registers(ctx_, p.address,
                                                         static_cast<int>(regs.size()),
                                                         regs.data());
      },
      what, error);
}

IoStatus TableDriver::command_locked(TableCommand command, std::string& error) {
  return write_point_locked(tp::command, static_cast<double>(command), error);
}

void TableDriver::raise_locked(TableIoEvent::Kind kind, std::string what, std::string detail) {
  const std::uint64_t count = ++io_event_counts_[static_cast<std::size_t>(kind)];
  if (io_events_ != nullptr)
    io_events_->push_back({kind, std::move(what), std::move(detail), count});
}

// ---- status ----------------------------------------------------------------------------------

IoStatus TableDriver::read_status(TableSnapshot& out) {
  IoStatus st;
  {
    IoLock lock(*this);
    if (ctx_ == nullptr || !map_) {
      out.io = IoStatus::error;
      out.last_error = "table: read_status() before configure()";
      return out.io;
    }
    st = read_inputs_locked(out);
  }
  if (st == IoStatus::ok) {
    std::lock_guard lock(snapshot_mutex_);
    out.heartbeat_stalled = snapshot_.heartbeat_stalled;
    // The poll thread owns the stall verdict; a direct read only refreshes the values.
    if (!out.heartbeat_stalled || lifecycle_.load() != LifecycleState::active) snapshot_ = out;
  }
  return st;
}

TableSnapshot TableDriver::snapshot() const {
  std::lock_guard lock(snapshot_mutex_);
  return snapshot_;
}

MotionLimits TableDriver::effective_limits() const {
  return MotionLimits::stricter(snapshot().table_limits, config_.bench_limits);
}

void TableDriver::publish(const TableSnapshot& s) {
  std::lock_guard lock(snapshot_mutex_);
  snapshot_ = s;
}

void TableDriver::poll_loop() {
  const std::string warning = apply_thread_spec(ThreadId::table_modbus);
  if (!warning.empty()) std::fprintf(stderr, "sweepbench: %s\n", warning.c_str());
  std::uint16_t last_heartbeat = 0;
  bool have_heartbeat = false;
  std::int64_t last_change_ns = monotonic_ns();
  bool stalled = false;
  int backoff_ms = std::max(1, config_.backoff_initial_ms);
  // Two schedules on one thread: the status poll (poll_period_ms after the last one, or the
  // reconnect backoff) and the keep-alive (a steady keepalive_period_ms <= poll_period_ms).
  const std::int64_t keepalive_period_ns = std::int64_t{keepalive_period_ms()} * 1'000'000;
  std::int64_t next_poll_ns = monotonic_ns();
  std::int64_t next_keepalive_ns = next_poll_ns;
  bool link_down = false;  // the last request found no link: the poll's backoff reconnects
  for (;;) {
    const std::int64_t now_ns = monotonic_ns();
    if (keepalive_period_ns > 0 && !link_down && now_ns >= next_keepalive_ns) {
      IoStatus ks;
      {
        IoLock lock(*this);
        std::string error;
        // 1..32767, so that it fits any 16-bit or wider point type; every write a new value.
        keepalive_value_ = static_cast<std::uint16_t>(keepalive_value_ % 32767 + 1);
        ks = write_point_locked(tp::keepalive, keepalive_value_, error);
      }
      if (ks == IoStatus::ok) counters_.add(keepalives_sent);
      if (ks == IoStatus::disconnected) link_down = true;
      next_keepalive_ns += keepalive_period_ns;
      // Late (a slow request, a busy machine): one write now, no burst to catch up.
      if (next_keepalive_ns <= now_ns) next_keepalive_ns = now_ns + keepalive_period_ns;
    }
    if (now_ns >= next_poll_ns) {
      TableSnapshot s = snapshot();
      TableSnapshot fresh;
      IoStatus st;
      {
        IoLock lock(*this);
        st = read_inputs_locked(fresh);
      }
      const std::int64_t now = monotonic_ns();
      if (st == IoStatus::ok) {
        if (!have_heartbeat || fresh.heartbeat != last_heartbeat) {
          last_change_ns = now;
          stalled = false;
        }
        have_heartbeat = true;
        last_heartbeat = fresh.heartbeat;
        s = fresh;
        backoff_ms = std::max(1, config_.backoff_initial_ms);
      } else {
        s.io = st;
        s.connected = fresh.connected;
        s.last_error = fresh.last_error;
      }
      // A dead link leaves the heartbeat unread, which is a stall as well: the owner must abort.
      if (!stalled && now - last_change_ns > std::int64_t{config_.heartbeat_stall_ms} * 1'000'000) {
        stalled = true;
        counters_.add(heartbeat_stalls);
        heartbeat_stall_latched_ = true;
        const std::string reason = endpoint() + ": heartbeat (input '" +
                                   map_->at(tp::heartbeat).name + "') stalled at " +
                                   std::to_string(last_heartbeat) + " for more than " +
                                   std::to_string(config_.heartbeat_stall_ms) + " ms" +
                                   (st == IoStatus::ok ? "" : " (" + s.last_error + ")");
        s.heartbeat_stalled = true;
        s.io = IoStatus::timeout;
        s.last_error = reason;
        publish(s);
        stop();  // best effort; the owner decides what else to do
        if (abort_callback_) abort_callback_(reason);
      } else {
        s.heartbeat_stalled = stalled;
        if (stalled) s.io = IoStatus::timeout;
        publish(s);
      }
      int wait_ms = config_.poll_period_ms;
      link_down = st == IoStatus::disconnected;
      if (link_down) {
        wait_ms = backoff_ms;
        backoff_ms = std::min(backoff_ms * 2, std::max(1, config_.backoff_max_ms));
      }
      next_poll_ns = monotonic_ns() + std::int64_t{wait_ms} * 1'000'000;
    }
    std::int64_t wake_ns = next_poll_ns;
    if (keepalive_period_ns > 0 && !link_down) wake_ns = std::min(wake_ns, next_keepalive_ns);
    const auto wait = std::chrono::nanoseconds(std::max<std::int64_t>(0, wake_ns - monotonic_ns()));
    std::unique_lock lock(wake_mutex_);
    if (wake_.wait_for(lock, wait, [this] { return stopping_; })) return;
  }
}

// ---- commands --------------------------------------------------------------------------------

DeviceStatus TableDriver::send_command(TableCommand command, Counter counter) {
  std::string error;
  IoStatus st;
  {
    IoLock lock(*this);
    if (ctx_ == nullptr)
      return DeviceStatus::failure(std::string("table: ") + to_string(command) +
                                   ": not configured");
    st = command_locked(command, error);
  }
  if (st != IoStatus::ok) return DeviceStatus::failure(error);
  counters_.add(counter);
  return DeviceStatus::success();
}

DeviceStatus TableDriver::stop() {
  const DeviceStatus s = send_command(TableCommand::stop, stops_sent);
  if (s.ok) sweep_commanded_ = false;
  return s;
}

DeviceStatus TableDriver::estop() {
  const DeviceStatus s = send_command(TableCommand::estop, estops_sent);
  if (s.ok) sweep_commanded_ = false;
  return s;
}

DeviceStatus TableDriver::reset_fault() {
  std::string error;
  IoLock lock(*this);
  if (ctx_ == nullptr) return DeviceStatus::failure("table: reset_fault: not configured");
  if (command_locked(TableCommand::reset_fault, error) != IoStatus::ok)
    return DeviceStatus::failure(error);
  return DeviceStatus::success();
}

DeviceStatus TableDriver::start_sweep(const SweepCommand& sweep) {
  const LifecycleState ls = lifecycle_.load();
  if (ls != LifecycleState::inactive && ls != LifecycleState::active)
    return DeviceStatus::failure(std::string("table: start_sweep in state ") + to_string(ls));
  // Fresh limits and state: the table's limits registers may differ from the last poll.
  TableSnapshot now;
  if (read_status(now) != IoStatus::ok)
    return DeviceStatus::failure("table: sweep not started, cannot read the table's state and "
                                 "limits: " + now.last_error);
  if (now.state != TableState::idle && now.state != TableState::done)
    return DeviceStatus::failure(std::string("table: sweep not started: the table is ") +
                                 (now.state ? to_string(*now.state) : "in an unknown state") +
                                 " (fault_code " + std::to_string(now.fault_code) + ")");
  const MotionLimits limits = MotionLimits::stricter(now.table_limits, config_.bench_limits);
  const std::string why = check_sweep(sweep, limits);
  if (!why.empty()) {
    const bool by_table = !check_sweep(sweep, now.table_limits).empty();
    const bool by_bench = !check_sweep(sweep, config_.bench_limits).empty();
    const char* source = by_table && by_bench ? "table and bench config"
                         : by_table           ? "table"
                                              : "bench config";
    return DeviceStatus::failure("table: sweep refused, nothing sent: " + why + " (limit from " +
                                 source + ")");
  }

  std::string error;
  IoStatus st = IoStatus::ok;
  const bool keepalive = keepalive_on();
  {
    IoLock lock(*this);
    // The watchdog's timeout first: the table reads it at the start command. 0 when ours is
    // off, so a timeout a previous host left does not stop this sweep.
    if (keepalive_supported_.load())
      st = write_point_locked(tp::comm_timeout_ms, keepalive ? config_.keepalive_timeout_ms : 0,
                              error);
    const std::pair<std::string_view, double> params[] = {
        {tp::sweep_mode, static_cast<double>(sweep.mode)},
        {tp::amplitude_unit, static_cast<double>(sweep.amplitude_unit)},
        {tp::f_start_hz, sweep.f_start_hz},
        {tp::f_end_hz, sweep.f_end_hz},
        {tp::duration_s, sweep.duration_s},
        {tp::amplitude, sweep.amplitude},
        {tp::preroll_s, sweep.preroll_s},
        {tp::postroll_s, sweep.postroll_s}};
    for (const auto& [point, value] : params) {
      if (st != IoStatus::ok) break;
      st = write_point_locked(point, value, error);
    }
    if (st == IoStatus::ok) {
      sweep_commanded_ = true;  // from here on a failure must stop the table
      st = command_locked(TableCommand::start, error);
    }
  }
  if (st != IoStatus::ok) {
    stop();
    return DeviceStatus::failure("table: sweep not started: " + error);
  }

  const std::int64_t deadline = monotonic_ns() + std::int64_t{config_.start_confirm_ms} * 1'000'000;
  for (;;) {
    TableSnapshot s;
    const IoStatus rs = read_status(s);
    if (rs == IoStatus::ok && s.state == TableState::running) return DeviceStatus::success();
    if (rs == IoStatus::ok && (s.state == TableState::fault || s.state == TableState::estopped)) {
      sweep_commanded_ = false;
      const auto fault = table_fault_from_register(s.fault_code);
      // bad_parameters may be our comm_timeout_ms: a table accepts only its own range.
      const std::string timeout_note = keepalive && fault == TableFault::bad_parameters
                                           ? " (comm_timeout_ms " +
                                                 std::to_string(config_.keepalive_timeout_ms) +
                                                 " was among the parameters)"
                                           : "";
      return DeviceStatus::failure("table: the table refused the sweep: state " +
                                   std::string(to_string(*s.state)) + ", fault_code " +
                                   std::to_string(s.fault_code) + " (" +
                                   (fault ? to_string(*fault) : "unknown") + ")" + timeout_note);
    }
    if (monotonic_ns() > deadline) {
      stop();
      return DeviceStatus::failure(
          "table: the table did not start within " + std::to_string(config_.start_confirm_ms) +
          " ms" + (rs == IoStatus::ok ? "" : ": " + s.last_error));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

}  // namespace sweepbench::drivers
