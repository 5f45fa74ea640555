// The part every IMU rate driver shares, whatever the wire (serial frames, CAN frames): the
// lifecycle of drivers/device.h, one capture thread from the thread table, a RateSample ring,
// stream supervision (stall -> timeout, hang-up -> disconnected) and reopening with backoff.
// A transport-specific driver (imu_serial_driver.h, imu_can_driver.h) supplies how to open,
// wait on and read its file descriptor.
//
// Promises:
// - Samples come out of samples() in arrival order, each with counter (unwrapped), the host
//   CLOCK_MONOTONIC times read just before and just after the read that delivered it, and the
//   kernel receive time where the transport has one. A full ring drops the new sample and
//   counts it (counter "overruns"); the capture thread never blocks on the consumer.
// - link_status() is ok while frames arrive; timeout once no frame came for stall_timeout_ms;
//   disconnected when the transport hung up (EOF, EIO, ECONNRESET) or cannot be reopened.
//   Each change away from ok calls the on_stream_lost callback once (from the capture thread:
//   keep it short and thread-safe; the daemon stops the table there) and sets
//   stream_lost_events(); a return to ok is logged as a recovery.
// - After a hang-up the driver reopens with exponential backoff (reopen_min_ms doubling to
//   reopen_max_ms) until deactivate(); each successful reopen counts in "reconnects".
// - deactivate() joins the thread within about one poll interval (50 ms) plus a reopen attempt.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "drivers/device.h"
#include "drivers/monotonic_clock.h"
#include "drivers/samples.h"
#include "drivers/spsc_ring.h"
#include "drivers/stream_device.h"

namespace sweepbench::drivers {

struct ImuStreamOptions {
  std::size_t ring_capacity = 1 << 16;  // samples; 32 s at 2 kHz
  int stall_timeout_ms = 200;           // no frame for this long -> IoStatus::timeout
  int reopen_min_ms = 50;
  int reopen_max_ms = 2000;
  // How long the capture thread waits after a read that delivered data before it polls again,
  // us; -1: the transport's default (default_read_wait_us()). Waiting batches the wake-ups: at
  // 2 kHz, 1000 us after every read turns ~2000 wake-ups a second into ~1000 reads of a few
  // samples each.
  int read_wait_us = -1;
};

class ImuStreamDriver : public RateStreamDevice {
 public:
  // Counter indices (names in counter_names()).
  enum Counter : std::size_t {
    kFrames,       // transport frames received (serial: good frames; CAN: can_frames)
    kSamples,      // samples delivered into the ring
    kLostSamples,  // device counter gaps
    kOverruns,     // ring full: samples dropped on our side
    kReconnects,   // successful reopens after a hang-up
    kTimeouts,     // stall episodes (no frame for stall_timeout_ms)
    kDisconnects,  // hang-ups seen
    kReadErrors,   // read errors other than hang-ups
    kFirstTransportCounter
  };

  ~ImuStreamDriver() override;

  std::string_view name() const override { return name_; }
  DeviceStatus configure() override;
  DeviceStatus activate() override;
  DeviceStatus deactivate() override;
  LifecycleState state() const override { return state_.load(); }
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override {
    return counters_.snapshot();
  }
  std::uint64_t counter(std::size_t index) const { return counters_.get(index); }

  // The consumer side of the sample ring (one consumer thread).
  SpscRing<RateSample>& samples() override { return ring_; }
  IoStatus link_status() const { return link_status_.load(); }
  std::uint64_t stream_lost_events() const { return lost_events_.load(); }
  // Set before activate().
  void set_on_stream_lost(StreamLostCallback callback) override { on_lost_ = std::move(callback); }
  // The last warning of apply_thread_spec ("" if the spec applied).
  std::string thread_warning() const;
  // The wait after a read that delivered data, us: ImuStreamOptions::read_wait_us, or the
  // transport's default when that is -1.
  int read_wait_us() const {
    return options_.read_wait_us >= 0 ? options_.read_wait_us : default_read_wait_us();
  }

 protected:
  ImuStreamDriver(std::string name, ThreadId thread_id, ImuStreamOptions options,
                  std::vector<std::string> transport_counter_names);

  // Opens the transport; on failure returns a message naming it. Called from configure() and
  // from the capture thread when reopening.
  virtual DeviceStatus open_transport() = 0;
  virtual void close_transport() = 0;
  // What the transport is ("can0", a socket path) for messages; "" if nothing better.
  virtual std::string transport_name() const { return {}; }
  virtual int transport_fd() const = 0;
  // Reads what is available (the fd polled readable) and pushes decoded samples with
  // deliver(). Returns ok, would_block, disconnected or error.
  virtual IoStatus read_available() = 0;
  // Forget partial frames and the counter history after a reopen.
  virtual void reset_decoder() = 0;
  // ImuStreamOptions::read_wait_us when it is not given (us; 0: poll again at once).
  virtual int default_read_wait_us() const { return 0; }

  // For read_available(): puts one sample in the ring and notes that the stream is alive.
  void deliver(const RateSample& sample, std::uint32_t lost_before);
  // For read_available(): a transport frame arrived (keeps the stall watch quiet even when a
  // frame does not complete a sample).
  void note_frame() { last_frame_ns_ = monotonic_ns(); }
  Counters& counters_ref() { return counters_; }

 private:
  static std::vector<std::string> counter_names(std::vector<std::string> transport_names);
  void run();
  void set_link(IoStatus status, const std::string& message);
  bool reopen_with_backoff();

  std::string name_;
  ThreadId thread_id_;
  ImuStreamOptions options_;
  Counters counters_;
  SpscRing<RateSample> ring_;
  std::atomic<LifecycleState> state_{LifecycleState::unconfigured};
  std::atomic<IoStatus> link_status_{IoStatus::ok};
  std::atomic<std::uint64_t> lost_events_{0};
  std::atomic<bool> stopping_{false};
  std::thread thread_;
  StreamLostCallback on_lost_;
  std::int64_t last_frame_ns_ = 0;
  mutable std::mutex warning_mutex_;
  std::string thread_warning_;
};

}  // namespace sweepbench::drivers
