// The IMU's serial output on a pseudo-terminal (posix_openpt): clients open slave_path() as
// they would /dev/ttyUSB0. Frames are encoded with the drivers' codec (the layout from
// config/imus/ or the DESIGN.md default) and written without blocking: when nobody reads and
// the pty's queue is full, frames are lost (counted), as bytes are on a real UART.
//
// Faults (faults.imu_serial, frame n = output index + 1): every drop_every_n-th frame is not
// sent; every corrupt_every_n-th has one payload byte flipped (its CRC fails); every
// garbage_every_n-th is preceded by garbage_bytes bytes that contain no sync byte; nothing is
// sent during [stall_at_s, stall_at_s + stall_s); at close_at_s the pty is closed for good
// (readers get EOF/EIO).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "drivers/imu_frame_codec.h"
#include "sim/imu_model.h"
#include "sim/noise.h"
#include "sim/scenario_devices.h"

namespace sweepbench::sim {

class SimImuSerial {
 public:
  struct Stats {
    std::uint64_t frames_sent = 0;
    std::uint64_t frames_dropped_by_fault = 0;
    std::uint64_t frames_corrupted = 0;
    std::uint64_t garbage_bytes = 0;
    std::uint64_t frames_lost_full = 0;  // the pty queue was full
    std::uint64_t frames_stalled = 0;
  };

  // Throws std::runtime_error if no pty can be created.
  SimImuSerial(drivers::ImuFrameLayout layout, ImuStreamFaults faults, std::uint64_t seed);
  ~SimImuSerial();
  SimImuSerial(const SimImuSerial&) = delete;
  SimImuSerial& operator=(const SimImuSerial&) = delete;

  const std::string& slave_path() const { return slave_path_; }
  // Sends the frame of `sample` at world time now_s (the IMU worker's thread only).
  void send(const ImuOutputSample& sample, double now_s);
  const Stats& stats() const { return stats_; }

 private:
  drivers::ImuFrameLayout layout_;
  ImuStreamFaults faults_;
  RandomSource random_;
  int master_fd_ = -1;
  int slave_fd_ = -1;  // kept open so the pty survives readers coming and going
  std::string slave_path_;
  std::vector<std::uint8_t> buffer_;
  Stats stats_;
};

}  // namespace sweepbench::sim
