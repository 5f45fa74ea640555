#include "sim/bench_world.h"

#include <time.h>

#include <cerrno>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>

namespace sweepbench::sim {

BenchWorld::BenchWorld() : epoch_ns_(drivers::monotonic_ns()) {}

std::shared_ptr<const BenchWorld::Episodes> BenchWorld::snapshot() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return episodes_;
}

TableMotion::State BenchWorld::table_state(double t_s) const {
  const std::shared_ptr<const Episodes> eps = snapshot();
  TableMotion::State sum;
  for (const Episode& e : *eps) {
    const double tau = t_s - e.t_start_s;
    if (tau < 0.0 || tau > e.motion->end_s()) continue;
    if (t_s >= e.t_stop_s + e.stop_ramp_s) continue;
    const TableMotion::State m = e.motion->state(tau);
    double c = 1.0;
    double c_dot = 0.0;
    if (t_s > e.t_stop_s) {
      const double x = std::numbers::pi * (t_s - e.t_stop_s) / e.stop_ramp_s;
      c = 0.5 * (1.0 + std::cos(x));
      c_dot = -0.5 * std::numbers::pi / e.stop_ramp_s * std::sin(x);
    }
    sum.angle_deg += m.angle_deg * c;
    sum.rate_dps += m.rate_dps * c + m.angle_deg * c_dot;
  }
  return sum;
}

AnalyticSignal BenchWorld::rate_signal() const {
  AnalyticSignal s;
  s.value = [this](double t_s) { return t_s < 0.0 ? 0.0 : table_state(t_s).rate_dps; };
  // Breakpoints of commanded motion are not known in advance; the quadrature then integrates
  // across the few kinks of a sweep (start/end of the sweep proper) unsplit, an error far below
  // the noise of any scenario (see docs/benchsim.md).
  s.zero_before_s = 0.0;
  return s;
}

double BenchWorld::start_motion(TableMotion motion) {
  const double t0 = now_s() + kControlLead_s;
  std::lock_guard<std::mutex> lock(mutex_);
  auto next = std::make_shared<Episodes>();
  // Keep only episodes that still move at t0 (there is at most one: the table refuses a start
  // while running, but a fading stop may overlap).
  for (const Episode& e : *episodes_) {
    if (e.t_start_s + e.motion->end_s() > t0 && e.t_stop_s + e.stop_ramp_s > t0)
      next->push_back(e);
  }
  next->push_back(Episode{t0, std::make_shared<const TableMotion>(std::move(motion)),
                          std::numeric_limits<double>::infinity(), 1.0});
  episodes_ = std::move(next);
  return t0;
}

double BenchWorld::stop_motion(double ramp_s) {
  const double t_stop = now_s() + kControlLead_s;
  double at_rest = t_stop;
  std::lock_guard<std::mutex> lock(mutex_);
  auto next = std::make_shared<Episodes>(*episodes_);
  for (Episode& e : *next) {
    if (e.t_stop_s <= t_stop) {  // already stopping: keep the earlier stop
      at_rest = std::max(at_rest, e.t_stop_s + e.stop_ramp_s);
      continue;
    }
    if (e.t_start_s + e.motion->end_s() <= t_stop) continue;  // already finished
    e.t_stop_s = t_stop;
    e.stop_ramp_s = ramp_s;
    at_rest = std::max(at_rest, std::min(t_stop + ramp_s, e.t_start_s + e.motion->end_s()));
  }
  episodes_ = std::move(next);
  return at_rest;
}

SteadyTicker::SteadyTicker(std::int64_t period_ns)
    : period_ns_(period_ns), next_ns_(drivers::monotonic_ns() + period_ns) {}

void SteadyTicker::wait() {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(next_ns_ / 1'000'000'000);
  ts.tv_nsec = static_cast<long>(next_ns_ % 1'000'000'000);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
  const std::int64_t now = drivers::monotonic_ns();
  const std::int64_t late = now - next_ns_;
  ++lateness_.ticks;
  late_sum_ns_ += static_cast<double>(late);
  lateness_.mean_late_ns = late_sum_ns_ / static_cast<double>(lateness_.ticks);
  if (late > lateness_.max_late_ns) lateness_.max_late_ns = late;
  if (late > period_ns_) ++lateness_.late_ticks;
  next_ns_ += period_ns_;
  if (now - next_ns_ > kMaxBehind * period_ns_) {
    const std::int64_t skipped = (now - next_ns_) / period_ns_;
    lateness_.skipped_ticks += static_cast<std::uint64_t>(skipped);
    next_ns_ += skipped * period_ns_;
  }
}

std::string lateness_json(const std::string& device, const SteadyTicker::Lateness& l,
                          const std::string& position) {
  const std::string who = position.empty() ? device : device + "\",\"position\":\"" + position;
  char buf[360];
  std::snprintf(buf, sizeof buf,
                "{\"device\":\"%s\",\"ticks\":%llu,\"late_ticks\":%llu,\"skipped_ticks\":%llu,"
                "\"max_late_ms\":%.3f,\"mean_late_ms\":%.4f}",
                who.c_str(), static_cast<unsigned long long>(l.ticks),
                static_cast<unsigned long long>(l.late_ticks),
                static_cast<unsigned long long>(l.skipped_ticks),
                static_cast<double>(l.max_late_ns) * 1e-6, l.mean_late_ns * 1e-6);
  return buf;
}

}  // namespace sweepbench::sim
