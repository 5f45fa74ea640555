// The live IMUs of a benchsim run with `imus` (several units on one table, docs/benchsim.md
// "Several IMUs on one table"): one SimImuDevice per position, each with its own worker thread;
// a serial pty per serial position; one CAN transport per CAN bus (imus[i].can_bus: the
// SEQPACKET socket RUN_DIR/imu_can.sock or imu_can-<bus>.sock, or the SocketCAN interface)
// shared by the CAN positions on that bus, each sending its layout's ids + its can_id_offset.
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
  // Adds "imus": one object per position in scenario order, a CAN position's with its own
  // bus's "imu_can_socket" or "imu_can_interface" (docs/benchsim.md); and, when a position is
  // on CAN, the top-level "imu_can_socket" or "imu_can_interface": the default bus's when a
  // position is on it, else the first CAN position's bus.
  void add_endpoints(nlohmann::json& endpoints) const;
  // One line per CAN bus: its name, socket or interface, positions and the nominal frame rate
  // it carries (informative: a classic CAN bus at 1 Mbit/s carries about 7-8 thousand 8-byte
  // frames/s).
  void print_buses(std::FILE* out) const;
  // Per position: the worker's lateness, stalled frames, the transport's counters.
  void print_stats(std::FILE* out) const;

 private:
  struct Bus {
    CanBusSpec spec;
    std::shared_ptr<SimCanBus> bus;
    double nominal_frames_per_s = 0.0;  // over its positions: frames per sample x output rate
  };
  struct Unit {
    const ImuPosition* position = nullptr;
    std::unique_ptr<SimImuSerial> serial;
    std::unique_ptr<SimImuCan> can;
    const Bus* bus = nullptr;  // CAN positions: into buses_
    std::unique_ptr<SimImuDevice> device;
    std::filesystem::path truth_file;
  };

  std::vector<Bus> buses_;  // DeviceScenario::can_buses' order; not resized after construction
  std::vector<Unit> units_;
};

}  // namespace sweepbench::sim
