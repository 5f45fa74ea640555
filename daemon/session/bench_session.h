// One bench's device set for one recording: the table, the reference ADC (the table's angle
// feedback), the IMU streams (one, or one per fixture position: bench config `imus`) and the
// GPIO lines, as a bench config describes them. `sweepbench
// capture`, the daemon's self-check and every step of a daemon run use it, so the device set is
// built, configured, activated, settled, drained and torn down one way.
//
//   BenchSession s(bench, factory, {...});   // builds the devices (no I/O yet)
//   s.table()->set_io_event_callback(...);    // callbacks before configure()/activate()
//   s.configure();    // imu, adc, table, gpio: a bad device throws, naming it; nothing moves
//   s.activate();     // gpio first (the first samples find their strobe edges), imus, adc, table
//   while (!s.settle_window()) {}   // discard the streams' start-up bursts (bounded, 50 ms each)
//   ... s.drain(sink) every few ms ...
//   s.teardown(sink); // table (stops it), adc, imus, the last samples, gpio: reverse order
//
// Devices come from a DeviceFactory: BenchDeviceFactory (session/bench_devices.h) builds the
// real drivers; tests pass in-process twins (tests/support/device_twins.h). The e-stop input,
// when wired, stops the table straight from the GPIO thread (drivers/gpio_estop_guard.h) from
// configure() on. The destructor tears down what is still up; the drivers' own destructors stop
// the table too.
//
// One owner thread (the recorder's) calls everything but the accessors' thread-safe members.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "daemon/config/bench_config.h"
#include "daemon/session/imu_sample_source.h"
#include "drivers/gpio_estop_guard.h"
#include "drivers/gpio_lines.h"
#include "drivers/stream_device.h"
#include "drivers/table_device.h"

namespace sweepbench::daemon {

// Builds a bench's devices, not yet configured. nullptr where the bench has no such device.
class DeviceFactory {
 public:
  virtual ~DeviceFactory() = default;
  virtual std::unique_ptr<drivers::TableDevice> make_table() = 0;
  virtual std::unique_ptr<drivers::AngleStreamDevice> make_adc() = 0;
  // The bench's IMU `index` (0 .. bench.imus.size() - 1, in config order).
  virtual std::unique_ptr<drivers::RateStreamDevice> make_imu(std::size_t index) = 0;
  virtual std::unique_ptr<drivers::GpioLines> make_gpio() = 0;
};

// Where drained samples go: each call hands a batch, oldest first; rates name their IMU by its
// index in bench.imus.
struct SampleSink {
  std::function<void(std::size_t imu, const drivers::RateSample*, std::size_t)> rates;
  std::function<void(const drivers::AngleSample*, std::size_t)> angles;
};

class BenchSession {
 public:
  struct Options {
    bool table = true;  // build the table (capture without a sweep leaves it alone)
    bool adc = true;    // build the reference ADC (when the bench has one)
    // The first IMU's output rate, for the settle's pace check (0: unknown, not checked); the
    // others' is their nominal_rate_hz (when given).
    double imu_rate_hz = 0.0;
  };

  BenchSession(const BenchConfig& bench, DeviceFactory& factory, Options options);
  ~BenchSession();
  BenchSession(const BenchSession&) = delete;
  BenchSession& operator=(const BenchSession&) = delete;

  // Configures the imus, adc, table, gpio in that order and wires the e-stop guard. Throws
  // std::runtime_error with the device's message; nothing has moved.
  void configure();
  // Activates gpio, the imus, adc, table. Throws std::runtime_error with the device's message.
  void activate();
  // One 50 ms window of the stream start: discards what arrives and says whether the streams
  // have settled. A source nobody read since the last run (a pty, a FIFO) hands over its backlog
  // in a burst on open, and a simulated one may catch up on what it could not write: recorded,
  // that is a clock step at the start of the stream. Settled after two windows in a row at no
  // more than 1.5x each stream's rate, at least kSettleMin after activate(); true also after
  // kSettleMax (then settle_timed_out()).
  bool settle_window();
  bool settle_timed_out() const { return settle_timed_out_; }
  static constexpr std::chrono::milliseconds kSettleMin{300};
  static constexpr std::chrono::milliseconds kSettleMax{3000};

  // Pops every ring into the sink (IMU samples carry their strobe times when strobed).
  void drain(const SampleSink& sink);
  // Reverse order: table (deactivate stops it), adc, imu, then every sample still held (the
  // strobe matcher's too) into the sink, then gpio. Idempotent; deactivation failures are
  // returned as messages (the devices are down either way).
  std::vector<std::string> teardown(const SampleSink& sink);

  drivers::TableDevice* table() { return table_.get(); }
  drivers::AngleStreamDevice* adc() { return adc_.get(); }
  drivers::RateStreamDevice& imu(std::size_t index = 0) { return *imus_.at(index); }
  std::size_t imu_count() const { return imus_.size(); }
  drivers::GpioLines* gpio() { return gpio_.get(); }
  const drivers::EstopGuard* estop() const { return estop_ ? &*estop_ : nullptr; }
  bool strobed() const { return strobed_; }
  // Handed to a sink by drain() and teardown(); discarded by the settle. IMU counts: of every
  // IMU together, or of IMU `index`.
  std::uint64_t imu_samples() const;
  std::uint64_t imu_samples(std::size_t index) const { return imus_stats_.at(index).handed; }
  std::uint64_t adc_samples() const { return adc_samples_; }
  std::uint64_t imu_discarded() const;
  std::uint64_t adc_discarded() const { return adc_discarded_; }

  // {"imu": {...}, "adc": {...}, "table": {...}, "gpio": {...}, "strobe": {...}, "estop": {...}}
  // for the devices this session has; with fixture positions "imu-<position>" for each IMU.
  nlohmann::json counters() const;

 private:
  // Counts into imus_stats_[].popped; returns the ADC samples popped.
  std::uint64_t pop(const SampleSink& sink, bool final);
  // Moves what pop() counted to handed (a sink got it) or discarded (the settle).
  void account(bool discarded);

  struct ImuStats {
    std::uint64_t popped = 0;  // since the last account()
    std::uint64_t handed = 0;
    std::uint64_t discarded = 0;
  };

  const BenchConfig& bench_;
  Options options_;
  std::vector<std::unique_ptr<drivers::RateStreamDevice>> imus_;
  std::unique_ptr<drivers::AngleStreamDevice> adc_;
  std::unique_ptr<drivers::TableDevice> table_;
  std::unique_ptr<drivers::GpioLines> gpio_;
  bool strobed_ = false;
  std::vector<ImuSampleSource> imu_sources_;  // one per IMU, from configure() on
  std::vector<ImuStats> imus_stats_;
  std::optional<drivers::EstopGuard> estop_;  // after gpio_ and table_: destroyed first
  bool active_ = false;
  std::chrono::steady_clock::time_point activated_at_;
  int quiet_windows_ = 0;
  bool settle_timed_out_ = false;
  std::vector<drivers::RateSample> rate_buf_;
  std::vector<drivers::AngleSample> angle_buf_;
  std::uint64_t adc_samples_ = 0;
  std::uint64_t adc_discarded_ = 0;
};

// {"name": value, ...} of a device's counters.
nlohmann::json counters_object(const std::vector<std::pair<std::string, std::uint64_t>>& c);

}  // namespace sweepbench::daemon
