// Where classic CAN frames come from (DESIGN.md "IMU rate output", CAN): a file descriptor
// that yields `struct can_frame`. Two implementations behind one interface, chosen by config:
//   socketcan  a SocketCAN raw socket (PF_CAN, SOCK_RAW, CAN_RAW) bound to an interface such
//              as can0, with SO_TIMESTAMPNS kernel receive timestamps;
//   seqpacket  an AF_UNIX SOCK_SEQPACKET socket carrying one 16-byte can_frame per packet
//              (benchsim's test transport; this machine's kernel has no CAN). It asks for
//              SO_TIMESTAMPNS too: AF_UNIX stamps the packet when it is sent, so the same
//              cmsg path is exercised in tests.
// Kernel timestamps are CLOCK_REALTIME; receive() converts them to CLOCK_MONOTONIC (the one
// clock of sweepbench) with the realtime - monotonic offset read next to the call.
#pragma once

#include <linux/can.h>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "drivers/device.h"

namespace sweepbench::drivers {

struct CanTransportOptions {
  enum class Kind { socketcan, seqpacket };
  Kind kind = Kind::socketcan;
  std::string interface;    // socketcan: e.g. "can0"
  std::string socket_path;  // seqpacket: benchsim's imu_can_socket
  // socketcan: the kernel passes only data frames with these ids (CAN_EFF_FLAG set for an
  // extended id; CAN_RAW_FILTER), so a busy bus costs the reader nothing; empty: every frame.
  // Error frames (CAN_ERR_FLAG: bus-off, controller and protocol errors) are always asked for
  // (CAN_RAW_ERR_FILTER) and come out as frames with CAN_ERR_FLAG set. (The seqpacket stand-in
  // delivers what benchsim sends; the driver drops unknown ids itself either way.)
  std::vector<canid_t> accept_ids;
};

// One received frame and its times (CLOCK_MONOTONIC ns): the kernel's receive stamp (-1 when
// none), and the host clock read just before and after the receive call that delivered it
// (frames come in batches: every frame of one batch has the same two).
struct ReceivedFrame {
  can_frame frame{};
  std::int64_t t_kernel_ns = -1;
  std::int64_t t_read_before_ns = 0;
  std::int64_t t_read_after_ns = 0;
};

class CanTransport {
 public:
  virtual ~CanTransport() = default;
  // "can0" or the socket path: what error messages name.
  virtual const std::string& describe() const = 0;
  // Opens (or reopens) the transport. Failure messages name the interface or path, e.g.
  // "can: interface can0: No such device".
  virtual DeviceStatus open() = 0;
  virtual void close() = 0;
  // Non-negative while open (for poll()).
  virtual int fd() const = 0;
  // Hands out one frame without blocking, from a batch read with one recvmmsg (up to 32 frames
  // of what is queued). Returns ok, would_block, disconnected (peer hung up / interface gone;
  // after the frames received before it), bad_data (a packet that is not one can_frame;
  // skipped) or error.
  virtual IoStatus receive(ReceivedFrame& out) = 0;
  // Frames the kernel dropped because this socket's receive buffer was full (the reader fell
  // behind), cumulative since open() and wrapping at 2^32: SocketCAN's SO_RXQ_OVFL, as of the last
  // frame received; always 0 for the seqpacket stand-in (a full AF_UNIX socket refuses the sender
  // instead, which benchsim counts).
  virtual std::uint32_t kernel_dropped() const = 0;
};

// Does not open anything yet; open() does.
std::unique_ptr<CanTransport> make_can_transport(const CanTransportOptions& options);

}  // namespace sweepbench::drivers
