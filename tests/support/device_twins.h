// In-process twins of a bench's devices (as ros2_control's mock components stand in for
// hardware): a table, an IMU rate stream, a reference ADC and GPIO lines behind the same
// interfaces the daemon's drivers implement (drivers/table_device.h, drivers/stream_device.h,
// drivers/gpio_lines.h), built by TwinFactory for a BenchSession or a RunController. They let
// the run state machine and its abort paths be tested in milliseconds, with no benchsim
// process; the end-to-end tests (tests/e2e/) keep the real drivers and protocols.
//
// Physics (TwinMotion): the table runs the commanded sweep exactly in CLOCK_MONOTONIC time:
// pre-roll at f_start, the log (or linear) sweep, post-roll at f_end; the amplitude in deg/s
// (or deg), angle = a(t) sin(phi(t)). A stop ramps the motion down linearly over ramp_s; an
// e-stop ends it at once. The ADC twin samples the angle, the IMU twin the exact rate (d angle
// / dt) on its sensitive axis: an ideal unit (0 dB, 0 deg), time-stamped with the true instants.
//
// Faults to inject, each from the test's thread (standing in for a driver thread):
// TwinTable::inject_fault (the table reports fault), trigger_abort (the driver's heartbeat or
// link abort), TwinImu::lose_stream (stream lost), TwinGpio::press_estop, and
// TwinFactory::fail_configure (a device whose configure() fails).
#pragma once

#include <array>
#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "daemon/session/bench_session.h"
#include "drivers/gpio_lines.h"
#include "drivers/stream_device.h"
#include "drivers/table_device.h"

namespace sweepbench::testing {

class TwinMotion {
 public:
  static constexpr double kRampS = 0.1;
  void start(const drivers::SweepCommand& sweep, std::int64_t t_ns);
  void stop(std::int64_t t_ns, bool immediate);
  double angle_deg(std::int64_t t_ns) const;
  double rate_dps(std::int64_t t_ns) const;
  // Started and not yet at rest (ramping down counts as moving).
  bool moving(std::int64_t t_ns) const;
  // The sweep ran to its end (not stopped before).
  bool completed(std::int64_t t_ns) const;
  double current_freq_hz(std::int64_t t_ns) const;

  // Commands every table twin received (the self-check's and each step's).
  std::atomic<std::uint64_t> stop_commands{0};
  std::atomic<std::uint64_t> estop_commands{0};
  std::atomic<std::uint64_t> sweeps_started{0};

 private:
  struct State {
    double phi = 0;  // rad
    double f_hz = 0;
    double df_hz_s = 0;  // d f / dt
    double gain = 0;     // the stop ramp (1 until stopped, 0 at rest)
    double dgain_s = 0;  // its derivative, 1/s
  };
  // The motion at t_ns (mutex_ held).
  State at(std::int64_t t_ns) const;
  double total_s() const;
  mutable std::mutex mutex_;
  bool started_ = false;
  drivers::SweepCommand sweep_;
  std::int64_t start_ns_ = 0;
  std::int64_t stop_ns_ = -1;
  double ramp_s_ = kRampS;
};

class TwinTable final : public drivers::TableDevice {
 public:
  TwinTable(std::shared_ptr<TwinMotion> motion, drivers::MotionLimits limits, std::string fail);
  std::string_view name() const override { return "table-twin"; }
  drivers::DeviceStatus configure() override;
  drivers::DeviceStatus activate() override;
  drivers::DeviceStatus deactivate() override;
  drivers::LifecycleState state() const override { return lifecycle_.load(); }
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override;
  void set_abort_callback(AbortCallback callback) override { abort_ = std::move(callback); }
  void set_io_event_callback(IoEventCallback callback) override { io_ = std::move(callback); }
  drivers::IoStatus read_status(drivers::TableSnapshot& out) override;
  drivers::TableSnapshot snapshot() const override;
  drivers::DeviceStatus start_sweep(const drivers::SweepCommand& sweep) override;
  drivers::DeviceStatus stop() override;
  drivers::DeviceStatus estop() override;
  drivers::DeviceStatus reset_fault() override;
  drivers::MotionLimits effective_limits() const override { return limits_; }

  // Injections (any thread).
  void inject_fault(std::uint16_t fault_code);
  void trigger_abort(const std::string& reason);

  std::uint64_t stops() const { return stops_.load(); }

 private:
  std::shared_ptr<TwinMotion> motion_;
  drivers::MotionLimits limits_;
  std::string fail_;
  std::atomic<drivers::LifecycleState> lifecycle_{drivers::LifecycleState::unconfigured};
  AbortCallback abort_;
  IoEventCallback io_;
  std::atomic<bool> estopped_{false};
  std::atomic<std::uint16_t> fault_code_{0};
  std::atomic<std::uint64_t> stops_{0};
};

// A stream's capture thread: samples at rate_hz from activate() on, generated up to "now" every
// 2 ms into the ring.
template <typename Sample, typename Base>
class TwinStream : public Base {
 public:
  TwinStream(std::string name, std::shared_ptr<TwinMotion> motion, double rate_hz,
             std::string fail);
  ~TwinStream() override;
  std::string_view name() const override { return name_; }
  drivers::DeviceStatus configure() override;
  drivers::DeviceStatus activate() override;
  drivers::DeviceStatus deactivate() override;
  drivers::LifecycleState state() const override { return lifecycle_.load(); }
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override;
  drivers::SpscRing<Sample>& samples() override { return ring_; }

 protected:
  virtual Sample make(std::uint64_t index, std::int64_t t_ns) const = 0;
  // False: the stream is (no longer) producing.
  virtual bool producing() const { return true; }

  std::string name_;
  std::shared_ptr<TwinMotion> motion_;
  double rate_hz_;

 private:
  void run();
  std::string fail_;
  std::atomic<drivers::LifecycleState> lifecycle_{drivers::LifecycleState::unconfigured};
  drivers::SpscRing<Sample> ring_{1 << 16};
  std::atomic<bool> stopping_{false};
  std::atomic<std::uint64_t> produced_{0}, overruns_{0};
  std::thread thread_;
};

class TwinImu final : public TwinStream<drivers::RateSample, drivers::RateStreamDevice> {
 public:
  TwinImu(std::shared_ptr<TwinMotion> motion, double rate_hz, int axis, std::string fail);
  void set_on_stream_lost(drivers::StreamLostCallback callback) override {
    on_lost_ = std::move(callback);
  }
  // The stream stops; the callback is told from this thread (a capture thread's stand-in).
  void lose_stream();

 private:
  drivers::RateSample make(std::uint64_t index, std::int64_t t_ns) const override;
  bool producing() const override { return !lost_.load(); }
  int axis_;
  drivers::StreamLostCallback on_lost_;
  std::atomic<bool> lost_{false};
};

class TwinAdc final : public TwinStream<drivers::AngleSample, drivers::AngleStreamDevice> {
 public:
  TwinAdc(std::shared_ptr<TwinMotion> motion, double rate_hz, std::string fail);
  double sampling_frequency_hz() const override { return rate_hz_; }
  double scale_mv_per_lsb() const override { return 1.0; }
  double offset_lsb() const override { return 0.0; }

 private:
  drivers::AngleSample make(std::uint64_t index, std::int64_t t_ns) const override;
};

class TwinGpio final : public drivers::GpioLines {
 public:
  explicit TwinGpio(std::string fail);
  ~TwinGpio() override;
  std::string_view name() const override { return "gpio-twin"; }
  drivers::DeviceStatus configure() override;
  drivers::DeviceStatus deactivate() override;
  drivers::DeviceStatus set_table_enable(bool on) override;
  // An asserting e-stop edge, delivered on the twin's event thread within ~5 ms.
  void press_estop();

 private:
  void run() override;
  std::string fail_;
  std::atomic<int> pending_estops_{0};
};

// Builds the twins, keeps pointers to the latest of each kind for the test to act on. One
// TwinMotion is shared by every twin: the streams see the table's motion.
class TwinFactory final : public daemon::DeviceFactory {
 public:
  struct Options {
    double imu_rate_hz = 1000.0;
    double adc_rate_hz = 2000.0;
    int imu_axis = 0;
    drivers::MotionLimits limits{90.0, 500.0, 50000.0, 200.0};
    bool gpio = true;
  };
  TwinFactory() : TwinFactory(Options{}) {}
  explicit TwinFactory(Options options);

  std::unique_ptr<drivers::TableDevice> make_table() override;
  std::unique_ptr<drivers::AngleStreamDevice> make_adc() override;
  std::unique_ptr<drivers::RateStreamDevice> make_imu(std::size_t index) override;
  std::unique_ptr<drivers::GpioLines> make_gpio() override;

  // The next device of that name ("table", "adc", "imu", "gpio") fails configure() with
  // `message`.
  void fail_configure(const std::string& device, const std::string& message);

  // The latest of each (nullptr before one was made). Valid while the session that owns it is.
  TwinTable* table() const { return table_.load(); }
  // The IMU made for bench index `index` (a bench's imus: one twin each, same motion).
  TwinImu* imu(std::size_t index = 0) const { return index < 8 ? imus_[index].load() : nullptr; }
  TwinAdc* adc() const { return adc_.load(); }
  TwinGpio* gpio() const { return gpio_.load(); }
  TwinMotion& motion() { return *motion_; }

 private:
  std::string take_failure(const std::string& device);
  Options options_;
  std::shared_ptr<TwinMotion> motion_ = std::make_shared<TwinMotion>();
  std::mutex mutex_;
  std::vector<std::pair<std::string, std::string>> failures_;
  std::atomic<TwinTable*> table_{nullptr};
  std::array<std::atomic<TwinImu*>, 8> imus_{};
  std::atomic<TwinAdc*> adc_{nullptr};
  std::atomic<TwinGpio*> gpio_{nullptr};
};

// A bench config for twins: every device present (gpio with an e-stop, no strobe), data_dir as
// given, no latencies.
daemon::BenchConfig twin_bench(const std::string& data_dir, bool gpio = true);

}  // namespace sweepbench::testing
