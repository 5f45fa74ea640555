#include "daemon/run/live_bode.h"

#include <chrono>
#include <cmath>
#include <limits>

#include "drivers/threads.h"
#include "dsp/bode_metrics.h"
#include "dsp/clock_model.h"

namespace sweepbench::daemon {

namespace {

using drivers::AngleSample;
using drivers::RateSample;

std::int64_t imu_time(const RateSample& s) {
  return s.t_strobe_ns >= 0   ? s.t_strobe_ns
         : s.t_kernel_ns >= 0 ? s.t_kernel_ns
                              : s.t_host_before_ns;
}

std::int64_t adc_time(const AngleSample& s) {
  return s.t_device_ns >= 0 ? s.t_device_ns : s.t_host_before_ns;
}

// Appends `value` at `index` to `out`, NaN for the slots a gap skipped (a counter reset: the
// live curve just skips back).
template <typename Index>
void append_at(std::vector<double>& out, Index& next, Index index, double value) {
  if (index < next) return;
  while (next < index && out.size() < 100000) {
    out.push_back(std::numeric_limits<double>::quiet_NaN());
    ++next;
  }
  out.push_back(value);
  next = index + 1;
}

}  // namespace

// ---- LiveBode -----------------------------------------------------------------------------

LiveBode::LiveBode(const dsp::BodeOptions& options, int axis, int sign, double imu_latency_s,
                   double adc_latency_s)
    : options_(options),
      axis_(axis),
      sign_(sign),
      imu_latency_s_(imu_latency_s),
      adc_latency_s_(adc_latency_s) {}

LiveBode::~LiveBode() = default;

void LiveBode::add(const RateSample* s, std::size_t n) {
  if (failed_) return;
  imu_.insert(imu_.end(), s, s + n);
  step();
}

void LiveBode::add(const AngleSample* s, std::size_t n) {
  if (failed_) return;
  adc_.insert(adc_.end(), s, s + n);
  step();
}

void LiveBode::finish() {
  if (!analyzer_ || failed_) return;
  guarded([&] { analyzer_->finish(); });
}

std::vector<dsp::BodePoint> LiveBode::take() {
  if (!analyzer_ || failed_) return {};
  dsp::BodeAnalyzer::Batch batch;
  guarded([&] { batch = analyzer_->take_new_points(); });
  batch.append_to(all_);
  return std::move(batch.points);
}

std::optional<double> LiveBode::bandwidth_hz() const {
  if (all_.size() < 8) return std::nullopt;
  return dsp::summarise_bode(all_).bandwidth_hz;
}

template <typename F>
void LiveBode::guarded(F&& f) {
  try {
    f();
  } catch (const std::exception& e) {
    failed_ = true;
    problem_ = std::string("live analysis stopped: ") + e.what();
  } catch (...) {
    failed_ = true;
    problem_ = "live analysis stopped: unknown exception";
  }
}

double LiveBode::to_s(std::int64_t ns, double latency_s) const {
  return static_cast<double>(ns - origin_ns_) * 1e-9 - latency_s;
}

void LiveBode::step() {
  if (!analyzer_) {
    if (imu_.size() < 64 || adc_.size() < 64) return;
    if (origin_ns_ == 0)
      origin_ns_ = std::min(imu_.front().t_host_before_ns, adc_.front().t_host_before_ns);
    const double span_s =
        std::min(to_s(imu_time(imu_.back()), 0) - to_s(imu_time(imu_.front()), 0),
                 to_s(adc_time(adc_.back()), 0) - to_s(adc_time(adc_.front()), 0));
    if (span_s < 0.5) return;
    guarded([&] { start(); });
    if (failed_) return;
  }
  guarded([&] { push(); });
}

void LiveBode::start() {
  std::vector<double> index, t;
  for (const auto& s : imu_) {
    index.push_back(s.counter);
    t.push_back(to_s(imu_time(s), imu_latency_s_));
  }
  dsp::ClockFitOptions o;
  o.delay_model =
      imu_.front().t_strobe_ns >= 0 ? dsp::DelayModel::symmetric : dsp::DelayModel::one_sided;
  const dsp::ClockFit imu_fit = dsp::fit_clock(index, t, o);
  index.clear();
  t.clear();
  for (const auto& s : adc_) {
    index.push_back(static_cast<double>(s.index));
    t.push_back(to_s(adc_time(s), adc_latency_s_));
  }
  o.delay_model =
      adc_.front().t_device_ns >= 0 ? dsp::DelayModel::symmetric : dsp::DelayModel::one_sided;
  const dsp::ClockFit adc_fit = dsp::fit_clock(index, t, o);
  imu_next_ = imu_.front().counter;
  adc_next_ = adc_.front().index;
  analyzer_ = std::make_unique<dsp::BodeAnalyzer>(
      options_, dsp::StreamGrid{adc_fit.time_s(static_cast<double>(adc_next_)), adc_fit.period_s},
      dsp::StreamGrid{imu_fit.time_s(imu_next_), imu_fit.period_s});
}

void LiveBode::push() {
  values_.clear();
  for (const auto& s : imu_) append_at(values_, imu_next_, s.counter, sign_ * s.rate_dps[axis_]);
  imu_.clear();
  if (!values_.empty()) analyzer_->push_response(values_);
  values_.clear();
  for (const auto& s : adc_) append_at(values_, adc_next_, s.index, s.angle_deg);
  adc_.clear();
  if (!values_.empty()) analyzer_->push_reference(values_);
}

// ---- LiveWorker ---------------------------------------------------------------------------

LiveWorker::LiveWorker(const dsp::BodeOptions& options, int axis, int sign, double imu_latency_s,
                       double adc_latency_s)
    : live_(options, axis, sign, imu_latency_s, adc_latency_s),
      bandwidth_hz_(std::numeric_limits<double>::quiet_NaN()),
      imu_buf_(4096),
      adc_buf_(8192),
      thread_(&LiveWorker::loop, this) {}

LiveWorker::~LiveWorker() {
  finish();
}

void LiveWorker::add(const RateSample* s, std::size_t n) {
  const std::size_t pushed = imu_ring_.push_bulk(s, n);
  if (pushed < n) dropped_.fetch_add(n - pushed, std::memory_order_relaxed);
}

void LiveWorker::add(const AngleSample* s, std::size_t n) {
  const std::size_t pushed = adc_ring_.push_bulk(s, n);
  if (pushed < n) dropped_.fetch_add(n - pushed, std::memory_order_relaxed);
}

void LiveWorker::finish() {
  if (joined_) return;
  finishing_ = true;
  thread_.join();
  joined_ = true;
}

std::vector<LivePoint> LiveWorker::take() {
  std::vector<LivePoint> out;
  LivePoint p;
  while (point_ring_.try_pop(p)) out.push_back(p);
  return out;
}

std::optional<double> LiveWorker::bandwidth_hz() const {
  const double bw = bandwidth_hz_.load();
  if (std::isnan(bw)) return std::nullopt;
  return bw;
}

std::string LiveWorker::problem() const {
  return joined_ ? live_.problem() : std::string();
}

void LiveWorker::loop() {
  (void)drivers::apply_thread_spec(drivers::ThreadId::analysis);
  while (true) {
    const bool last = finishing_.load();  // read first: what was pushed before it is seen below
    evaluate(last);
    if (last) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

void LiveWorker::evaluate(bool last) {
  std::size_t n;
  while ((n = imu_ring_.pop_bulk(imu_buf_.data(), imu_buf_.size())) > 0)
    live_.add(imu_buf_.data(), n);
  while ((n = adc_ring_.pop_bulk(adc_buf_.data(), adc_buf_.size())) > 0)
    live_.add(adc_buf_.data(), n);
  if (last) live_.finish();
  const auto got = live_.take();
  for (const auto& p : got)
    if (!point_ring_.try_push({p.f_hz, p.mag_db, p.phase_deg, p.snr_db, p.valid}))
      break;  // nobody takes them: the count still says how many
  if (!got.empty())
    if (const auto bw = live_.bandwidth_hz()) bandwidth_hz_ = *bw;
  count_ = live_.points();
}

}  // namespace sweepbench::daemon
