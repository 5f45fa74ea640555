// Deterministic, seeded noise for the simulated sensors.
//
// Every random number comes from std::mt19937_64, whose output sequence the C++ standard fixes,
// turned into uniforms (53 bits) and normals (Box-Muller) by our own code rather than by
// std::normal_distribution, whose algorithm differs between standard libraries. So a scenario
// and a seed give the same recording on every platform.
//
// Noise is unit-agnostic: the same generator serves deg/s, deg or volts.
#pragma once

#include <cstdint>
#include <random>

namespace sweepbench::sim {

// An independent seed for one stream (e.g. "IMU y-axis noise") of a scenario's seed
// (splitmix64 of seed and stream): turning one noise source on or off never changes another's.
std::uint64_t derive_seed(std::uint64_t seed, std::uint64_t stream);

class RandomSource {
 public:
  explicit RandomSource(std::uint64_t seed) : engine_(seed) {}
  // Uniform in [0, 1), 53 random bits.
  double uniform();
  // Standard normal (mean 0, variance 1).
  double normal();

 private:
  std::mt19937_64 engine_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

struct NoiseSpec {
  double white_rms = 0.0;               // rms of independent per-sample white noise
  double random_walk_per_sqrt_s = 0.0;  // rate random walk: rms grows as this * sqrt(t)
  double drift_per_s = 0.0;             // linear drift: drift_per_s * t_s, zero at t_s = 0
  double bias = 0.0;                    // constant offset (an IMU's zero-rate bias)
  bool is_zero() const {
    return bias == 0.0 && white_rms == 0.0 && random_walk_per_sqrt_s == 0.0 && drift_per_s == 0.0;
  }
};

class NoiseGenerator {
 public:
  // Throws std::invalid_argument for negative or non-finite rms values (drift may be negative).
  NoiseGenerator(NoiseSpec spec, std::uint64_t seed);

  // The noise of the next sample, taken at t_s (non-decreasing between calls):
  //   bias  +  white_rms * N(0,1)  +  walk  +  drift_per_s * t_s,
  // where the walk is 0 at the first sample and then steps by
  // random_walk_per_sqrt_s * sqrt(t_s - t_previous) * N(0,1) (a discretised Wiener process).
  double next(double t_s);

 private:
  NoiseSpec spec_;
  RandomSource white_;
  RandomSource walk_;
  double walk_value_ = 0.0;
  double last_t_s_ = 0.0;
  bool started_ = false;
};

}  // namespace sweepbench::sim
