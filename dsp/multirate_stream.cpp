#include "dsp/multirate_stream.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

namespace sweepbench::dsp {
namespace {
constexpr std::size_t kTrimSlack = 1u << 12;  // erase stale samples in chunks of at least this
}

MultirateStream::MultirateStream(StreamGrid grid, std::size_t levels) {
  if (levels < 1) throw std::invalid_argument("MultirateStream: at least one level");
  if (!(grid.dt_s > 0.0)) throw std::invalid_argument("MultirateStream: dt_s must be > 0");
  levels_.resize(levels);
  levels_[0].grid = grid;
  for (std::size_t l = 1; l < levels; ++l) {
    const StreamGrid& below = levels_[l - 1].grid;
    levels_[l].grid = {below.t0_s + 0.5 * below.dt_s, 2.0 * below.dt_s};
  }
}

void MultirateStream::push(std::span<const double> values) {
  Level& base = levels_[0];
  base.values.insert(base.values.end(), values.begin(), values.end());
  base.pushed += values.size();
  // Carry complete pairs up: level l+1 holds floor(pushed_l / 2) samples.
  for (std::size_t l = 0; l + 1 < levels_.size(); ++l) {
    Level& lo = levels_[l];
    Level& hi = levels_[l + 1];
    while (2 * hi.pushed + 1 < lo.pushed) {
      const unsigned long long a = 2 * hi.pushed;  // absolute indices in level l
      const double va = lo.values[lo.head + static_cast<std::size_t>(a - lo.first)];
      const double vb = lo.values[lo.head + static_cast<std::size_t>(a + 1 - lo.first)];
      hi.values.push_back(0.5 * (va + vb));  // NaN if either is missing
      ++hi.pushed;
    }
  }
}

void MultirateStream::trim_before(double t_s) {
  for (std::size_t l = 0; l < levels_.size(); ++l) {
    Level& lv = levels_[l];
    const double n = std::floor((t_s - lv.grid.t0_s) / lv.grid.dt_s);
    if (!(n > static_cast<double>(lv.first))) continue;
    // Keep the pair a higher level still has to average (its first element must stay).
    unsigned long long keep_from = static_cast<unsigned long long>(n);
    if (l + 1 < levels_.size()) keep_from = std::min(keep_from, 2 * levels_[l + 1].pushed);
    if (keep_from <= lv.first) continue;
    const auto drop =
        std::min<unsigned long long>(keep_from - lv.first, lv.values.size() - lv.head);
    if (drop < (kTrimSlack >> std::min<std::size_t>(l, 6))) continue;
    lv.head += static_cast<std::size_t>(drop);
    lv.first += drop;
    if (2 * lv.head >= lv.values.size()) {
      lv.values.erase(lv.values.begin(), lv.values.begin() + static_cast<std::ptrdiff_t>(lv.head));
      lv.head = 0;
    }
  }
}

UniformView MultirateStream::view(std::size_t level) const {
  const Level& lv = levels_.at(level);
  return {lv.grid.t0_s + lv.grid.dt_s * static_cast<double>(lv.first), lv.grid.dt_s,
          std::span<const double>(lv.values).subspan(lv.head)};
}

double MultirateStream::t_end_s() const {
  const Level& base = levels_[0];
  return base.grid.t0_s + base.grid.dt_s * static_cast<double>(base.pushed);
}

std::size_t MultirateStream::buffered_samples() const {
  std::size_t n = 0;
  for (const auto& lv : levels_) n += lv.values.size() - lv.head;
  return n;
}

std::size_t MultirateStream::level_for_rate(double min_rate_hz) const {
  std::size_t best = 0;
  for (std::size_t l = 0; l < levels_.size(); ++l)
    if (1.0 / levels_[l].grid.dt_s >= min_rate_hz) best = l;
  return best;
}

double MultirateStream::gain(std::size_t level, double f_hz) const {
  double g = 1.0;
  for (std::size_t i = 0; i < level; ++i)
    g *= std::cos(std::numbers::pi * f_hz * levels_[i].grid.dt_s);
  return g;
}

std::complex<double> MultirateStream::gain(std::size_t level,
                                           std::complex<double> log_derivative) const {
  std::complex<double> g = 1.0;
  for (std::size_t i = 0; i < level; ++i)
    g *= std::cosh(0.5 * levels_[i].grid.dt_s * log_derivative);
  return g;
}

std::complex<double> MultirateStream::log_gain_rate(
    std::size_t level, std::complex<double> log_derivative,
    std::complex<double> log_derivative_rate) const {
  // d/db ln cosh(d D) = d tanh(d D) dD/db
  std::complex<double> s = 0.0;
  for (std::size_t i = 0; i < level; ++i) {
    const double d = 0.5 * levels_[i].grid.dt_s;
    s += d * std::tanh(d * log_derivative) * log_derivative_rate;
  }
  return s;
}

}  // namespace sweepbench::dsp
