// The IMU under test over a serial line (DESIGN.md "IMU rate output", serial): termios raw mode,
// the frame layout of config/imus/*.json decoded by ImuFrameDecoder, one capture thread
// ("imu-serial" in the thread table). Lifecycle, supervision and reopening: imu_stream_driver.h.
//
// configure() opens and sets up the port (so a wrong path or baud fails there, naming the
// path); activate() starts the thread. Each decoded frame becomes a RateSample whose host times
// are read just before and just after the read() that delivered the frame's last byte
// (t_kernel_ns and t_strobe_ns are -1: a tty gives no receive timestamps).
// Counters beyond the common ones: bad_crc, bad_length, garbage_bytes, counter_resets.
#pragma once

#include <string>

#include "drivers/imu_frame_codec.h"
#include "drivers/imu_stream_driver.h"

namespace sweepbench::drivers {

struct SerialPortOptions {
  std::string path;   // e.g. /dev/ttyUSB0, or benchsim's pty
  int baud = 921600;  // one of the termios rates (9600 .. 4000000)
  char parity = 'N';  // 'N', 'E' or 'O'
  int stop_bits = 1;  // 1 or 2
};

class ImuSerialDriver final : public ImuStreamDriver {
 public:
  enum SerialCounter : std::size_t {
    kBadCrc = kFirstTransportCounter,
    kBadLength,
    kGarbageBytes,
    kCounterResets,
  };

  // Throws std::invalid_argument for a baud rate termios does not know, a parity other than
  // N/E/O or stop bits other than 1/2 (naming the value).
  ImuSerialDriver(std::string name, SerialPortOptions port, ImuFrameLayout layout,
                  ImuStreamOptions options = {});
  ~ImuSerialDriver() override;

 private:
  DeviceStatus open_transport() override;
  void close_transport() override;
  int transport_fd() const override { return fd_; }
  IoStatus read_available() override;
  void reset_decoder() override;
  void publish_decoder_stats();

  SerialPortOptions port_;
  unsigned speed_;  // termios speed_t
  ImuFrameDecoder decoder_;
  ImuDecoderStats published_{};
  int fd_ = -1;
};

}  // namespace sweepbench::drivers
