// The angle-feedback ADC as a Linux IIO buffered-capture device: a sysfs-like directory and a
// FIFO standing in for /dev/iio:deviceN (DESIGN.md "Angle feedback (ADC)").
//
//   <dir>/name                          "benchsim-adc"
//   <dir>/sampling_frequency            nominal rate, Hz (or in_voltage_sampling_frequency or
//                                       in_voltage0_sampling_frequency: transports.iio
//                                       .sampling_frequency_attr)
//   <dir>/in_voltage0_scale             mV per LSB (or in_voltage_scale: .scale_attr);
//   <dir>/in_voltage0_offset            0 (raw units)
//   <dir>/current_timestamp_clock       "monotonic"
//   <dir>/scan_elements/in_voltage0_{en,type,index}   index 0, type .voltage_type, default
//                                                     le:s16/16>>0 (bits <= 16) or
//                                                     le:s<bits>/32>>0
//   <dir>/scan_elements/in_voltage<k>_{en,type,index} k = 1...extra_channels, index k,
//                                                     le:s16/16>>0, enabled at power-on
//   <dir>/scan_elements/in_timestamp_{en,type,index}  le:s64/64>>0, ns of CLOCK_MONOTONIC,
//                                                     last index (absent: .timestamp false)
//   <dir>/buffer/enable, <dir>/buffer/length          written by the client
//   <fifo>                               binary scans (drivers/iio_scan.h layout) of the
//                                        channels enabled at the 0 -> 1 edge of buffer/enable
//
// The ADC samples from power-on (world t = 0) on its own clock, the reference channel of the
// scenario (angle through the ADC). While buffer/enable is 1 (re-read every 10 ms; the enabled
// channels are latched at the 0 -> 1 edge) scans go to a buffer of buffer/length scans that is
// written to the FIFO without blocking; when the buffer is full new scans are lost, as in the
// kernel's kfifo, and counted (overrun). faults.adc.overrun_at_s loses the scans sampled in
// [overrun_at_s, overrun_at_s + overrun_s) the same way. A reader that closes the FIFO loses
// what was buffered; the next one starts fresh.
#pragma once

#include <atomic>
#include <cstdint>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "drivers/iio_scan.h"
#include "sim/bench_world.h"
#include "sim/noise.h"
#include "sim/scenario.h"
#include "sim/scenario_devices.h"

namespace sweepbench::sim {

class SimIioDevice {
 public:
  struct Stats {
    std::uint64_t scans_sampled = 0;
    std::uint64_t scans_written = 0;
    std::uint64_t scans_overrun = 0;
  };

  // Creates `dir` (sysfs-like tree) and the FIFO `device_path`. Throws std::runtime_error
  // naming the path. The scenario's reference must be an angle with an ADC.
  SimIioDevice(BenchWorld& world, const Scenario& scenario, const DeviceScenario& devices,
               std::string dir, std::string device_path);
  ~SimIioDevice();
  SimIioDevice(const SimIioDevice&) = delete;
  SimIioDevice& operator=(const SimIioDevice&) = delete;

  const std::string& dir() const { return dir_; }
  const std::string& device_path() const { return device_path_; }
  void start();
  void stop();
  const SteadyTicker::Lateness& lateness() const { return lateness_; }
  Stats stats() const;

 private:
  void run();
  std::string read_attr(const std::string& rel) const;
  void write_attr(const std::string& rel, const std::string& value) const;
  bool enable_edge();

  BenchWorld& world_;
  const Scenario& scenario_;
  AdcFaults faults_;
  std::string dir_;
  std::string device_path_;
  drivers::IioScanType voltage_type_;
  NoiseGenerator noise_;
  RandomSource adc_noise_;
  std::int64_t next_k_ = 0;

  static constexpr int kMaxExtraChannels = 8;  // scenario_devices.cpp allows 0..8
  bool enabled_ = false;
  bool with_voltage_ = true;
  bool with_timestamp_ = true;
  bool with_timestamp_channel_ = true;  // the device has in_timestamp at all
  int extra_channels_ = 0;
  int extras_enabled_ = 0;
  std::optional<drivers::IioScanLayout> layout_;
  std::size_t capacity_scans_ = 4096;
  std::vector<std::uint8_t> pending_;  // buffered scans not yet in the FIFO
  int fifo_fd_ = -1;

  std::thread thread_;
  std::atomic<bool> stopping_{false};
  std::atomic<std::uint64_t> sampled_{0}, written_{0}, overrun_{0};
  SteadyTicker::Lateness lateness_;
};

}  // namespace sweepbench::sim
