// The table's angle feedback through a Linux IIO buffered-capture ADC (DESIGN.md "Angle
// feedback (ADC)"): a sysfs device directory and a device node (real: /sys/bus/iio/devices/
// iio:deviceN and /dev/iio:deviceN; in tests benchsim's directory and FIFO). One capture
// thread ("adc-iio") reads scans into an AngleSample ring.
//
// configure(): requires current_timestamp_clock "monotonic" (the one clock of sweepbench; any
//   other is an error naming the file) when the timestamp channel is used; enables the voltage
//   channel and in_timestamp in scan_elements/ (every other *_en is written 0 so the scan
//   layout is known), reads their *_type/*_index, sampling_frequency, in_<ch>_scale (mV/LSB)
//   and in_<ch>_offset (LSB; absent = 0) unless the options override them, sets
//   buffer/length. Every failure names the file.
// activate(): opens the device node, writes buffer/enable = 1, starts the thread.
// deactivate(): stops the thread, writes buffer/enable = 0, closes the node.
//
// Samples: angle_deg = ((raw + offset_lsb) * scale_mv_per_lsb / 1000 - feedback_offset_v)
//   * gain_deg_per_v;
// t_device_ns = the timestamp channel (or -1 without it); host times bracket the read().
// index counts scan slots since activate(), including those the kernel lost: a timestamp gap
// of k nominal periods (k >= 1.5 rounds to the nearest) advances index by k and counts k - 1
// overruns, so index stays a sample index for clock models.
// Counters: scans, overruns, short_reads (reads that ended inside a scan), read_errors,
// disconnects (EOF: the writer went away), ring_overruns (our ring full), timeouts.
#pragma once

#include <atomic>
#include <optional>
#include <string>
#include <thread>

#include "drivers/device.h"
#include "drivers/iio_scan.h"
#include "drivers/samples.h"
#include "drivers/spsc_ring.h"
#include "drivers/stream_device.h"

namespace sweepbench::drivers {

struct IioAdcOptions {
  std::string sysfs_dir;    // the device's directory (holds scan_elements/, buffer/)
  std::string device_path;  // the node scans are read from
  std::string channel = "voltage0";
  bool use_timestamp = true;
  double gain_deg_per_v = 1.0;             // the table's feedback gain
  double feedback_offset_v = 0.0;          // the feedback's calibrated offset at the input
  std::optional<double> scale_mv_per_lsb;  // override of in_<ch>_scale
  std::optional<double> offset_lsb;        // override of in_<ch>_offset
  int buffer_length_scans = 4096;
  std::size_t ring_capacity = 1 << 18;  // scans; 26 s at 10 kHz
  int stall_timeout_ms = 500;
};

class IioAdcDriver final : public AngleStreamDevice {
 public:
  enum Counter : std::size_t {
    kScans,
    kOverruns,
    kShortReads,
    kReadErrors,
    kDisconnects,
    kRingOverruns,
    kTimeouts,
  };

  explicit IioAdcDriver(std::string name, IioAdcOptions options);
  ~IioAdcDriver() override;

  std::string_view name() const override { return name_; }
  DeviceStatus configure() override;
  DeviceStatus activate() override;
  DeviceStatus deactivate() override;
  LifecycleState state() const override { return state_.load(); }
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override {
    return counters_.snapshot();
  }
  std::uint64_t counter(std::size_t index) const { return counters_.get(index); }

  SpscRing<AngleSample>& samples() override { return ring_; }
  IoStatus link_status() const { return link_status_.load(); }

  // Known after configure().
  double sampling_frequency_hz() const override { return sampling_frequency_hz_; }
  double scale_mv_per_lsb() const override { return scale_mv_per_lsb_; }
  double offset_lsb() const override { return offset_lsb_; }
  const IioScanLayout* layout() const { return layout_ ? &*layout_ : nullptr; }

 private:
  void run();
  void handle_scan(const std::uint8_t* scan, std::int64_t before, std::int64_t after);
  std::string attr_path(const std::string& rel) const;

  std::string name_;
  IioAdcOptions options_;
  Counters counters_;
  SpscRing<AngleSample> ring_;
  std::atomic<LifecycleState> state_{LifecycleState::unconfigured};
  std::atomic<IoStatus> link_status_{IoStatus::ok};
  std::atomic<bool> stopping_{false};
  std::thread thread_;
  std::optional<IioScanLayout> layout_;
  std::size_t voltage_value_ = 0;
  std::optional<std::size_t> timestamp_value_;
  double sampling_frequency_hz_ = 0.0;
  double scale_mv_per_lsb_ = 0.0;
  double offset_lsb_ = 0.0;
  int fd_ = -1;
  // Capture-thread state.
  std::uint64_t next_index_ = 0;
  std::int64_t last_timestamp_ns_ = -1;
};

}  // namespace sweepbench::drivers
