// `sweepbench capture`: records every stream of a bench to a run directory without the daemon
// (docs/run-directory.md). Opens the bench's devices through a BenchSession (daemon/session/
// bench_session.h: the IMU over serial or CAN, or one per fixture position, each its own
// stream; the IIO angle feedback if configured, the GPIO lines), waits for the streams to settle
// like the daemon does, and, when the config has a table and a sweep is requested, commands that
// sweep over Modbus and stops the table at the end and on every early exit. The recorder loop runs
// on the calling thread ("recorder" in the thread table): it drains the rings every few ms into the
// Recorder and flushes at least twice a second. `seconds` counts from the end of the settle.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "daemon/config/bench_config.h"
#include "daemon/record/recorder.h"
#include "daemon/session/bench_session.h"

namespace sweepbench::daemon {

struct SweepRequest {
  double f_start_hz = 0.0;
  double f_end_hz = 0.0;
  double duration_s = 0.0;
  double amplitude_dps = 10.0;  // rate amplitude, deg/s
  double preroll_s = 1.0;
  double postroll_s = 0.5;
};

struct CaptureOptions {
  double seconds = 10.0;
  std::string out_dir;  // the run directory (must not exist or be empty)
  std::optional<SweepRequest> sweep;
  Recorder::Options recorder;
  // Progress and notes for the operator (stderr in the CLI); may be empty.
  std::function<void(const std::string&)> log;
};

struct DeviceCounters {
  std::string device;
  std::vector<std::pair<std::string, std::uint64_t>> counters;
};

struct CaptureResult {
  std::uint64_t imu_samples = 0;  // recorded, of every IMU together
  // Recorded per IMU stream ("imu", or "imu-<position>" for each of the bench's imus).
  std::vector<std::pair<std::string, std::uint64_t>> imu_samples_by_stream;
  std::uint64_t adc_samples = 0;
  // Discarded at the stream start, before recording (daemon/session/bench_session.h, the settle).
  std::uint64_t imu_discarded = 0;
  std::uint64_t adc_discarded = 0;
  std::vector<DeviceCounters> counters;
  bool table_used = false;
  // An IMU stream was lost at least once (the table is stopped once every IMU's has been).
  bool stream_lost = false;
  bool estop = false;  // the e-stop input tripped: table stopped, capture ended early
  std::vector<std::string> notes;
  double cpu_user_s = 0.0;  // of this process over the capture (getrusage)
  double cpu_system_s = 0.0;
  double wall_s = 0.0;
};

// Throws std::runtime_error naming the device when a driver cannot be configured or
// activated, or a requested sweep cannot be started; the table is stopped first.
CaptureResult run_capture(const BenchConfig& bench, const CaptureOptions& options);
// The same with the devices from `factory` (tests: in-process twins).
CaptureResult run_capture(const BenchConfig& bench, const CaptureOptions& options,
                          DeviceFactory& factory);

// Counters as one JSON object {"device": {"name": value, ...}, ...}.
nlohmann::json counters_json(const std::vector<DeviceCounters>& counters);

}  // namespace sweepbench::daemon
