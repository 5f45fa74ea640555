// The live IMU: one ImuSimulator on BenchWorld's motion, running from power-on (world t = 0)
// in its own thread, its output sent over the serial pty and/or the CAN socket, with the
// scenario's transport latency and jitter (each frame leaves at its sample instant +
// imu.latency_s + uniform[-jitter_s, +jitter_s], never before the sample exists), and one
// strobe edge per sample on the sim GPIO when enabled. A re-mount requested on BenchWorld
// (magic register inject 7) is applied at the next tick, before that tick's samples.
//
// A scenario with `imus` has one SimImuDevice per position, each with its own thread, chain,
// noise streams and clock (ImuUnit::position); the world's stall and re-mount requests apply to
// every one of them.
#pragma once

#include <atomic>
#include <deque>
#include <memory>
#include <string>
#include <thread>

#include "sim/bench_world.h"
#include "sim/imu_model.h"
#include "sim/scenario.h"
#include "sim/sim_gpio.h"
#include "sim/sim_imu_can.h"
#include "sim/sim_imu_serial.h"

namespace sweepbench::sim {

// One live IMU: its chain, its transport timing and its random streams.
struct ImuUnit {
  std::string position;  // "" for the single `imu`
  int ordinal = 0;       // 1-based index in the scenario's imus[]; 0 for the single `imu`
  ImuSpec spec;
  double latency_s = 0.0;
  double jitter_s = 0.0;
  std::uint64_t noise_seed = 0;   // the ImuSimulator's
  std::uint64_t jitter_seed = 0;  // the transport jitter's

  // The scenario's `imu`, with the offline recording's seed streams (recording.cpp), so a live
  // run and an offline one of the same scenario share their noise realisations.
  static ImuUnit single(const Scenario& scenario);
  // One position of `imus`, seeded from the position's own seed (scenario.h ImuPosition).
  static ImuUnit position_of(const ImuPosition& position, int ordinal);
};

class SimImuDevice {
 public:
  // serial, can, gpio may be null. Ticks every 1 ms (or the output period if shorter).
  SimImuDevice(BenchWorld& world, const Scenario& scenario, SimImuSerial* serial, SimImuCan* can,
               SimGpio* gpio);
  SimImuDevice(BenchWorld& world, ImuUnit unit, SimImuSerial* serial, SimImuCan* can,
               SimGpio* gpio);
  ~SimImuDevice();
  void start();
  void stop();
  const ImuSimulator& simulator() const { return imu_; }
  const ImuUnit& unit() const { return unit_; }
  const SteadyTicker::Lateness& lateness() const { return lateness_; }
  std::uint64_t samples() const { return samples_.load(); }
  // Frames not sent while the world's IMU output was stalled (magic register, BenchWorld).
  std::uint64_t stalled_frames() const { return stalled_frames_.load(); }
  // Re-mounts applied (BenchWorld::remount_imu, magic register inject 7).
  std::uint64_t remounts() const { return remounts_.load(); }

 private:
  struct Queued {
    double send_s;
    ImuOutputSample sample;
  };
  void run();

  BenchWorld& world_;
  ImuUnit unit_;
  ImuSimulator imu_;
  RandomSource jitter_;
  SimImuSerial* serial_;
  SimImuCan* can_;
  SimGpio* gpio_;
  std::deque<Queued> queue_;
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  std::atomic<std::uint64_t> samples_{0};
  std::atomic<std::uint64_t> stalled_frames_{0};
  std::atomic<std::uint64_t> remounts_{0};
  SteadyTicker::Lateness lateness_;
};

}  // namespace sweepbench::sim
