#include "drivers/imu_can_driver.h"

namespace sweepbench::drivers {

ImuCanDriver::ImuCanDriver(std::string name, std::unique_ptr<CanTransport> transport,
                           CanImuLayout layout, ImuStreamOptions options)
    : ImuStreamDriver(
          std::move(name), ThreadId::imu_can, options,
          {"unknown_ids", "bad_dlc", "non_data_frames", "duplicate_frames", "late_frames",
           "incomplete_samples", "counter_resets", "bad_packets", "kernel_dropped_frames"}),
      transport_(std::move(transport)),
      assembler_(std::move(layout)) {}

ImuCanDriver::~ImuCanDriver() {
  deactivate();
}

DeviceStatus ImuCanDriver::open_transport() {
  DeviceStatus s = transport_->open();
  published_kernel_dropped_ = 0;
  if (!s.ok) s.message = std::string(name()) + ": " + s.message;
  return s;
}

void ImuCanDriver::close_transport() {
  transport_->close();
}

void ImuCanDriver::reset_decoder() {
  assembler_.finish();
  publish_assembler_stats();
}

void ImuCanDriver::publish_assembler_stats() {
  const CanAssemblerStats& s = assembler_.stats();
  Counters& c = counters_ref();
  c.add(kFrames, s.frames_in - published_.frames_in);
  c.add(kUnknownIds, s.unknown_id - published_.unknown_id);
  c.add(kBadDlc, s.bad_dlc - published_.bad_dlc);
  c.add(kNonDataFrames, s.non_data_frames - published_.non_data_frames);
  c.add(kDuplicateFrames, s.duplicate_frames - published_.duplicate_frames);
  c.add(kLateFrames, s.late_frames - published_.late_frames);
  c.add(kIncompleteSamples, s.incomplete_samples - published_.incomplete_samples);
  c.add(kCounterResets, s.counter_resets - published_.counter_resets);
  published_ = s;
  const std::uint32_t dropped = transport_->kernel_dropped();
  c.add(kKernelDroppedFrames, static_cast<std::uint32_t>(dropped - published_kernel_dropped_));
  published_kernel_dropped_ = dropped;
}

IoStatus ImuCanDriver::read_available() {
  // Drain what is queued (bounded, so the stall watch and stop flag are looked at regularly).
  IoStatus result = IoStatus::would_block;
  for (int i = 0; i < 256; ++i) {
    ReceivedFrame got;
    const IoStatus io = transport_->receive(got);
    if (io == IoStatus::would_block) break;
    if (io == IoStatus::bad_data) {
      counters_ref().add(kBadPackets);
      continue;
    }
    if (io != IoStatus::ok) {
      result = io;
      break;
    }
    result = IoStatus::ok;
    note_frame();
    if (assembler_.push(got.frame)) {
      const DecodedImuSample& d = assembler_.sample();
      RateSample s;
      s.counter = d.counter_unwrapped;
      s.t_host_before_ns = got.t_read_before_ns;
      s.t_host_after_ns = got.t_read_after_ns;
      s.t_kernel_ns = got.t_kernel_ns;
      for (int k = 0; k < 3; ++k) s.rate_dps[k] = d.wire.rate_dps[k];
      s.status = d.wire.status;
      deliver(s, d.lost_before);
    }
  }
  publish_assembler_stats();
  return result;
}

}  // namespace sweepbench::drivers
