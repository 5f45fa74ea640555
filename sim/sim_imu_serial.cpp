#include "sim/sim_imu_serial.h"

#include <fcntl.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

namespace sweepbench::sim {

SimImuSerial::SimImuSerial(drivers::ImuFrameLayout layout, ImuStreamFaults faults,
                           std::uint64_t seed)
    : layout_(std::move(layout)), faults_(faults), random_(seed) {
  master_fd_ = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
  if (master_fd_ < 0 || grantpt(master_fd_) != 0 || unlockpt(master_fd_) != 0)
    throw std::runtime_error(std::string("imu serial: cannot create a pty: ") +
                             std::strerror(errno));
  slave_path_ = ptsname(master_fd_);
  slave_fd_ = open(slave_path_.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK);
  if (slave_fd_ < 0)
    throw std::runtime_error("imu serial: cannot open " + slave_path_ + ": " +
                             std::strerror(errno));
  // Raw 8-bit line: no echo, no CR/LF translation, so binary frames pass untouched.
  termios tio{};
  tcgetattr(slave_fd_, &tio);
  cfmakeraw(&tio);
  cfsetspeed(&tio, B921600);
  tcsetattr(slave_fd_, TCSANOW, &tio);
  buffer_.resize(layout_.frame_bytes() + 256);
}

SimImuSerial::~SimImuSerial() {
  if (slave_fd_ >= 0) close(slave_fd_);
  if (master_fd_ >= 0) close(master_fd_);
}

void SimImuSerial::send(const ImuOutputSample& sample, double now_s) {
  if (master_fd_ < 0) return;
  if (now_s >= faults_.close_at_s) {
    close(slave_fd_);
    close(master_fd_);
    slave_fd_ = master_fd_ = -1;
    return;
  }
  const std::uint64_t n = static_cast<std::uint64_t>(sample.index) + 1;
  if (now_s >= faults_.stall_at_s && now_s < faults_.stall_at_s + faults_.stall_s) {
    ++stats_.frames_stalled;
    return;
  }
  if (faults_.drop_every_n != 0 && n % faults_.drop_every_n == 0) {
    ++stats_.frames_dropped_by_fault;
    return;
  }
  std::size_t size = 0;
  if (faults_.garbage_every_n != 0 && n % faults_.garbage_every_n == 0) {
    const std::uint8_t sync0 = layout_.sync().front();
    for (int i = 0; i < faults_.garbage_bytes; ++i) {
      auto b = static_cast<std::uint8_t>(random_.uniform() * 256.0);
      if (b == sync0) b = static_cast<std::uint8_t>(b ^ 0x01);  // never a frame start
      buffer_[size++] = b;
    }
  }
  drivers::ImuFrameFields fields;
  fields.counter = sample.counter;
  for (int a = 0; a < 3; ++a) fields.rate_dps[a] = sample.rate_dps[a];
  drivers::encode_into(layout_, fields, buffer_.data() + size);
  if (faults_.corrupt_every_n != 0 && n % faults_.corrupt_every_n == 0) {
    // Flip a byte after the sync (so the decoder finds the frame and rejects its CRC).
    const std::size_t at = size + layout_.sync().size() + 2;
    buffer_[at] = static_cast<std::uint8_t>(buffer_[at] ^ 0x5A);
    ++stats_.frames_corrupted;
  }
  const std::size_t garbage = size;
  size += layout_.frame_bytes();
  const ssize_t w = write(master_fd_, buffer_.data(), size);
  if (w == static_cast<ssize_t>(size)) {
    ++stats_.frames_sent;
    stats_.garbage_bytes += garbage;
  } else {
    // A partial write leaves a cut frame on the line, like an overrun UART; the decoder
    // resynchronises on the next one.
    ++stats_.frames_lost_full;
  }
}

}  // namespace sweepbench::sim
