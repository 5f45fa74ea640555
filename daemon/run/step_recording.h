// One step of a daemon run while its devices are up: the bench session (daemon/session/
// bench_session.h), the drain of its rings into the step's Recorder and the live Bode worker,
// the faults the drivers raise from their threads, and the data disk. The run state machine
// (daemon/run/run_machine.h) owns one from arming to the end of settling.
//
// Faults from driver threads (the IMU stream lost, the table driver's abort) are latched: the
// first one's reason is kept and read by the machine at its next wake-up; a lost IMU stream
// stops the table right there, not a poll later. With several units (one IMU per fixture
// position) a lost stream is that unit's alone (lost_streams()): the fault, and the table's
// stop, come only when every unit's stream is lost. The disk: a write it refuses, or less than
// storage.reserve_mb left free after a flush, latches disk_problem(); the rings are still
// drained (the drivers lose nothing they would count as overruns) but nothing more is recorded.
#pragma once

#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "daemon/config/bench_config.h"
#include "daemon/config/test_config.h"
#include "daemon/record/recorder.h"
#include "daemon/report/validity.h"
#include "daemon/run/live_bode.h"
#include "daemon/run/table_io_log.h"
#include "daemon/session/bench_session.h"

namespace sweepbench::daemon {

class StepRecording {
 public:
  // Builds the devices (no I/O); the table's IO events go to `io_log`.
  StepRecording(const BenchConfig& bench, DeviceFactory& factory, double imu_rate_hz,
                TableIoLog& io_log, std::string run_id);
  ~StepRecording();

  // Configures the devices and clears a comm_loss fault a dead host left (nothing moves).
  // Throws std::runtime_error naming the device.
  void configure();
  // From here on the step records into `recorder` (which must outlive this): the drivers'
  // callbacks, the live worker for `step` analysed as `plan` says.
  void attach(Recorder& recorder, const dsp::BodeOptions& live_options, const AxisStep& step);

  BenchSession& session() { return session_; }
  drivers::TableDevice& table() { return *session_.table(); }
  LiveWorker& live() { return *live_; }

  // Drains the rings into the recorder and the live worker.
  void drain();
  // Flushes the recorder when due and checks the free space; latches disk_problem().
  void watch_disk();
  const std::string& disk_problem() const { return disk_problem_; }
  // The first fault a driver thread raised ("" if none).
  std::string fault() const;
  // Per IMU (bench.imus order): why its stream was lost, "" while it streams.
  std::vector<std::string> lost_streams() const;
  // Commands the table's stop and records {"event":"table_stopped", reason, ok, message}.
  void stop_table(const std::string& reason);
  // Tears the session down (the last samples recorded), finishes the live worker; returns the
  // step's counters. Deactivation failures are logged.
  nlohmann::json finish();
  // Flushes the recorder (a disk error latches disk_problem()).
  void flush();
  // The units at rest: from start_rest() on, drain() also keeps every IMU's samples (all three
  // axes) until take_rest(imu) hands IMU imu's over on their counter grid
  // (daemon/report/validity.h); the first take_rest() ends the keeping.
  void start_rest();
  RestCapture take_rest(std::size_t imu = 0);

 private:
  void raise_fault(const std::string& why);
  // Latches IMU imu's loss; true when every IMU's stream is now lost.
  bool stream_lost(std::size_t imu, const std::string& why);
  template <typename F>
  void on_disk(F&& write);
  SampleSink sink();

  const BenchConfig& bench_;
  std::string run_id_;
  BenchSession session_;
  Recorder* recorder_ = nullptr;
  std::optional<LiveWorker> live_;
  mutable std::mutex fault_mutex_;
  std::string fault_;
  std::vector<std::string> lost_;  // per IMU, under fault_mutex_
  std::string disk_problem_;
  bool finished_ = false;
  double imu_rate_hz_ = 0.0;  // nominal, 0 when unknown
  bool resting_ = false;
  std::vector<std::vector<drivers::RateSample>> rest_samples_;  // per IMU
};

// A table in fault comm_loss stopped itself because its host went silent (a daemon that died,
// a link that broke during a run): a fault of the host, not of the table, so the daemon that
// has the link now clears it. Every other fault and an e-stop stay for the operator.
void clear_comm_loss(drivers::TableDevice& table, const std::string& when);

}  // namespace sweepbench::daemon
