#include "sim/noise.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

namespace sweepbench::sim {
namespace {

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

}  // namespace

std::uint64_t derive_seed(std::uint64_t seed, std::uint64_t stream) {
  return splitmix64(splitmix64(seed) ^ splitmix64(stream + 0x632be59bd9b4e019ULL));
}

double RandomSource::uniform() {
  return static_cast<double>(engine_() >> 11) * 0x1.0p-53;
}

double RandomSource::normal() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  const double u1 = 1.0 - uniform();  // (0, 1]: log is finite
  const double u2 = uniform();
  const double r = std::sqrt(-2.0 * std::log(u1));
  const double a = 2.0 * std::numbers::pi * u2;
  spare_ = r * std::sin(a);
  has_spare_ = true;
  return r * std::cos(a);
}

NoiseGenerator::NoiseGenerator(NoiseSpec spec, std::uint64_t seed)
    : spec_(spec), white_(derive_seed(seed, 1)), walk_(derive_seed(seed, 2)) {
  if (!(spec_.white_rms >= 0.0) || !std::isfinite(spec_.white_rms))
    throw std::invalid_argument("noise: white rms must be >= 0");
  if (!(spec_.random_walk_per_sqrt_s >= 0.0) || !std::isfinite(spec_.random_walk_per_sqrt_s))
    throw std::invalid_argument("noise: random walk must be >= 0");
  if (!std::isfinite(spec_.drift_per_s)) throw std::invalid_argument("noise: drift must be finite");
  if (!std::isfinite(spec_.bias)) throw std::invalid_argument("noise: bias must be finite");
}

double NoiseGenerator::next(double t_s) {
  double v = spec_.bias + spec_.drift_per_s * t_s;
  if (spec_.white_rms > 0.0) v += spec_.white_rms * white_.normal();
  if (spec_.random_walk_per_sqrt_s > 0.0) {
    if (started_) {
      const double dt = std::max(0.0, t_s - last_t_s_);
      walk_value_ += spec_.random_walk_per_sqrt_s * std::sqrt(dt) * walk_.normal();
    }
    v += walk_value_;
  }
  started_ = true;
  last_t_s_ = t_s;
  return v;
}

}  // namespace sweepbench::sim
