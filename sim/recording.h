// Offline recordings: what the bench would capture for a scenario, plus its exact truth.
//
// simulate_recording() runs the same streaming simulators benchsim uses (ReferenceSensor,
// ImuSimulator) over the whole motion, t_s in [0, sweep.total_duration_s()] of host time:
//   reference: (sample host time, value in deg or deg/s as the reference quantity says)
//   response:  (IMU output stamp + imu latency_s + uniform[-jitter_s, +jitter_s], deg/s of the
//               sensitive axis); outputs whose stamp lies in the window.
// write_recording_csv() writes them in the format `sweepbench analyze` reads (DESIGN.md):
//   reference.csv, response.csv: header "t_s,value", then one line per sample, every double
//   exact (drivers/stream_csv.h);
//   truth.json (see truth_to_json).
//
// Truth. What the two files imply, i.e. what an exact analysis of them must report:
//   G(f) = T_imu(f) * exp(-j 2 pi f latency_s) / R(f)
// T_imu: the IMU chain (ImuChain, stamped at the newest sample of the average), R: the
// reference as a rate (exp(-j 2 pi f reference delay_s); an angle reference turned into rate by
// j 2 pi f, exactly). Magnitude 20 log10 |G| in dB, phase arg G in deg (negative = lag).
#pragma once

#include <complex>
#include <cstddef>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "sim/adc_model.h"
#include "sim/imu_model.h"
#include "sim/scenario.h"

namespace sweepbench::sim {

struct TimedValue {
  double t_s = 0.0;
  double value = 0.0;
};

struct TruthPoint {
  double f_hz = 0.0;
  double mag_db = 0.0;
  // Continuous in f: the pure-delay part (-360 f delay) is added exactly, the rest (small and
  // smooth) is unwrapped along the grid from its principal value at the low end, so the phase
  // starts near 0 unless there is a large delay.
  double phase_deg = 0.0;
};

class Truth {
 public:
  // f_min_hz < f_max_hz: the frequency range of the sweep; points: size of the sampled table.
  Truth(ImuChain imu, double response_latency_s, double reference_delay_s,
        ReferenceQuantity reference_quantity, double f_min_hz, double f_max_hz,
        std::size_t points = 400);

  // G(f): what the recorded files imply (see the file comment).
  std::complex<double> response(double f_hz) const;
  // The IMU channel alone (no transport latency, no reference delay): what a bench that
  // compensates both known delays should report.
  std::complex<double> imu_response(double f_hz) const { return imu_.response(f_hz); }

  // Log-spaced grid of n >= 2 points over [f_min, f_max], phase unwrapped; exact, because the
  // pure-delay part of the phase is added analytically and only the smooth rest is unwrapped.
  std::vector<TruthPoint> sample(std::size_t n, bool imu_only = false) const;
  // The table sampled at construction (sample(points)).
  const std::vector<TruthPoint>& points() const { return points_; }

  const ImuChain& imu_chain() const { return imu_; }
  double response_latency_s() const { return response_latency_s_; }
  double reference_delay_s() const { return reference_delay_s_; }
  ReferenceQuantity reference_quantity() const { return reference_quantity_; }
  double f_min_hz() const { return f_min_hz_; }
  double f_max_hz() const { return f_max_hz_; }

 private:
  ImuChain imu_;
  double response_latency_s_;
  double reference_delay_s_;
  ReferenceQuantity reference_quantity_;
  double f_min_hz_;
  double f_max_hz_;
  std::vector<TruthPoint> points_;
};

// One position of a scenario with `imus`: its response and truth, as Recording's for one IMU.
struct UnitRecording {
  std::string position;
  std::string serial_number;
  std::vector<TimedValue> response;
  Truth truth;
};

struct Recording {
  std::string scenario_name;
  ReferenceQuantity reference_quantity = ReferenceQuantity::rate;
  std::vector<TimedValue> reference;
  std::vector<TimedValue> response;
  Truth truth;
  // With scenario.imus: every position in scenario order (each with its own noise streams from
  // ImuPosition::seed, its clock, latency and jitter); `response` and `truth` are then the first
  // position's. Empty for a scenario with one `imu`.
  std::vector<UnitRecording> units;
};

// Deterministic for a given scenario (its seed).
Recording simulate_recording(const Scenario& scenario);

// The truth as written to truth.json:
//   {"points":[{"f_hz","mag_db","phase_deg"}...] (400, log grid over the sweep range),
//    "imu_points":[...] (same grid, imu_response),
//    "model": the channel model's description, "reference_quantity": "angle"|"rate",
//    "f_min_hz", "f_max_hz", "response_latency_s", "reference_delay_s",
//    "imu": {"internal_period_host_s", "average", "sensitivity", "linear_phase_delay_s"}}
// Callers may add fields (e.g. a bandwidth) before writing.
nlohmann::json truth_to_json(const Truth& truth);

// Writes the samples as a stream CSV (drivers::StreamCsvWriter). Throws std::runtime_error
// naming the file if it cannot be written.
void write_samples_csv(const std::vector<TimedValue>& samples, const std::filesystem::path& file);
// Creates `dir` if needed and writes reference.csv, response.csv and truth.json (plus the
// scenario's name in truth.json's "scenario"). With units (scenario.imus): reference.csv and,
// per position, units/<position>/response.csv and units/<position>/truth.json (with
// "scenario", "position" and "serial_number" added); no top-level response.csv or truth.json.
void write_recording_csv(const Recording& recording, const std::filesystem::path& dir);

}  // namespace sweepbench::sim
