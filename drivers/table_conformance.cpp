#include "drivers/table_conformance.h"

#include <modbus/modbus.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <numbers>
#include <stdexcept>
#include <thread>

#include "drivers/register_map.h"

namespace sweepbench::drivers {
namespace {

namespace tp = table_points;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

// One Modbus link through the register map; every failure throws naming the request.
class TableLink {
 public:
  TableLink(const TableDriverConfig& c, RegisterMap map) : map_(std::move(map)) {
    ctx_ = c.transport == TableDriverConfig::Transport::rtu
               ? modbus_new_rtu(c.serial_device.c_str(), c.baud, c.parity, 8, c.stop_bits)
               : modbus_new_tcp(c.host.c_str(), c.port);
    endpoint_ = c.transport == TableDriverConfig::Transport::rtu
                    ? "rtu " + c.serial_device
                    : "tcp " + c.host + ":" + std::to_string(c.port);
    endpoint_ += ", map '" + map_.name() + "'";
    if (ctx_ == nullptr) throw std::runtime_error("table-check: cannot create a context for " + endpoint_);
    modbus_set_slave(ctx_, c.unit_id >= 0 ? c.unit_id : map_.unit_id());
    const int ms = std::max(50, c.response_timeout_ms);
    modbus_set_response_timeout(ctx_, static_cast<std::uint32_t>(ms / 1000),
                                static_cast<std::uint32_t>((ms % 1000) * 1000));
    if (modbus_connect(ctx_) != 0) {
      const std::string e = modbus_strerror(errno);
      modbus_free(ctx_);
      throw std::runtime_error("table-check: cannot connect to " + endpoint_ + ": " + e);
    }
  }
  ~TableLink() {
    modbus_close(ctx_);
    modbus_free(ctx_);
  }
  TableLink(const TableLink&) = delete;
  TableLink& operator=(const TableLink&) = delete;

  const RegisterMap& map() const { return map_; }
  const std::string& endpoint() const { return endpoint_; }

  double read(std::string_view point) {
    const RegisterPoint& p = map_.at(point);
    std::uint16_t regs[2] = {0, 0};
    const int words = static_cast<int>(p.words());
    const int rc = p.table == RegisterTable::input
                       ? modbus_read_input_registers(ctx_, p.address, words, regs)
                       : modbus_read_registers(ctx_, p.address, words, regs);
    if (rc != words)
      throw std::runtime_error("reading '" + p.name + "': " + modbus_strerror(errno));
    return decode(p, regs);
  }
  void write(std::string_view point, double value) {
    const RegisterPoint& p = map_.at(point);
    const auto regs = encode(p, value);
    const int rc = regs.size() == 1 ? modbus_write_register(ctx_, p.address, regs[0])
                                    : modbus_write_registers(ctx_, p.address,
                                                             static_cast<int>(regs.size()),
                                                             regs.data());
    if (rc < 0)
      throw std::runtime_error("writing '" + p.name + "' = " + num(value) + ": " +
                               modbus_strerror(errno));
  }
  void command(TableCommand c) { write(tp::command, static_cast<double>(c)); }
  int state() { return static_cast<int>(read(tp::state)); }
  int fault() { return static_cast<int>(read(tp::fault_code)); }
  // Polls until pred() or timeout; returns whether pred() held.
  bool wait(const std::function<bool()>& pred, milliseconds timeout) {
    const auto end = Clock::now() + timeout;
    for (;;) {
      if (pred()) return true;
      if (Clock::now() > end) return false;
      std::this_thread::sleep_for(milliseconds(10));
    }
  }

 private:
  RegisterMap map_;
  modbus_t* ctx_ = nullptr;
  std::string endpoint_;
};

std::string state_text(int state, int fault) {
  const auto s = table_state_from_register(static_cast<std::uint16_t>(state));
  const auto f = table_fault_from_register(static_cast<std::uint16_t>(fault));
  return std::string("state ") + std::to_string(state) + " (" + (s ? to_string(*s) : "undefined") +
         "), fault_code " + std::to_string(fault) + " (" + (f ? to_string(*f) : "undefined") + ")";
}

constexpr int kIdle = static_cast<int>(TableState::idle);
constexpr int kRunning = static_cast<int>(TableState::running);
constexpr int kDone = static_cast<int>(TableState::done);
constexpr int kFault = static_cast<int>(TableState::fault);
constexpr int kEstopped = static_cast<int>(TableState::estopped);

class Checker {
 public:
  Checker(TableLink& link, const TableCheckOptions& o, TableCheckReport& report)
      : t_(link), o_(o), report_(report) {}

  void result(const std::string& rule, bool pass, const std::string& detail) {
    report_.rules.push_back({rule, pass ? "pass" : "fail", detail});
  }
  void skip(const std::string& rule, const std::string& why) {
    report_.rules.push_back({rule, "skipped", why});
  }

  void run() {
    const bool keepalive = has_keepalive_points(t_.map());
    if (keepalive) t_.write(tp::comm_timeout_ms, 0);  // no watchdog for our own test motions
    // Inputs and limits.
    limits_ = {t_.read(tp::max_angle_deg), t_.read(tp::max_rate_dps), t_.read(tp::max_accel_dps2),
               t_.read(tp::f_max_hz)};
    const bool limits_ok = std::isfinite(limits_.max_angle_deg) && limits_.max_angle_deg > 0 &&
                           std::isfinite(limits_.max_rate_dps) && limits_.max_rate_dps > 0 &&
                           std::isfinite(limits_.max_accel_dps2) && limits_.max_accel_dps2 > 0 &&
                           std::isfinite(limits_.f_max_hz) && limits_.f_max_hz > 0;
    result("limits_readable", limits_ok,
           "max_angle_deg " + num(limits_.max_angle_deg) + ", max_rate_dps " +
               num(limits_.max_rate_dps) + ", max_accel_dps2 " + num(limits_.max_accel_dps2) +
               ", f_max_hz " + num(limits_.f_max_hz));
    heartbeat();
    const int s0 = t_.state(), f0 = t_.fault();
    const bool at_rest = (s0 == kIdle || s0 == kDone) && f0 == 0;
    result("at_rest_before_the_check", at_rest,
           state_text(s0, f0) + (at_rest ? "" : ": clear it (sweepbench reset) and check again"));
    if (!at_rest || !limits_ok) {
      for (const char* r :
           {"freq_zero_at_rest", "stop_at_rest_stays_at_rest", "command_reads_back_0",
            "refuses_bad_parameters", "reset_clears_fault", "refuses_beyond_f_max",
            "start_runs_from_elapsed_0", "start_while_running_is_ignored", "stop_ends_idle",
            "freq_zero_after_stop", "sweep_ends_done_with_elapsed_held", "estop_at_rest",
            "reset_clears_estop", "comm_loss_stops_the_table"})
        skip(r, at_rest ? "the table's limits are not readable" : "the table is not at rest");
      return;
    }
    tiny_ = tiny_sweep();
    const double freq = t_.read(tp::current_freq_hz);
    result("freq_zero_at_rest", freq == 0.0, "current_freq_hz " + num(freq) + " at rest");
    t_.command(TableCommand::stop);
    std::this_thread::sleep_for(milliseconds(50));
    const int s1 = t_.state(), f1 = t_.fault();
    result("stop_at_rest_stays_at_rest", (s1 == kIdle || s1 == kDone) && f1 == 0,
           "after a stop at rest: " + state_text(s1, f1));
    const double cmd = t_.read(tp::command);
    result("command_reads_back_0", cmd == 0.0,
           "command reads " + num(cmd) + " after the stop was acted on");
    refusals();
    motion();
    estop();
    comm_loss(keepalive);
  }

 private:
  void heartbeat() {
    const auto end = Clock::now() + milliseconds(800);
    double last = t_.read(tp::heartbeat);
    int changes = 0;
    while (Clock::now() < end) {
      std::this_thread::sleep_for(milliseconds(20));
      const double h = t_.read(tp::heartbeat);
      if (h != last) ++changes;
      last = h;
    }
    // +1 every 100 ms: 8 in 0.8 s; a poll every 20 ms sees each step.
    result("heartbeat_advances_every_100_ms", changes >= 5 && changes <= 12,
           "advanced " + std::to_string(changes) + " times in 0.8 s (expected about 8)");
  }

  // Writes a sweep's parameters and commands start.
  void start(const SweepCommand& s) {
    t_.write(tp::sweep_mode, static_cast<double>(s.mode));
    t_.write(tp::amplitude_unit, static_cast<double>(s.amplitude_unit));
    t_.write(tp::f_start_hz, s.f_start_hz);
    t_.write(tp::f_end_hz, s.f_end_hz);
    t_.write(tp::duration_s, s.duration_s);
    t_.write(tp::amplitude, s.amplitude);
    t_.write(tp::preroll_s, s.preroll_s);
    t_.write(tp::postroll_s, s.postroll_s);
    t_.command(TableCommand::start);
  }

  // The test motion: a linear sweep at most 0.1 deg, half of every limit.
  SweepCommand tiny_sweep() const {
    const MotionLimits lim = MotionLimits::stricter(limits_, o_.bench_limits);
    SweepCommand s;
    s.mode = SweepModeCode::linear;
    s.amplitude_unit = AmplitudeUnitCode::deg;
    s.f_start_hz = std::min(2.0, 0.4 * lim.f_max_hz);
    s.f_end_hz = std::min(3.0, 0.6 * lim.f_max_hz);
    const double w = 2 * std::numbers::pi * s.f_end_hz;
    s.amplitude = std::min({0.1, 0.5 * lim.max_angle_deg, 0.5 * lim.max_rate_dps / w,
                            0.5 * lim.max_accel_dps2 / (w * w)});
    s.duration_s = 0.6;
    s.preroll_s = 0.3;
    s.postroll_s = 0.2;
    return s;
  }

  bool reset_to_idle(std::string& seen) {
    t_.command(TableCommand::reset_fault);
    const bool ok = t_.wait([&] { return t_.state() == kIdle && t_.fault() == 0; }, milliseconds(1000));
    seen = state_text(t_.state(), t_.fault());
    return ok;
  }

  // A start the table must refuse: it goes to fault with the code, and never runs.
  bool expect_refusal(const SweepCommand& s, int want_fault, std::string& seen) {
    start(s);
    bool ran = false;
    const bool faulted = t_.wait(
        [&] {
          const int st = t_.state();
          ran = ran || st == kRunning;
          return st == kFault;
        },
        milliseconds(1000));
    if (ran || !faulted) t_.command(TableCommand::stop);
    const int f = t_.fault();
    seen = state_text(t_.state(), f) + (ran ? "; it ran (stopped at once)" : "");
    return faulted && !ran && f == want_fault;
  }

  void refusals() {
    SweepCommand bad = tiny_;
    bad.duration_s = 0.0;
    std::string seen;
    // Each verdict before its text: the text quotes what the call saw.
    const bool refused = expect_refusal(bad, static_cast<int>(TableFault::bad_parameters), seen);
    result("refuses_bad_parameters", refused,
           "a start with duration_s 0: " + seen + " (expected fault_code 5 bad_parameters)");
    const bool reset = reset_to_idle(seen);
    result("reset_clears_fault", reset, "after reset_fault: " + seen + " (expected idle, 0)");
    if (!reset) return;
    // Beyond f_max_hz, with an amplitude that keeps even an accepted start inside the limits.
    SweepCommand high = tiny_;
    high.f_start_hz = high.f_end_hz = 1.2 * limits_.f_max_hz;
    const double w = 2 * std::numbers::pi * high.f_end_hz;
    high.amplitude = std::min({tiny_.amplitude, 0.25 * limits_.max_rate_dps / w,
                               0.25 * limits_.max_accel_dps2 / (w * w)});
    const bool refused_high =
        expect_refusal(high, static_cast<int>(TableFault::frequency_limit), seen);
    result("refuses_beyond_f_max", refused_high,
           "a start at " + num(high.f_start_hz) + " Hz (f_max_hz " + num(limits_.f_max_hz) +
               "): " + seen + " (expected fault_code 4 frequency_limit)");
    reset_to_idle(seen);
  }

  void motion() {
    start(tiny_);
    const bool running = t_.wait([&] { return t_.state() == kRunning; }, milliseconds(1000));
    const double e0 = running ? t_.read(tp::elapsed_s) : -1;
    result("start_runs_from_elapsed_0", running && e0 >= 0 && e0 < 0.3,
           running ? "running, elapsed_s " + num(e0) + " at the first read (expected 0-0.3 s)"
                   : "did not run within 1 s: " + state_text(t_.state(), t_.fault()));
    if (!running) {
      t_.command(TableCommand::stop);
      for (const char* r : {"start_while_running_is_ignored", "stop_ends_idle",
                            "freq_zero_after_stop", "sweep_ends_done_with_elapsed_held"})
        skip(r, "the tiny sweep did not run");
      return;
    }
    std::this_thread::sleep_for(milliseconds(250));
    const double e1 = t_.read(tp::elapsed_s);
    const double f_run = t_.read(tp::current_freq_hz);
    t_.command(TableCommand::start);
    std::this_thread::sleep_for(milliseconds(60));
    const double e2 = t_.read(tp::elapsed_s);
    const int s2 = t_.state();
    result("start_while_running_is_ignored", s2 == kRunning && e2 >= e1,
           "elapsed_s " + num(e1) + " before a second start, " + num(e2) + " after it, " +
               state_text(s2, t_.fault()) + " (current_freq_hz " + num(f_run) + ")");
    t_.command(TableCommand::stop);
    const bool stopped = t_.wait([&] { return t_.state() != kRunning; }, milliseconds(5000));
    const int s3 = t_.state(), f3 = t_.fault();
    result("stop_ends_idle", stopped && s3 == kIdle && f3 == 0,
           "after a stop while running: " + state_text(s3, f3) + " (expected idle)");
    const double freq = t_.read(tp::current_freq_hz);
    result("freq_zero_after_stop", freq == 0.0, "current_freq_hz " + num(freq) + " after the stop");
    if (s3 != kIdle && s3 != kDone) {
      std::string seen;
      reset_to_idle(seen);
    }
    // The whole tiny sweep: done, elapsed held at pre-roll + sweep + post-roll.
    start(tiny_);
    const double total_s = tiny_.preroll_s + tiny_.duration_s + tiny_.postroll_s;
    const bool ran = t_.wait([&] { return t_.state() == kRunning; }, milliseconds(1000));
    const bool ended = ran && t_.wait([&] { return t_.state() != kRunning; },
                                      milliseconds(static_cast<int>(total_s * 1000) + 3000));
    const int s4 = t_.state();
    const double e4 = t_.read(tp::elapsed_s);
    std::this_thread::sleep_for(milliseconds(150));
    const double e5 = t_.read(tp::elapsed_s);
    if (!ended) t_.command(TableCommand::stop);
    result("sweep_ends_done_with_elapsed_held",
           ended && s4 == kDone && std::abs(e4 - total_s) <= 0.05 && e5 == e4,
           "after the whole sweep: " + state_text(s4, t_.fault()) + ", elapsed_s " + num(e4) +
               " then " + num(e5) + " (expected done, " + num(total_s) + " s held)");
  }

  void estop() {
    if (!o_.estop) {
      skip("estop_at_rest", "not asked (--skip-estop)");
      skip("reset_clears_estop", "not asked (--skip-estop)");
      return;
    }
    t_.command(TableCommand::estop);
    const bool estopped = t_.wait(
        [&] { return t_.state() == kEstopped; }, milliseconds(500));
    const int f = t_.fault();
    result("estop_at_rest", estopped && f == static_cast<int>(TableFault::estop),
           "after the e-stop command: " + state_text(t_.state(), f));
    std::string seen;
    const bool reset = reset_to_idle(seen);
    result("reset_clears_estop", reset, "after reset_fault: " + seen);
  }

  void comm_loss(bool keepalive) {
    if (!keepalive) {
      skip("comm_loss_stops_the_table", "the map has no keepalive/comm_timeout_ms points");
      return;
    }
    if (o_.comm_timeout_ms <= 0) {
      skip("comm_loss_stops_the_table", "comm timeout 0: not asked");
      return;
    }
    if (t_.state() != kIdle && t_.state() != kDone) {
      skip("comm_loss_stops_the_table", "the table is not at rest: " +
                                            state_text(t_.state(), t_.fault()));
      return;
    }
    // A long enough tiny sweep, and no keep-alive written: the table must stop by itself.
    SweepCommand s = tiny_;
    s.duration_s = 3.0;
    t_.write(tp::comm_timeout_ms, o_.comm_timeout_ms);
    start(s);
    const bool ran = t_.wait([&] { return t_.state() == kRunning; }, milliseconds(1000));
    const auto t0 = Clock::now();
    const bool tripped =
        ran && t_.wait([&] { return t_.state() != kRunning; },
                       milliseconds(o_.comm_timeout_ms + 1000));
    const double after_ms =
        std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    const int st = t_.state(), f = t_.fault();
    if (!tripped) t_.command(TableCommand::stop);
    t_.write(tp::comm_timeout_ms, 0);
    result("comm_loss_stops_the_table",
           tripped && st == kFault && f == static_cast<int>(TableFault::comm_loss),
           "comm_timeout_ms " + std::to_string(o_.comm_timeout_ms) + " and no keep-alive: " +
               (tripped ? "left running about " + num(after_ms) + " ms after it ran, "
                        : std::string("still running after the timeout + 1 s, ")) +
               state_text(st, f) + " (expected fault_code 8 comm_loss)");
    std::string seen;
    reset_to_idle(seen);
  }

  TableLink& t_;
  const TableCheckOptions& o_;
  TableCheckReport& report_;
  MotionLimits limits_;
  SweepCommand tiny_;
};

}  // namespace

bool TableCheckReport::conforms() const {
  return std::none_of(rules.begin(), rules.end(),
                      [](const TableRuleResult& r) { return r.outcome == "fail"; });
}

TableCheckReport check_table_conformance(const TableCheckOptions& options) {
  RegisterMap map = options.table.register_map_file.empty()
                        ? RegisterMap::generic()
                        : RegisterMap::load(options.table.register_map_file);
  TableCheckReport report;
  try {
    require_vibration_table_points(map);
    (void)has_keepalive_points(map);
    report.rules.push_back({"register_map", "pass", "every point of the generic protocol, in its table"});
  } catch (const std::invalid_argument& e) {
    report.rules.push_back({"register_map", "fail", e.what()});
    return report;
  }
  TableLink link(options.table, std::move(map));
  report.endpoint = link.endpoint();
  Checker checker(link, options, report);
  try {
    checker.run();
  } catch (const std::exception& e) {
    report.rules.push_back({"modbus", "fail", e.what()});
  }
  // Whatever happened: the table stopped, the watchdog off.
  try {
    link.command(TableCommand::stop);
    if (has_keepalive_points(link.map())) link.write(tp::comm_timeout_ms, 0);
  } catch (const std::exception&) {
  }
  return report;
}

}  // namespace sweepbench::drivers
