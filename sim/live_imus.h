// The live IMUs of a benchsim run with `imus` (several units on one table, docs/benchsim.md
// "Several IMUs on one table"): one SimImuDevice per position, each with its own worker thread;
// a serial pty per serial position; one CAN transport (the SEQPACKET socket or the SocketCAN
// interface) shared by every CAN position, each sending its layout's ids + its can_id_offset.
// Also the pieces benchsim's single-IMU path shares with it: the live truth file and atomic
// writes.
#pragma once

#include <cstdio>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "sim/bench_world.h"
#include "sim/scenario.h"
#include "sim/scenario_devices.h"
#include "sim/sim_imu_can.h"
#include "sim/sim_imu_device.h"
#include "sim/sim_imu_serial.h"

namespace sweepbench::sim {

// Writes `text` and a newline to `file` atomically (a reader polling for it never sees half of
// it). Throws std::runtime_error naming the file.
void write_file_atomically(const std::filesystem::path& file, const std::string& text);

// truth.json of one live IMU (`device`'s chain and clock): truth_to_json() over the scenario's
// sweep range, "scenario", and "live" {"epoch_monotonic_ns", "imu_output_rate_nominal_hz",
// "reference_rate_hz", ["adc_scale_mv_per_lsb",] "imu_output_period_ns",
// "imu_counter0_monotonic_ns"}: output i (wire counter i mod 65536) is sampled at
// imu_counter0_monotonic_ns + i * imu_output_period_ns of CLOCK_MONOTONIC.
nlohmann::json live_truth_json(const Scenario& scenario, const BenchWorld& world,
                               const SimImuDevice& device);

class LiveImuPositions {
 public:
  // Creates every position's transport and device (not started) and writes each position's
  // truth file into run_dir (truth-<position>.json). Throws std::runtime_error when a pty or
  // socket cannot be created.
  LiveImuPositions(BenchWorld& world, const Scenario& scenario, const DeviceScenario& devices,
                   const std::filesystem::path& run_dir);
  ~LiveImuPositions();
  LiveImuPositions(const LiveImuPositions&) = delete;
  LiveImuPositions& operator=(const LiveImuPositions&) = delete;

  void start();
  void stop();
  // Adds "imu_can_socket" or "imu_can_interface" (when a position is on CAN) and "imus": one
  // object per position in scenario order (docs/benchsim.md).
  void add_endpoints(nlohmann::json& endpoints) const;
  // Per position: the worker's lateness, stalled frames, the transport's counters.
  void print_stats(std::FILE* out) const;

 private:
  struct Unit {
    const ImuPosition* position = nullptr;
    std::unique_ptr<SimImuSerial> serial;
    std::unique_ptr<SimImuCan> can;
    std::unique_ptr<SimImuDevice> device;
    std::filesystem::path truth_file;
  };

  std::shared_ptr<SimCanBus> bus_;
  std::vector<Unit> units_;
};

}  // namespace sweepbench::sim
