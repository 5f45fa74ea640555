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
// Thread safety: every public call may be made from any thread. libmodbus contexts are not
// thread safe, so all requests go through one mutex; estop() takes it like any other call,
// which bounds its latency by at most one request in flight (<= response_timeout_ms when
// the table stalls). A serial line has one master, so a second connection is not an option.
//
// Sweep limits (start_sweep refuses before writing anything): the effective limit of each
// quantity is the stricter of the table's input registers and the bench config. For a sine
// of amplitude A at frequency f (w = 2 pi f), swept over [f_min, f_max] (log or linear, the
// law does not matter for the extremes, pre/post-roll dwell at the end frequencies):
//   amplitude in deg:   angle = A,        rate = A w,   accel = A w^2   -> rate, accel at f_max
//   amplitude in deg/s: angle = A / w,    rate = A,     accel = A w     -> angle at f_min,
//                                                                          accel at f_max
// and f_max must not exceed f_max_hz. (sweep_peaks() computes these.)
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
#include "drivers/register_map.h"

typedef struct _modbus modbus_t;

namespace sweepbench::drivers {

inline constexpr double kNoLimit = std::numeric_limits<double>::infinity();

// The four motion limits of a table; kNoLimit where a source says nothing.
struct MotionLimits {
  double max_angle_deg = kNoLimit;
  double max_rate_dps = kNoLimit;
  double max_accel_dps2 = kNoLimit;
  double f_max_hz = kNoLimit;
  // Per field, the smaller of the two.
  static MotionLimits stricter(const MotionLimits& a, const MotionLimits& b);
};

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
  MotionLimits bench_limits;     // the bench config's own limits (stricter one wins)
};

// What start_sweep sends.
struct SweepCommand {
  SweepModeCode mode = SweepModeCode::logarithmic;
  AmplitudeUnitCode amplitude_unit = AmplitudeUnitCode::deg;
  double f_start_hz = 0;
  double f_end_hz = 0;
  double duration_s = 0;
  double amplitude = 0;  // deg or deg/s per amplitude_unit
  double preroll_s = 0;
  double postroll_s = 0;
};

// Worst-case motion of a sweep (formulas in the header comment).
struct SweepPeaks {
  double angle_deg = 0;
  double rate_dps = 0;
  double accel_dps2 = 0;
  double f_max_hz = 0;
};
SweepPeaks sweep_peaks(const SweepCommand& sweep);
// "" when the sweep is within `limits`, else why not, naming the quantity, the value, the
// frequency where it peaks and the limit, e.g. "peak rate 628.3 deg/s (at 10 Hz) exceeds
// max_rate_dps 300". Also rejects non-finite or non-positive parameters.
std::string check_sweep(const SweepCommand& sweep, const MotionLimits& limits);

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
  MotionLimits table_limits;   // the table's own registers
  bool heartbeat_stalled = false;
  std::int64_t read_ns = 0;    // CLOCK_MONOTONIC of the last successful read
  std::string last_error;      // of the last failed request, "" if none yet
};

class TableDriver final : public Device {
 public:
  enum Counter : std::size_t {
    requests,
    errors,
    timeouts,
    reconnects,
    heartbeat_stalls,
    stops_sent,
    estops_sent,
    counter_count
  };
  // Called from the table thread when the run cannot go on (heartbeat stalled, link lost for
  // heartbeat_stall_ms); the reason names what happened. Keep it short: it runs on the poll
  // thread. The driver has already tried stop() when it is called.
  using AbortCallback = std::function<void(const std::string& reason)>;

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

  // Before activate().
  void set_abort_callback(AbortCallback callback) { abort_callback_ = std::move(callback); }

  // Reads every status point now (synchronously, from the caller's thread) and publishes it.
  IoStatus read_status(TableSnapshot& out);
  // The last published snapshot (cheap; any thread).
  TableSnapshot snapshot() const;
  // True once a stall was seen; cleared by clear_heartbeat_stall() or when it advances again
  // (the flag stays set until cleared so an owner polling late still sees it).
  bool heartbeat_stalled() const { return heartbeat_stall_latched_.load(); }
  void clear_heartbeat_stall() { heartbeat_stall_latched_ = false; }

  // Refuses (nothing written) a sweep beyond the effective limits or above f_max_hz, with a
  // message naming the limit and its source (table, bench or both). Otherwise writes the
  // parameters, commands start and waits up to start_confirm_ms for the table to run; a table
  // that faults instead is reported with its fault code ("fault_code 3 (accel_limit)").
  // On a transport error after writing anything, stop() is tried.
  DeviceStatus start_sweep(const SweepCommand& sweep);
  // Command stop (ramped). Idempotent; reconnects once if the link is down.
  DeviceStatus stop();
  // Command e-stop (immediate). Same rules as stop(); meant to be called from the GPIO thread.
  DeviceStatus estop();
  DeviceStatus reset_fault();
  // The limits start_sweep checks against: stricter of the last read table registers and
  // the bench config.
  MotionLimits effective_limits() const;

  // Human text for a libmodbus errno (EMBXILFUN, ETIMEDOUT, ...), and its IoStatus class.
  static std::string modbus_error_text(int errnum);
  static IoStatus modbus_error_status(int errnum);

 private:
  // All below with io_mutex_ held.
  // Up to `attempts` connects, backoff doubling between them; counts reconnects.
  bool connect_locked(int attempts, std::string& error);
  void disconnect_locked();
  // One request: reconnects once if down, counts, maps errno to a message naming `what`.
  IoStatus request_locked(const std::function<int()>& op, const std::string& what,
                          std::string& error);
  IoStatus read_inputs_locked(TableSnapshot& out);
  IoStatus write_point_locked(std::string_view point, double value, std::string& error);
  IoStatus command_locked(TableCommand command, std::string& error);
  std::string endpoint() const;

  void poll_loop();
  void publish(const TableSnapshot& s);
  DeviceStatus send_command(TableCommand command, Counter counter);

  TableDriverConfig config_;
  std::optional<RegisterMap> map_;
  std::atomic<LifecycleState> lifecycle_{LifecycleState::unconfigured};
  Counters counters_;
  AbortCallback abort_callback_;

  mutable std::mutex io_mutex_;
  modbus_t* ctx_ = nullptr;
  bool connected_ = false;
  bool ever_connected_ = false;
  bool flush_before_next_ = false;  // RTU: a late reply may still arrive after a timeout
  std::uint16_t input_first_ = 0;   // one block read covers every input point
  std::uint16_t input_count_ = 0;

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
