#include "sim/sim_table_server.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/select.h>
#include <fcntl.h>
#include <stdlib.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <map>
#include <stdexcept>
#include <vector>

#include "drivers/threads.h"

namespace sweepbench::sim {
namespace {

using drivers::TableFault;
using drivers::TableState;
namespace tp = drivers::table_points;

constexpr double kEstopRamp_s = 0.05;  // "stop within milliseconds": a 50 ms fade, no step
constexpr std::int64_t kRefreshPeriodNs = 5'000'000;

int registers_needed(const drivers::RegisterMap& map, drivers::RegisterTable table) {
  int n = 0;
  for (const auto& p : map.points())
    if (p.table == table) n = std::max(n, p.address + static_cast<int>(p.words()));
  return n;
}

}  // namespace

SimTableServer::SimTableServer(BenchWorld& world, const Scenario& scenario,
                               const DeviceScenario& devices)
    : world_(world),
      scenario_(scenario),
      devices_(devices),
      map_(devices.transports.modbus_tcp.register_map.empty()
               ? drivers::RegisterMap::generic()
               : drivers::RegisterMap::load(devices.transports.modbus_tcp.register_map)),
      host_(devices.transports.modbus_tcp.host),
      feedback_noise_(derive_seed(scenario.seed, 300)) {
  drivers::require_vibration_table_points(map_);
  if (drivers::has_keepalive_points(map_)) {
    keepalive_ = map_.find(tp::keepalive);
    comm_timeout_ = map_.find(tp::comm_timeout_ms);
  }
  const int holding_n = std::max(registers_needed(map_, drivers::RegisterTable::holding),
                                 kMagicImuStallPositionRegister + 1);
  const int input_n = registers_needed(map_, drivers::RegisterTable::input);
  mapping_ = modbus_mapping_new(0, 0, holding_n, input_n);
  if (mapping_ == nullptr) throw std::runtime_error("modbus table: cannot allocate registers");
  const ModbusTcpTransport& tcp = devices.transports.modbus_tcp;
  if (tcp.enabled) {
    ctx_ = modbus_new_tcp(host_.c_str(), tcp.port);
    if (ctx_ == nullptr)
      throw std::runtime_error("modbus table: cannot create server context for " + host_);
    modbus_set_slave(ctx_, map_.unit_id());
    listen_fd_ = modbus_tcp_listen(ctx_, 8);
    if (listen_fd_ < 0)
      throw std::runtime_error("modbus table: cannot listen on " + host_ + ":" +
                               std::to_string(tcp.port) + ": " + modbus_strerror(errno));
    sockaddr_in addr{};
    socklen_t len = sizeof addr;
    getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
    port_ = ntohs(addr.sin_port);
  }
  if (devices.transports.modbus_rtu.enabled) open_rtu_pty();
  mapping_->tab_registers[kMagicExceptionCodeRegister] = 4;
  mapping_->tab_registers[kMagicStallMsRegister] = 1000;
  mapping_->tab_registers[kMagicHeartbeatFreezeMsRegister] = 2000;
  mapping_->tab_registers[kMagicImuStallMsRegister] = 2000;
  mapping_->tab_registers[kMagicRemountAxisRegister] =
      static_cast<std::uint16_t>(scenario.imu.sensitive_axis);
  mapping_->tab_registers[kMagicRemountSignRegister] = scenario.imu.axis_sign < 0 ? 0 : 1;
  refresh_inputs(world_.now_s());
}

// The RTU server's context never connects: its descriptor is the pty master, and the serial
// settings are the client's business (a pty ignores baud and parity).
void SimTableServer::open_rtu_pty() {
  rtu_master_fd_ = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
  if (rtu_master_fd_ < 0 || grantpt(rtu_master_fd_) != 0 || unlockpt(rtu_master_fd_) != 0)
    throw std::runtime_error(std::string("modbus table: cannot create the RTU pty: ") +
                             std::strerror(errno));
  rtu_pty_path_ = ptsname(rtu_master_fd_);
  rtu_slave_fd_ = open(rtu_pty_path_.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK);
  if (rtu_slave_fd_ < 0)
    throw std::runtime_error("modbus table: cannot open the RTU pty " + rtu_pty_path_ + ": " +
                             std::strerror(errno));
  termios tio{};
  tcgetattr(rtu_slave_fd_, &tio);
  cfmakeraw(&tio);  // no echo or line editing until a client sets its own mode
  tcsetattr(rtu_slave_fd_, TCSANOW, &tio);
  rtu_ctx_ = modbus_new_rtu(rtu_pty_path_.c_str(), 115200, 'N', 8, 1);
  if (rtu_ctx_ == nullptr)
    throw std::runtime_error("modbus table: cannot create the RTU context on " + rtu_pty_path_);
  modbus_set_slave(rtu_ctx_, map_.unit_id());
  modbus_set_socket(rtu_ctx_, rtu_master_fd_);
}

SimTableServer::~SimTableServer() {
  stop();
  if (listen_fd_ >= 0) close(listen_fd_);
  if (ctx_ != nullptr) modbus_free(ctx_);
  if (rtu_ctx_ != nullptr) modbus_free(rtu_ctx_);  // not modbus_close: the fds are ours
  if (rtu_slave_fd_ >= 0) close(rtu_slave_fd_);
  if (rtu_master_fd_ >= 0) close(rtu_master_fd_);
  if (mapping_ != nullptr) modbus_mapping_free(mapping_);
}

void SimTableServer::start() {
  thread_ = std::thread([this] {
    (void)drivers::apply_thread_spec(drivers::ThreadId::sim_table);
    run();
  });
}

void SimTableServer::stop() {
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
}

double SimTableServer::holding(std::string_view point) const {
  const auto& p = map_.at(point);
  return drivers::decode(p, mapping_->tab_registers + p.address);
}

void SimTableServer::set_input(std::string_view point, double value) {
  const auto& p = map_.at(point);
  drivers::encode_into(p, value, mapping_->tab_input_registers + p.address);
}

void SimTableServer::enter_fault(TableFault fault, double /*t_s*/) {
  state_ = fault == TableFault::estop ? TableState::estopped : TableState::fault;
  fault_ = fault;
  if (motion_) world_.stop_motion(kEstopRamp_s);
  motion_.reset();
  stopping_motion_ = false;
}

void SimTableServer::start_sweep(double t_s) {
  if (state_ == TableState::fault || state_ == TableState::estopped) return;
  if (state_ == TableState::running && !devices_.faults.table.nonconforming.start_restarts)
    return;
  const double mode = holding(tp::sweep_mode);
  const double unit = holding(tp::amplitude_unit);
  const double f0 = holding(tp::f_start_hz);
  const double f1 = holding(tp::f_end_hz);
  const double duration = holding(tp::duration_s);
  const double amplitude = holding(tp::amplitude);
  const double pre = holding(tp::preroll_s);
  const double post = holding(tp::postroll_s);
  const double comm_timeout_ms = comm_timeout_ ? holding(tp::comm_timeout_ms) : 0.0;
  const bool finite = std::isfinite(f0) && std::isfinite(f1) && std::isfinite(duration) &&
                      std::isfinite(amplitude) && std::isfinite(pre) && std::isfinite(post);
  const bool timeout_ok = comm_timeout_ms == 0.0 || (comm_timeout_ms >= kMinCommTimeout_ms &&
                                                     comm_timeout_ms <= kMaxCommTimeout_ms);
  if (!finite || f0 <= 0 || f1 <= 0 || duration <= 0 || amplitude <= 0 || pre < 0 || post < 0 ||
      (mode != 0 && mode != 1) || (unit != 0 && unit != 1) || !timeout_ok) {
    enter_fault(TableFault::bad_parameters, t_s);
    return;
  }
  const TableLimits& lim = scenario_.table.limits;
  if (f0 > lim.f_max_hz || f1 > lim.f_max_hz) {
    enter_fault(TableFault::frequency_limit, t_s);
    return;
  }
  try {
    dsp::SweepLaw law = mode == 0 ? dsp::SweepLaw::logarithmic(f0, f1, duration, pre, post)
                                  : dsp::SweepLaw::linear(f0, f1, duration, pre, post);
    TableMotionSpec spec = scenario_.table.motion;
    spec.amplitude = amplitude;
    spec.amplitude_unit =
        unit == 0 ? drivers::AmplitudeUnitCode::deg : drivers::AmplitudeUnitCode::dps;
    // The fade must fit the commanded motion; a short command gets a shorter fade.
    spec.ramp_s = std::min(spec.ramp_s, 0.25 * law.total_duration_s());
    TableMotion motion(law, spec);
    const drivers::SweepPeaks peaks = motion.nominal_peaks();
    TableFault limit = TableFault::none;
    if (peaks.angle_deg > lim.max_angle_deg) limit = TableFault::amplitude_limit;
    else if (peaks.rate_dps > lim.max_rate_dps) limit = TableFault::rate_limit;
    else if (peaks.accel_dps2 > lim.max_accel_dps2) limit = TableFault::accel_limit;
    if (limit != TableFault::none) {
      enter_fault(limit, t_s);
      return;
    }
    if (devices_.faults.table.refuse_start) {
      enter_fault(TableFault::servo_fault, t_s);
      return;
    }
    motion_t0_s_ = world_.start_motion(motion);
    motion_ = std::move(motion);
    stopping_motion_ = false;
    last_elapsed_s_ = 0.0;
    state_ = TableState::running;
    fault_ = TableFault::none;
    // The start command is the first sign of life: the host has comm_timeout_ms from here.
    comm_timeout_s_ = comm_timeout_ms * 1e-3;
    last_keepalive_s_ = t_s;
  } catch (const std::invalid_argument&) {
    enter_fault(TableFault::bad_parameters, t_s);
  }
}

void SimTableServer::note_keepalive(double t_s) {
  if (keepalive_ == nullptr) return;
  const double value = drivers::decode(*keepalive_, mapping_->tab_registers + keepalive_->address);
  if (value != last_keepalive_value_) {
    last_keepalive_value_ = value;
    last_keepalive_s_ = t_s;
  }
}

void SimTableServer::check_comm_watchdog(double t_s) {
  if (keepalive_ == nullptr || comm_timeout_s_ <= 0.0) return;
  if (state_ != TableState::running || !motion_ || stopping_motion_) return;
  if (mapping_->tab_registers[kMagicIgnoreKeepaliveRegister] != 0) return;
  if (devices_.faults.table.nonconforming.ignore_keepalive) return;
  if (t_s - last_keepalive_s_ <= comm_timeout_s_) return;
  // A ramped stop, as the stop command's: losing the master says nothing about the table's
  // health, and the ramp spares the specimen the 50 ms fault fade's acceleration.
  world_.stop_motion(scenario_.table.motion.ramp_s);
  motion_.reset();
  stopping_motion_ = false;
  state_ = TableState::fault;
  fault_ = TableFault::comm_loss;
  refresh_inputs(t_s);
}

void SimTableServer::act_on_command(std::uint16_t command, double t_s) {
  switch (static_cast<drivers::TableCommand>(command)) {
    case drivers::TableCommand::start:
      start_sweep(t_s);
      break;
    case drivers::TableCommand::stop:
      if (state_ == TableState::running && motion_ && !stopping_motion_) {
        at_rest_s_ = world_.stop_motion(scenario_.table.motion.ramp_s);
        stopping_motion_ = true;
      }
      break;
    case drivers::TableCommand::reset_fault:
      if (state_ == TableState::estopped && devices_.faults.table.nonconforming.reset_keeps_estop)
        break;
      if (state_ == TableState::fault || state_ == TableState::estopped) {
        state_ = TableState::idle;
        fault_ = TableFault::none;
      }
      break;
    case drivers::TableCommand::estop:
      enter_fault(TableFault::estop, t_s);
      break;
    default:  // an undefined command; an e-stopped table stays e-stopped
      if (state_ != TableState::estopped) enter_fault(TableFault::bad_parameters, t_s);
      break;
  }
}

void SimTableServer::refresh_inputs(double t_s) {
  const std::uint64_t presses = world_.estop_presses();
  if (presses != estops_seen_) {
    estops_seen_ = presses;
    enter_fault(TableFault::estop, t_s);
  }
  if (state_ == TableState::running && motion_) {
    const double tau = t_s - motion_t0_s_;
    if (tau >= devices_.faults.table.fault_after_start_s) {
      enter_fault(TableFault::servo_fault, t_s);
    } else if (stopping_motion_ && t_s >= at_rest_s_) {
      state_ = devices_.faults.table.nonconforming.stop_ends_done ? TableState::done
                                                                  : TableState::idle;
      motion_.reset();
      stopping_motion_ = false;
    } else if (!stopping_motion_ && tau > motion_->end_s()) {
      state_ = TableState::done;
      last_elapsed_s_ = motion_->end_s();
      motion_.reset();
    } else {
      last_elapsed_s_ = std::clamp(tau, 0.0, motion_->end_s());
    }
  }
  const bool moving = state_ == TableState::running && motion_.has_value();
  double freq =
      moving ? motion_->frequency_hz(std::clamp(t_s - motion_t0_s_, 0.0, motion_->end_s())) : 0.0;
  if (devices_.faults.table.nonconforming.freq_held_at_rest) {
    if (moving) last_freq_hz_ = freq;
    freq = last_freq_hz_;
  }
  double angle = world_.table_state(t_s).angle_deg;
  if (scenario_.table.feedback_noise_deg > 0.0)
    angle += scenario_.table.feedback_noise_deg * feedback_noise_.normal();
  set_input(tp::state, static_cast<double>(state_));
  set_input(tp::fault_code, static_cast<double>(fault_));
  if (t_s >= heartbeat_frozen_until_s_ && !devices_.faults.table.nonconforming.heartbeat_frozen)
    set_input(tp::heartbeat, std::fmod(std::floor(std::max(t_s, 0.0) / 0.1), 65536.0));
  set_input(tp::current_freq_hz, freq);
  set_input(tp::elapsed_s, last_elapsed_s_);
  set_input(tp::angle_deg, angle);
  const TableLimits& lim = scenario_.table.limits;
  set_input(tp::max_angle_deg, lim.max_angle_deg);
  set_input(tp::max_rate_dps, lim.max_rate_dps);
  set_input(tp::max_accel_dps2, lim.max_accel_dps2);
  set_input(tp::f_max_hz, lim.f_max_hz);
}

void SimTableServer::run() {
  struct Deferred {
    modbus_t* ctx;
    std::vector<std::uint8_t> query;
    int length;
    std::int64_t due_ns;
  };
  std::vector<int> clients;
  std::map<int, Deferred> deferred;  // stalled replies by client socket (or the RTU master)
  Pending pending = Pending::none;
  const ModbusFaults& mf = devices_.faults.modbus;
  std::uint8_t query[MODBUS_TCP_MAX_ADU_LENGTH];
  const int command_addr = map_.at(tp::command).address;
  std::int64_t next_refresh_ns = drivers::monotonic_ns();
  std::int64_t refreshes = 0;
  double late_sum_ns = 0;

  auto drop_client = [&](int fd) {
    close(fd);
    clients.erase(std::remove(clients.begin(), clients.end(), fd), clients.end());
    deferred.erase(fd);
  };
  bool wrote_command = false;  // the request being answered wrote the command register
  auto after_reply = [&](double t_s) {
    note_keepalive(t_s);
    if (mapping_->tab_registers[kMagicInjectRegister] != 0) {
      const std::uint16_t inject = mapping_->tab_registers[kMagicInjectRegister];
      mapping_->tab_registers[kMagicInjectRegister] = 0;
      if (inject == 4) {
        enter_fault(TableFault::servo_fault, t_s);
      } else if (inject == 5) {
        heartbeat_frozen_until_s_ =
            t_s + mapping_->tab_registers[kMagicHeartbeatFreezeMsRegister] * 1e-3;
      } else if (inject == 6) {
        world_.stall_imu_output(t_s + mapping_->tab_registers[kMagicImuStallMsRegister] * 1e-3,
                                mapping_->tab_registers[kMagicImuStallPositionRegister]);
      } else if (inject == 7) {
        const std::uint16_t axis = mapping_->tab_registers[kMagicRemountAxisRegister];
        const std::uint16_t sign = mapping_->tab_registers[kMagicRemountSignRegister];
        if (axis <= 2 && sign <= 1) world_.remount_imu(axis, sign == 1 ? 1 : -1);
      } else if (inject <= 3) {
        pending = static_cast<Pending>(inject);
      }
    }
    const std::uint16_t command = mapping_->tab_registers[command_addr];
    if (devices_.faults.table.nonconforming.command_not_cleared) {
      // The register keeps the last command: act only on a write that covers it.
      if (command != 0 && wrote_command) {
        act_on_command(command, t_s);
        refresh_inputs(t_s);
      }
    } else if (command != 0) {
      mapping_->tab_registers[command_addr] = 0;
      act_on_command(command, t_s);
      refresh_inputs(t_s);
    }
  };
  // One received request (rc bytes in query) on `ctx` whose descriptor is `fd`.
  auto serve = [&](modbus_t* ctx, int fd, int rc, bool rtu) {
    const std::uint64_t n = ++requests_;
    {
      // Function 06 (one register) or 16 (several) whose range covers the command register.
      const int h = modbus_get_header_length(ctx);
      wrote_command = false;
      if (rc > h + 4) {
        const int function = query[h];
        const int address = (query[h + 1] << 8) | query[h + 2];
        const int count = function == 0x10 ? ((query[h + 3] << 8) | query[h + 4]) : 1;
        wrote_command = (function == 0x06 || function == 0x10) && command_addr >= address &&
                        command_addr < address + count;
      }
    }
    const double t_s = world_.now_s();
    Pending action = pending;
    pending = Pending::none;
    if (n == mf.exception_at_request) action = Pending::exception;
    if (n == mf.stall_at_request) action = Pending::stall;
    if (n == mf.drop_at_request) action = Pending::drop;
    switch (action) {
      case Pending::exception: {
        const int code = n == mf.exception_at_request
                             ? mf.exception_code
                             : mapping_->tab_registers[kMagicExceptionCodeRegister];
        modbus_reply_exception(ctx, query, static_cast<unsigned>(code));
        break;
      }
      case Pending::stall: {
        const double stall_s = n == mf.stall_at_request
                                   ? mf.stall_s
                                   : mapping_->tab_registers[kMagicStallMsRegister] * 1e-3;
        deferred[fd] = Deferred{ctx, std::vector<std::uint8_t>(query, query + rc), rc,
                                drivers::monotonic_ns() + static_cast<std::int64_t>(stall_s * 1e9)};
        break;
      }
      case Pending::drop:
        if (!rtu) drop_client(fd);  // on a serial line: no reply at all
        break;
      case Pending::none:
        modbus_reply(ctx, query, rc, mapping_);
        after_reply(t_s);
        break;
    }
  };

  while (!stopping_) {
    std::int64_t now_ns = drivers::monotonic_ns();
    if (now_ns >= next_refresh_ns) {
      const std::int64_t late = now_ns - next_refresh_ns;
      ++refreshes;
      late_sum_ns += static_cast<double>(late);
      lateness_.ticks = static_cast<std::uint64_t>(refreshes);
      lateness_.max_late_ns = std::max(lateness_.max_late_ns, late);
      lateness_.mean_late_ns = late_sum_ns / static_cast<double>(refreshes);
      if (late > kRefreshPeriodNs) ++lateness_.late_ticks;
      refresh_inputs(world_.to_world_s(now_ns));
      next_refresh_ns += kRefreshPeriodNs;
      if (next_refresh_ns < now_ns) next_refresh_ns = now_ns + kRefreshPeriodNs;  // catch up
    }
    // Stalled replies that are due.
    for (auto it = deferred.begin(); it != deferred.end();) {
      if (it->second.due_ns <= now_ns) {
        if (it->second.ctx == ctx_) modbus_set_socket(ctx_, it->first);
        modbus_reply(it->second.ctx, it->second.query.data(), it->second.length, mapping_);
        it = deferred.erase(it);
        after_reply(world_.to_world_s(now_ns));
      } else {
        ++it;
      }
    }

    fd_set readable;
    FD_ZERO(&readable);
    int max_fd = -1;
    auto watch = [&](int fd) {
      FD_SET(fd, &readable);
      max_fd = std::max(max_fd, fd);
    };
    if (listen_fd_ >= 0) watch(listen_fd_);
    for (int fd : clients)
      if (deferred.count(fd) == 0) watch(fd);  // one request at a time per client
    if (rtu_master_fd_ >= 0 && deferred.count(rtu_master_fd_) == 0) watch(rtu_master_fd_);
    const std::int64_t wait_ns = std::clamp<std::int64_t>(next_refresh_ns - now_ns, 0, kRefreshPeriodNs);
    timeval tv{0, static_cast<suseconds_t>(wait_ns / 1000)};
    const int ready = select(max_fd + 1, &readable, nullptr, nullptr, &tv);
    if (ready <= 0) {
      check_comm_watchdog(world_.now_s());
      continue;
    }
    if (listen_fd_ >= 0 && FD_ISSET(listen_fd_, &readable)) {
      const int fd = accept(listen_fd_, nullptr, nullptr);
      if (fd >= 0) clients.push_back(fd);
    }
    for (int fd : std::vector<int>(clients)) {
      if (!FD_ISSET(fd, &readable)) continue;
      modbus_set_socket(ctx_, fd);
      const int rc = modbus_receive(ctx_, query);
      if (rc <= 0) {
        if (rc < 0) drop_client(fd);  // closed by the client, or a broken request
        continue;
      }
      serve(ctx_, fd, rc, false);
    }
    if (rtu_master_fd_ >= 0 && FD_ISSET(rtu_master_fd_, &readable)) {
      // rc 0: a frame for another unit id; < 0: a broken frame (libmodbus flushed it). The
      // line stays up either way, as a real RTU slave's does.
      const int rc = modbus_receive(rtu_ctx_, query);
      if (rc > 0) serve(rtu_ctx_, rtu_master_fd_, rc, true);
    }
    // Only now, with every request that was ready served: a keep-alive that arrived in time
    // while this worker was late must count before the watchdog looks.
    check_comm_watchdog(world_.now_s());
  }
  for (int fd : clients) close(fd);
}

}  // namespace sweepbench::sim
