// The IMU under test over CAN (DESIGN.md "IMU rate output", CAN): frames from a CanTransport
// (SocketCAN or the SEQPACKET test socket), assembled into samples by CanSampleAssembler with
// the layout of config/imus/*-can.json; one capture thread ("imu-can"). Lifecycle, supervision
// and reopening: imu_stream_driver.h.
//
// A sample's host times bracket the receive of the frame that completed it; t_kernel_ns is
// that frame's kernel receive time (SO_TIMESTAMPNS, CLOCK_MONOTONIC) when the transport gives
// one, else -1.
// Counters beyond the common ones: unknown_ids, bad_dlc, non_data_frames, duplicate_frames,
// late_frames, incomplete_samples, counter_resets, bad_packets (not one can_frame),
// kernel_dropped_frames (frames SocketCAN dropped because this reader fell behind and its
// receive buffer was full, SO_RXQ_OVFL: the cause of the lost_samples they make, told apart
// from losses on the bus or in the IMU).
#pragma once

#include <memory>

#include "drivers/can_codec.h"
#include "drivers/can_transport.h"
#include "drivers/imu_stream_driver.h"

namespace sweepbench::drivers {

class ImuCanDriver final : public ImuStreamDriver {
 public:
  enum CanCounter : std::size_t {
    kUnknownIds = kFirstTransportCounter,
    kBadDlc,
    kNonDataFrames,
    kDuplicateFrames,
    kLateFrames,
    kIncompleteSamples,
    kCounterResets,
    kBadPackets,
    kKernelDroppedFrames,
  };

  ImuCanDriver(std::string name, std::unique_ptr<CanTransport> transport, CanImuLayout layout,
               ImuStreamOptions options = {});
  ~ImuCanDriver() override;

 private:
  DeviceStatus open_transport() override;
  void close_transport() override;
  std::string transport_name() const override { return transport_->describe(); }
  int transport_fd() const override { return transport_->fd(); }
  IoStatus read_available() override;
  // Frames carry kernel receive stamps (SocketCAN, and the seqpacket stand-in's): a read every
  // 4 ms loses nothing (the receive buffer holds seconds) and times nothing worse. At 2 kHz x 3
  // frames it is ~250 wake-ups a second (~1000 at 1 ms, up to 6000 with no wait); measured with 4
  // such IMUs, each on its bus, 1.7 % of a core per reader against 2.8 % at 1 ms (BENCHMARKS.md
  // "Several units: the capture budget").
  int default_read_wait_us() const override { return 4000; }
  void reset_decoder() override;
  void publish_assembler_stats();

  std::unique_ptr<CanTransport> transport_;
  CanSampleAssembler assembler_;
  CanAssemblerStats published_{};
  std::uint32_t published_kernel_dropped_ = 0;  // transport_->kernel_dropped() since open
};

}  // namespace sweepbench::drivers
