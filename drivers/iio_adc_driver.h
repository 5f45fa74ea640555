// The table's angle feedback through a Linux IIO buffered-capture ADC (DESIGN.md "Angle
// feedback (ADC)"; docs/timing.md "The reference's time"): a sysfs device directory and a
// device node (real: /sys/bus/iio/devices/iio:deviceN and /dev/iio:deviceN; in tests
// benchsim's directory and FIFO). One capture thread ("adc-iio") reads scans into an
// AngleSample ring.
//
// configure(), every failure naming the file:
//   1. writes buffer/enable = 0 (channels and length only change while the buffer is off);
//   2. the timestamp channel (options.timestamp): automatic = used when scan_elements/
//      in_timestamp_en exists, required = an error without it, off = never used. When used,
//      current_timestamp_clock must read "monotonic" (the one clock of sweepbench);
//   3. enables what the run needs and nothing else: in_<channel>_en = 1, in_timestamp_en = 1
//      when used, every other scan_elements/*_en = 0, each read back, so the scan layout is
//      known; reads their *_index and *_type (drivers/iio_scan.h: storage bits, shift,
//      endianness, natural alignment; a voltage channel with a repeat is refused);
//   4. the sampling frequency from the first of the kernel's names that exists:
//      in_<channel>_sampling_frequency, in_<type>_sampling_frequency, sampling_frequency
//      (<type>: the channel without its index, "voltage"); likewise in_<channel>_scale then
//      in_<type>_scale (mV/LSB) and in_<channel>_offset then in_<type>_offset (LSB, absent = 0),
//      unless the options override them;
//   5. buffer/length = buffer_length_scans (the kernel buffer, in scans: it must hold what
//      arrives between two reads of the capture thread, which wakes at least every 50 ms).
// activate(): opens the device node, writes buffer/enable = 1, starts the thread.
// deactivate(): stops the thread, writes buffer/enable = 0, closes the node.
//
// Samples: angle_deg = ((raw + offset_lsb) * scale_mv_per_lsb / 1000 - feedback_offset_v)
//   * gain_deg_per_v;
// t_device_ns = the timestamp channel, or -1 without it: the analysis then times the scans by
// their read times and their count (index), a one-sided clock fit (docs/timing.md); host times
// bracket the read() that delivered the scan.
// index counts scan slots since activate(). With a timestamp channel it includes those the
// kernel lost: a timestamp gap of k nominal periods (k >= 1.5 rounds to the nearest) advances
// index by k and counts k - 1 overruns, so index stays a sample index for clock models.
// Without one, lost scans cannot be seen and index counts the scans read.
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

// Whether the ADC is timed by its timestamp channel (configure() step 2).
enum class IioTimestampMode { automatic, required, off };

struct IioAdcOptions {
  std::string sysfs_dir;    // the device's directory (holds scan_elements/, buffer/)
  std::string device_path;  // the node scans are read from
  std::string channel = "voltage0";
  IioTimestampMode timestamp = IioTimestampMode::automatic;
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
  // Whether scans carry the timestamp channel (else t_device_ns is -1).
  bool uses_timestamp() const { return uses_timestamp_; }
  // The file the sampling frequency was read from ("sampling_frequency",
  // "in_voltage_sampling_frequency", ...), relative to sysfs_dir.
  const std::string& sampling_frequency_attr() const { return sampling_frequency_attr_; }

 private:
  void run();
  void handle_scan(const std::uint8_t* scan, std::int64_t before, std::int64_t after);
  std::string attr_path(const std::string& rel) const;
  // The first of `names` (relative to sysfs_dir) that can be read; `used` says which.
  std::optional<std::string> first_attr(const std::vector<std::string>& names,
                                        std::string& used) const;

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
  std::string sampling_frequency_attr_;
  bool uses_timestamp_ = false;
  double scale_mv_per_lsb_ = 0.0;
  double offset_lsb_ = 0.0;
  int fd_ = -1;
  // Capture-thread state.
  std::uint64_t next_index_ = 0;
  std::int64_t last_timestamp_ns_ = -1;
};

}  // namespace sweepbench::drivers
