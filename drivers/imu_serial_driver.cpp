#include "drivers/imu_serial_driver.h"

#include <fcntl.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace sweepbench::drivers {

namespace {

speed_t termios_speed(int baud) {
  switch (baud) {
    case 9600:
      return B9600;
    case 19200:
      return B19200;
    case 38400:
      return B38400;
    case 57600:
      return B57600;
    case 115200:
      return B115200;
    case 230400:
      return B230400;
    case 460800:
      return B460800;
    case 500000:
      return B500000;
    case 921600:
      return B921600;
    case 1000000:
      return B1000000;
    case 1500000:
      return B1500000;
    case 2000000:
      return B2000000;
    case 3000000:
      return B3000000;
    case 4000000:
      return B4000000;
    default:
      throw std::invalid_argument("serial: baud " + std::to_string(baud) +
                                  " is not a termios rate (9600 .. 4000000)");
  }
}

}  // namespace

ImuSerialDriver::ImuSerialDriver(std::string name, SerialPortOptions port, ImuFrameLayout layout,
                                 ImuStreamOptions options)
    : ImuStreamDriver(std::move(name), ThreadId::imu_serial, options,
                      {"bad_crc", "bad_length", "garbage_bytes", "counter_resets"}),
      port_(std::move(port)),
      speed_(termios_speed(port_.baud)),
      decoder_(std::move(layout)) {
  if (port_.parity != 'N' && port_.parity != 'E' && port_.parity != 'O')
    throw std::invalid_argument(std::string("serial: parity '") + port_.parity +
                                "' is not N, E or O");
  if (port_.stop_bits != 1 && port_.stop_bits != 2)
    throw std::invalid_argument("serial: stop bits " + std::to_string(port_.stop_bits) +
                                " is not 1 or 2");
}

ImuSerialDriver::~ImuSerialDriver() {
  deactivate();
}

DeviceStatus ImuSerialDriver::open_transport() {
  close_transport();
  // O_NONBLOCK: the thread waits in poll(), never in read(), so deactivate() is prompt.
  const int fd = ::open(port_.path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0)
    return DeviceStatus::failure(std::string(name()) + ": serial " + port_.path + ": " +
                                 std::strerror(errno));
  termios tio{};
  if (tcgetattr(fd, &tio) != 0) {
    const int err = errno;
    ::close(fd);
    return DeviceStatus::failure(std::string(name()) + ": serial " + port_.path +
                                 ": not a terminal: " + std::strerror(err));
  }
  cfmakeraw(&tio);
  cfsetispeed(&tio, speed_);
  cfsetospeed(&tio, speed_);
  tio.c_cflag |= CLOCAL | CREAD;
  tio.c_cflag &= ~static_cast<tcflag_t>(PARENB | PARODD | CSTOPB);
  if (port_.parity != 'N') tio.c_cflag |= PARENB;
  if (port_.parity == 'O') tio.c_cflag |= PARODD;
  if (port_.stop_bits == 2) tio.c_cflag |= CSTOPB;
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  if (tcsetattr(fd, TCSANOW, &tio) != 0) {
    const int err = errno;
    ::close(fd);
    return DeviceStatus::failure(std::string(name()) + ": serial " + port_.path +
                                 ": cannot set raw mode: " + std::strerror(err));
  }
  // Bytes queued before we opened belong to no capture of ours (and would carry stale times).
  tcflush(fd, TCIFLUSH);
  fd_ = fd;
  return DeviceStatus::success();
}

void ImuSerialDriver::close_transport() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

void ImuSerialDriver::reset_decoder() {
  decoder_.reset();
}

void ImuSerialDriver::publish_decoder_stats() {
  const ImuDecoderStats& s = decoder_.stats();
  Counters& c = counters_ref();
  c.add(kFrames, s.frames_ok - published_.frames_ok);
  c.add(kBadCrc, s.bad_crc - published_.bad_crc);
  c.add(kBadLength, s.bad_length - published_.bad_length);
  c.add(kGarbageBytes, s.garbage_bytes - published_.garbage_bytes);
  c.add(kCounterResets, s.counter_resets - published_.counter_resets);
  published_ = s;
}

IoStatus ImuSerialDriver::read_available() {
  std::uint8_t buffer[4096];
  const std::int64_t before = monotonic_ns();
  const ssize_t n = ::read(fd_, buffer, sizeof buffer);
  const std::int64_t after = monotonic_ns();
  if (n == 0) return IoStatus::disconnected;  // EOF: the other end is gone
  if (n < 0) {
    if (errno == EAGAIN || errno == EINTR) return IoStatus::would_block;
    // A pty whose master closed reads EIO; a USB adapter pulled out reads ENODEV/EIO.
    if (errno == EIO || errno == ENODEV || errno == ENXIO) return IoStatus::disconnected;
    return IoStatus::error;
  }
  bool any = false;
  decoder_.push(buffer, static_cast<std::size_t>(n), [&](const DecodedImuSample& d) {
    RateSample s;
    s.counter = d.counter_unwrapped;
    s.t_host_before_ns = before;
    s.t_host_after_ns = after;
    for (int i = 0; i < 3; ++i) s.rate_dps[i] = d.wire.rate_dps[i];
    s.status = d.wire.status;
    deliver(s, d.lost_before);
    any = true;
  });
  if (any) note_frame();
  publish_decoder_stats();
  return IoStatus::ok;
}

}  // namespace sweepbench::drivers
