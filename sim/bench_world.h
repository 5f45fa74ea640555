// The one physical world of a live benchsim run, on the host's CLOCK_MONOTONIC.
//
// World time t_s is seconds since the world's epoch (CLOCK_MONOTONIC when benchsim started);
// monotonic_ns(t_s) turns it into the CLOCK_MONOTONIC ns clients see in timestamps. The table
// is at rest until the Modbus server starts a sweep; every device (IMU, ADC, Modbus angle
// readback) evaluates the same motion, so they all see one table.
//
// Motion is a list of episodes: a TableMotion (its own t = 0 at the episode's start) that may
// be cut short by a stop, which fades it out with a raised cosine over stop_ramp_s:
//   angle(t) = m.angle(t - t0) * c(t),  rate(t) = m.rate(t - t0) * c(t) + m.angle(t - t0) * c'(t)
// so the rate stays the exact derivative of the angle. Changes take effect kControlLead_s in
// the future, so no device ever has to revise a sample it already produced (devices simulate
// up to "now" and at most one internal sample period beyond). Thread-safe: readers take an
// immutable snapshot; writers replace it.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "drivers/monotonic_clock.h"
#include "sim/scenario.h"
#include "sim/table_model.h"

namespace sweepbench::sim {

inline constexpr double kControlLead_s = 0.02;

class BenchWorld {
 public:
  // Epoch = now.
  BenchWorld();
  explicit BenchWorld(std::int64_t epoch_monotonic_ns) : epoch_ns_(epoch_monotonic_ns) {}

  std::int64_t epoch_ns() const { return epoch_ns_; }
  double now_s() const { return to_world_s(drivers::monotonic_ns()); }
  double to_world_s(std::int64_t monotonic_ns) const {
    return static_cast<double>(monotonic_ns - epoch_ns_) * 1e-9;
  }
  std::int64_t monotonic_ns(double t_s) const {
    return epoch_ns_ + static_cast<std::int64_t>(t_s * 1e9 + (t_s >= 0 ? 0.5 : -0.5));
  }

  TableMotion::State table_state(double t_s) const;
  // An AnalyticSignal of the world's table rate (deg/s), for the IMU; zero before t = 0.
  AnalyticSignal rate_signal() const;

  // Starts `motion` at now + kControlLead_s; returns that start time.
  double start_motion(TableMotion motion);
  // Fades the current motion out from now + kControlLead_s over ramp_s; returns when it is at
  // rest (now + lead when nothing moves).
  double stop_motion(double ramp_s);

  // The e-stop input line: any thread may press it; the table polls the count.
  void press_estop() { estop_presses_.fetch_add(1); }
  std::uint64_t estop_presses() const { return estop_presses_.load(); }

  // An IMU that stops talking (cable pulled, firmware hang) until world time until_s: it keeps
  // sampling (and strobing) but sends nothing. ordinal 0: every IMU; k: the k-th position of
  // the scenario's imus[] alone (ImuUnit::ordinal). Any thread; the IMU devices poll it.
  void stall_imu_output(double until_s, int ordinal = 0) {
    imu_stalled_ordinal_.store(ordinal);
    imu_stalled_until_s_.store(until_s);
  }
  bool imu_output_stalled(double now_s, int ordinal = 0) const {
    const int target = imu_stalled_ordinal_.load();
    return now_s < imu_stalled_until_s_.load() && (target == 0 || target == ordinal);
  }

  // The operator re-mounts the IMU (magic register inject 7): `axis` (0 x, 1 y, 2 z) aligned
  // with the table, `sign` +1 or -1. Any thread; the IMU device polls imu_mounting() every tick
  // and applies a new request with ImuSimulator::remount(). Each request gets a new serial
  // number, so the same mounting asked twice is applied twice (harmless).
  struct ImuMounting {
    std::uint32_t serial = 0;  // 0 = never re-mounted (the scenario's mounting)
    int axis = 0;
    int sign = 1;
  };
  void remount_imu(int axis, int sign) {
    const std::uint32_t serial = (imu_mounting_.load() >> 8) + 1;
    imu_mounting_.store(serial << 8 | static_cast<std::uint32_t>(axis & 0x3) << 1 |
                        (sign < 0 ? 1u : 0u));
  }
  ImuMounting imu_mounting() const {
    const std::uint32_t v = imu_mounting_.load();
    return {v >> 8, static_cast<int>((v >> 1) & 0x3), (v & 1u) != 0 ? -1 : 1};
  }

 private:
  struct Episode {
    double t_start_s;
    std::shared_ptr<const TableMotion> motion;
    double t_stop_s;  // infinity = runs to its end
    double stop_ramp_s;
  };
  using Episodes = std::vector<Episode>;
  std::shared_ptr<const Episodes> snapshot() const;

  std::int64_t epoch_ns_;
  mutable std::mutex mutex_;
  std::shared_ptr<const Episodes> episodes_ = std::make_shared<Episodes>();
  std::atomic<std::uint64_t> estop_presses_{0};
  std::atomic<double> imu_stalled_until_s_{-1.0};
  std::atomic<int> imu_stalled_ordinal_{0};
  std::atomic<std::uint32_t> imu_mounting_{0};  // serial << 8 | axis << 1 | (sign < 0)
};

// Steady periodic wake-ups on CLOCK_MONOTONIC (clock_nanosleep, absolute deadlines), so a
// worker's schedule does not drift with its own run time. When a wake-up is late the worker
// catches up (it processes everything due by now); when it falls more than kMaxBehind periods
// behind, the schedule is moved to now and the skipped ticks are counted.
class SteadyTicker {
 public:
  static constexpr int kMaxBehind = 50;

  struct Lateness {
    std::uint64_t ticks = 0;
    std::uint64_t late_ticks = 0;     // woke more than one period after the deadline
    std::uint64_t skipped_ticks = 0;  // dropped from the schedule after falling behind
    std::int64_t max_late_ns = 0;
    double mean_late_ns = 0.0;
  };

  explicit SteadyTicker(std::int64_t period_ns);
  // Sleeps until the next deadline (returns at once when late).
  void wait();
  const Lateness& lateness() const { return lateness_; }
  std::int64_t period_ns() const { return period_ns_; }

 private:
  std::int64_t period_ns_;
  std::int64_t next_ns_;
  double late_sum_ns_ = 0.0;
  Lateness lateness_;
};

// {"device":..,["position":..,]"ticks":..,"late_ticks":..,"skipped_ticks":..,"max_late_ms":..,
// "mean_late_ms":..}; "position" only when not empty (an IMU of a scenario with imus).
std::string lateness_json(const std::string& device, const SteadyTicker::Lateness& l,
                          const std::string& position = {});

}  // namespace sweepbench::sim
