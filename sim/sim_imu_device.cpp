#include "sim/sim_imu_device.h"

#include <algorithm>

#include "drivers/threads.h"

namespace sweepbench::sim {

ImuUnit ImuUnit::single(const Scenario& scenario) {
  return {"",
          0,
          scenario.imu,
          scenario.imu_latency_s,
          scenario.imu_jitter_s,
          derive_seed(scenario.seed, 1),
          derive_seed(scenario.seed, 3)};
}

ImuUnit ImuUnit::position_of(const ImuPosition& p, int ordinal) {
  return {p.position, ordinal,  p.imu, p.latency_s, p.jitter_s, derive_seed(p.seed, 1),
          derive_seed(p.seed, 3)};
}

SimImuDevice::SimImuDevice(BenchWorld& world, const Scenario& scenario, SimImuSerial* serial,
                           SimImuCan* can, SimGpio* gpio)
    : SimImuDevice(world, ImuUnit::single(scenario), serial, can, gpio) {}

SimImuDevice::SimImuDevice(BenchWorld& world, ImuUnit unit, SimImuSerial* serial, SimImuCan* can,
                           SimGpio* gpio)
    : world_(world),
      unit_(std::move(unit)),
      imu_(unit_.spec, world.rate_signal(), unit_.noise_seed, 0.0),
      jitter_(unit_.jitter_seed),
      serial_(serial),
      can_(can),
      gpio_(gpio) {}

SimImuDevice::~SimImuDevice() { stop(); }

void SimImuDevice::start() {
  thread_ = std::thread([this] {
    (void)drivers::apply_thread_spec(drivers::ThreadId::sim_imu);
    run();
  });
}

void SimImuDevice::stop() {
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
}

void SimImuDevice::run() {
  const double out_period_s = 1.0 / imu_.output_rate_nominal_hz();
  const auto tick_ns = static_cast<std::int64_t>(std::min(1e-3, out_period_s) * 1e9);
  SteadyTicker ticker(tick_ns);
  const bool strobe = gpio_ != nullptr && gpio_->strobe_enabled();
  std::uint32_t mounting_serial = 0;
  while (!stopping_) {
    ticker.wait();
    const double now = world_.now_s();
    if (const BenchWorld::ImuMounting m = world_.imu_mounting(); m.serial != mounting_serial) {
      mounting_serial = m.serial;
      imu_.remount(m.axis, static_cast<double>(m.sign));
      ++remounts_;
    }
    imu_.advance_to(now, [&](const ImuOutputSample& s) {
      const double jitter = unit_.jitter_s * (2.0 * jitter_.uniform() - 1.0);
      queue_.push_back(Queued{s.host_time_s + unit_.latency_s + jitter, s});
      if (strobe) {
        gpio_->publish_edge("imu_strobe", "rising", world_.monotonic_ns(s.host_time_s),
                            static_cast<std::uint64_t>(s.index));
      }
      ++samples_;
    });
    if (can_ != nullptr) can_->poll_clients();
    const bool stalled = world_.imu_output_stalled(now, unit_.ordinal);
    while (!queue_.empty() && queue_.front().send_s <= now) {
      if (stalled) {
        ++stalled_frames_;
      } else {
        if (serial_ != nullptr) serial_->send(queue_.front().sample, now);
        if (can_ != nullptr) can_->send(queue_.front().sample, now);
      }
      queue_.pop_front();
    }
    lateness_ = ticker.lateness();
  }
}

}  // namespace sweepbench::sim
