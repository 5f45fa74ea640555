// The vibration table over Modbus (TCP or RTU, libmodbus), generic protocol of DESIGN.md with
// the register map as data (drivers/register_map.h, config/tables/*.json).
//
// Lifecycle (drivers/device.h):
//   configure(): load the map, connect (retry with exponential backoff), read the status once
//     (state, fault, the table's limits). Failure -> error, message names the endpoint.
//   activate(): start the "table-modbus" thread, which polls status + heartbeat every
//     poll_period_ms and publishes a snapshot; it reconnects when the connection drops.
//   deactivate(): stop the table (tried even when the link looks dead), join the thread.
//   destructor: deactivate(); stop() is tried on every exit path (destructor, deactivate, an
//     error during a sweep, a stalled heartbeat) and is idempotent.
//
// Host keep-alive (the table stops when this process dies; docs/daemon.md "Host keep-alive"):
// when the map has the points `keepalive` and `comm_timeout_ms` (generic map: holding 3 and 4)
// and keepalive_timeout_ms > 0, start_sweep() writes comm_timeout_ms = keepalive_timeout_ms
// before the start command, and the "table-modbus" thread writes keepalive = 1, 2, 3, ...
// (u16, wraps; every write a changed value, as the table requires) every
// keepalive_period_ms() while the driver is active. A table whose keep-alive goes silent that
// long while running stops itself (ramped) and faults with comm_loss. With
// keepalive_timeout_ms 0, start_sweep() writes comm_timeout_ms = 0 (watchdog off, so a value a
// previous host left does not linger). A map without the points (a third-party table) runs as
// before, without a keep-alive: keepalive_supported() says so after configure(), for the
// owner to log once. Only the poll thread feeds the keep-alive: a sweep started on a driver
// that is not active stops itself after keepalive_timeout_ms (activate() first). While the
// link is down (reconnect backoff) no keep-alive is attempted; the poll's reconnect comes
// first. keepalive_timeout_ms must exceed response_timeout_ms (one lost reply must not stop
// the table); configure() refuses otherwise.
//
// IO events: every failed request (exception, timeout, bad reply, dropped connection, other),
// every failed reconnect attempt and every successful reconnect is reported to the IO-event
// callback, if set (set_io_event_callback, before activate()), besides the counters: the
// driver absorbs most of them (the poll goes on, the next request reconnects), and the owner
// logs them. The callback runs on the thread that made the request (the poll thread, or the
// caller of start_sweep/stop/estop/read_status/...), after io_mutex_ is released, so it may
// call back into the driver; two threads may call it at the same time. It may run inside
// deactivate() and the destructor. Keep it cheap (it delays that thread's next request) and
// rate-limit in the owner: a dead link gives an event per poll or per reconnect attempt.
//
// Thread safety: every public call may be made from any thread. libmodbus contexts are not
// thread safe, so all requests go through one mutex; estop() takes it like any other call,
// which bounds its latency by at most one request in flight (<= response_timeout_ms when
// the table stalls). A serial line has one master, so a second connection is not an option.
//
// Sweep limits (start_sweep refuses before writing anything): the effective limit of each
// quantity is the stricter of the table's input registers and the bench config; the peaks and
// the check are drivers/motion_limits.h (sweep_peaks, check_sweep).
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <limits>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "drivers/device.h"
#include "drivers/motion_limits.h"
#include "drivers/register_map.h"
#include "drivers/table_device.h"

typedef struct _modbus modbus_t;

namespace sweepbench::drivers {

struct TableDriverConfig {
  enum class Transport { tcp, rtu };
  Transport transport = Transport::tcp;
  // TCP
  std::string host = "127.0.0.1";
  int port = 502;
  // RTU (libmodbus modbus_new_rtu): tty path, baud, parity 'N' | 'E' | 'O', 8 data bits.
  std::string serial_device;
  int baud = 115200;
  char parity = 'N';
  int stop_bits = 1;
  // config/tables/*.json; empty = RegisterMap::generic(). unit_id < 0: the map's unit id.
  std::string register_map_file;
  int unit_id = -1;
  int response_timeout_ms = 300;
  int connect_attempts = 4;      // per connect/reconnect episode
  int backoff_initial_ms = 50;   // doubled after each failed attempt ...
  int backoff_max_ms = 800;      // ... up to this
  int poll_period_ms = 50;       // status + heartbeat poll (20 Hz)
  int heartbeat_stall_ms = 1000; // heartbeat unchanged this long -> stalled (abort)
  int start_confirm_ms = 1000;   // how long start_sweep waits for the table to leave idle/done
  // Host keep-alive (header comment): the table stops itself this long after the keep-alive
  // goes silent while it runs; 0 = off. 0..65535, and above response_timeout_ms.
  int keepalive_timeout_ms = 500;
  MotionLimits bench_limits;     // the bench config's own limits (stricter one wins)
};

class TableDriver final : public TableDevice {
 public:
  enum Counter : std::size_t {
    requests,
    errors,
    timeouts,
    reconnects,
    heartbeat_stalls,
    stops_sent,
    estops_sent,
    keepalives_sent,
    counter_count
  };
  // The abort callback runs on the poll thread when the run cannot go on (heartbeat stalled,
  // link lost for heartbeat_stall_ms), after stop() was tried; the IO-event callback follows
  // the header comment "IO events".

  explicit TableDriver(TableDriverConfig config);
  ~TableDriver() override;
  TableDriver(const TableDriver&) = delete;
  TableDriver& operator=(const TableDriver&) = delete;

  std::string_view name() const override { return "table"; }
  DeviceStatus configure() override;
  DeviceStatus activate() override;
  DeviceStatus deactivate() override;
  LifecycleState state() const override { return lifecycle_.load(); }
  std::vector<std::pair<std::string, std::uint64_t>> counters() const override;
  std::uint64_t counter(Counter c) const { return counters_.get(c); }

  void set_abort_callback(AbortCallback callback) override {
    abort_callback_ = std::move(callback);
  }
  void set_io_event_callback(IoEventCallback callback) override {
    io_event_callback_ = std::move(callback);
  }

  // After configure(): whether the map has the keep-alive points (header comment). False for
  // a third-party map without them: no keep-alive, the table runs on if this process dies.
  bool keepalive_supported() const { return keepalive_supported_.load(); }
  // How often the poll thread writes keepalive: keepalive_timeout_ms / 4, at most
  // poll_period_ms, at least 1; 0 when the keep-alive is off or not supported.
  int keepalive_period_ms() const;

  // Reads every status point now (synchronously, from the caller's thread) and publishes it.
  IoStatus read_status(TableSnapshot& out) override;
  // The last published snapshot (cheap; any thread).
  TableSnapshot snapshot() const override;
  // True once a stall was seen; cleared by clear_heartbeat_stall() or when it advances again
  // (the flag stays set until cleared so an owner polling late still sees it).
  bool heartbeat_stalled() const { return heartbeat_stall_latched_.load(); }
  void clear_heartbeat_stall() { heartbeat_stall_latched_ = false; }

  // Refuses (nothing written) a sweep beyond the effective limits or above f_max_hz, with a
  // message naming the limit and its source (table, bench or both). Otherwise writes the
  // parameters, commands start and waits up to start_confirm_ms for the table to run; a table
  // that faults instead is reported with its fault code ("fault_code 3 (accel_limit)").
  // On a transport error after writing anything, stop() is tried.
  DeviceStatus start_sweep(const SweepCommand& sweep) override;
  // Command stop (ramped). Idempotent; reconnects once if the link is down.
  DeviceStatus stop() override;
  // Command e-stop (immediate). Same rules as stop(); meant to be called from the GPIO thread.
  DeviceStatus estop() override;
  DeviceStatus reset_fault() override;
  // The limits start_sweep checks against: stricter of the last read table registers and
  // the bench config.
  MotionLimits effective_limits() const override;

  // Human text for a libmodbus errno (EMBXILFUN, ETIMEDOUT, ...), and its IoStatus class.
  static std::string modbus_error_text(int errnum);
  static IoStatus modbus_error_status(int errnum);

 private:
  // io_mutex_ held for its lifetime; IO events raised meanwhile are delivered to the callback
  // by its destructor, after the mutex is released, on this thread.
  class IoLock;

  // All below with io_mutex_ held (through an IoLock).
  // Up to `attempts` connects, backoff doubling between them; counts reconnects. `what`: why
  // the link is needed (for IO events).
  bool connect_locked(int attempts, std::string& error, const std::string& what);
  void disconnect_locked();
  // One request: reconnects once if down, counts, maps errno to a message naming `what`.
  IoStatus request_locked(const std::function<int()>& op, const std::string& what,
                          std::string& error);
  IoStatus read_inputs_locked(TableSnapshot& out);
  IoStatus write_point_locked(std::string_view point, double value, std::string& error);
  IoStatus command_locked(TableCommand command, std::string& error);
  // Counts an event and queues it on the IoLock holding io_mutex_ (delivered on release).
  void raise_locked(TableIoEvent::Kind kind, std::string what, std::string detail);
  std::string endpoint() const;
  bool keepalive_on() const { return keepalive_period_ms() > 0; }

  void poll_loop();
  void publish(const TableSnapshot& s);
  DeviceStatus send_command(TableCommand command, Counter counter);

  TableDriverConfig config_;
  std::optional<RegisterMap> map_;
  std::atomic<LifecycleState> lifecycle_{LifecycleState::unconfigured};
  Counters counters_;
  AbortCallback abort_callback_;
  IoEventCallback io_event_callback_;
  std::atomic<bool> keepalive_supported_{false};

  mutable std::mutex io_mutex_;
  modbus_t* ctx_ = nullptr;
  bool connected_ = false;
  bool ever_connected_ = false;
  bool flush_before_next_ = false;  // RTU: a late reply may still arrive after a timeout
  std::uint16_t input_first_ = 0;   // one block read covers every input point
  std::uint16_t input_count_ = 0;
  std::uint16_t keepalive_value_ = 0;               // the last value written to keepalive
  std::vector<TableIoEvent>* io_events_ = nullptr;  // the current IoLock's queue
  std::uint64_t io_event_counts_[TableIoEvent::kKinds] = {};

  mutable std::mutex snapshot_mutex_;
  TableSnapshot snapshot_;

  std::thread thread_;
  std::mutex wake_mutex_;
  std::condition_variable wake_;
  bool stopping_ = false;  // guarded by wake_mutex_
  std::atomic<bool> heartbeat_stall_latched_{false};
  std::atomic<bool> sweep_commanded_{false};  // a start was accepted and no stop since
};

}  // namespace sweepbench::drivers
