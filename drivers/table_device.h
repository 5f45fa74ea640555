// What the daemon needs of a vibration table, whatever drives it: the Modbus driver
// (drivers/table_driver.h, the real one) or an in-process twin in tests (tests/support/
// device_twins.h). The contract is the Modbus driver's (its header comment): every call may be
// made from any thread; stop() and estop() are idempotent and tried on every exit path; the
// lifecycle is drivers/device.h's, and deactivate() leaves the table stopped.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "drivers/device.h"
#include "drivers/motion_limits.h"
#include "drivers/register_map.h"

namespace sweepbench::drivers {

// One Modbus trouble the driver met (header comment "IO events").
struct TableIoEvent {
  enum class Kind : std::uint8_t {
    exception,       // the table answered with a Modbus exception
    timeout,         // no reply within response_timeout_ms
    bad_data,        // a reply with a bad CRC, wrong unit id, bad length, ...
    disconnect,      // the connection dropped under a request (closed by the table, broken)
    error,           // any other failed request
    connect_failed,  // one failed attempt to connect again after the link was lost
    reconnect,       // connected again after the link was lost
  };
  static constexpr std::size_t kKinds = 7;
  Kind kind = Kind::error;
  // The request, as in error messages: "reading input registers 0..27 (state..f_max_hz)",
  // "writing holding 'keepalive' (address 3) = 17"; for connect_failed / reconnect the request
  // that needed the link ("reconnecting for <request>") or "configure".
  std::string what;
  // libmodbus's error, as text ("modbus exception 4 (slave device failure)", "no reply within
  // the response timeout"); for reconnect the endpoint ("table 'generic' @ tcp 127.0.0.1:N").
  std::string detail;
  std::uint64_t count = 0;  // events of this kind so far in this driver, this one included
};
// "exception", "timeout", "bad_data", "disconnect", "error", "connect_failed", "reconnect".
const char* to_string(TableIoEvent::Kind kind) noexcept;

// The table as last read by the poll thread (or by read_status()).
struct TableSnapshot {
  IoStatus io = IoStatus::disconnected;  // of the last poll; timeout when heartbeat stalled
  bool connected = false;
  std::uint16_t state_raw = 0;
  std::optional<TableState> state;  // nullopt for an undefined register value
  std::uint16_t fault_code = 0;
  std::uint16_t heartbeat = 0;
  double current_freq_hz = 0;
  double elapsed_s = 0;
  double angle_deg = 0;
  MotionLimits table_limits;  // the table's own registers
  bool heartbeat_stalled = false;
  std::int64_t read_ns = 0;  // CLOCK_MONOTONIC of the last successful read
  std::string last_error;    // of the last failed request, "" if none yet
};

class TableDevice : public Device {
 public:
  // Called from the driver's thread when the run cannot go on (heartbeat stalled, link lost);
  // the reason names what happened. Keep it short. stop() has been tried when it is called.
  using AbortCallback = std::function<void(const std::string& reason)>;
  // Troubles the driver absorbed (TableIoEvent); may run on any thread, two at a time.
  using IoEventCallback = std::function<void(const TableIoEvent& event)>;

  // Before activate() (the IO events: before configure(), to see its reconnects too).
  virtual void set_abort_callback(AbortCallback callback) = 0;
  virtual void set_io_event_callback(IoEventCallback callback) = 0;

  // Reads every status point now, from the caller's thread, and publishes it.
  virtual IoStatus read_status(TableSnapshot& out) = 0;
  // The last published snapshot (cheap; any thread).
  virtual TableSnapshot snapshot() const = 0;
  // Refuses (nothing commanded) a sweep beyond effective_limits(), naming the limit; else
  // starts it and waits for the table to run.
  virtual DeviceStatus start_sweep(const SweepCommand& sweep) = 0;
  virtual DeviceStatus stop() = 0;   // ramped
  virtual DeviceStatus estop() = 0;  // immediate
  virtual DeviceStatus reset_fault() = 0;
  // The stricter of the table's own limits and the bench config's.
  virtual MotionLimits effective_limits() const = 0;
};

}  // namespace sweepbench::drivers
