#include "daemon/session/bench_session.h"

#include <stdexcept>
#include <thread>

namespace sweepbench::daemon {

namespace {}  // namespace

nlohmann::json counters_object(const std::vector<std::pair<std::string, std::uint64_t>>& c) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [k, v] : c) j[k] = v;
  return j;
}

BenchSession::BenchSession(const BenchConfig& bench, DeviceFactory& factory, Options options)
    : bench_(bench), options_(options), rate_buf_(), angle_buf_(8192) {
  imu_ = factory.make_imu();
  if (!imu_) throw std::runtime_error("bench config: no imu");
  if (options_.adc && bench_.adc) adc_ = factory.make_adc();
  if (options_.table && bench_.table) table_ = factory.make_table();
  if (bench_.gpio) gpio_ = factory.make_gpio();
  strobed_ = gpio_ && bench_.gpio->imu_strobe;
}

BenchSession::~BenchSession() {
  // Whatever is still up goes down in the safe order; the samples have nowhere to go now.
  (void)teardown({});
}

void BenchSession::configure() {
  drivers::throw_if_failed(imu_->configure());
  if (adc_) drivers::throw_if_failed(adc_->configure());
  if (table_) drivers::throw_if_failed(table_->configure());
  if (gpio_) drivers::throw_if_failed(gpio_->configure());
  // The e-stop input stops the table straight from the GPIO event thread.
  if (gpio_ && table_ && bench_.gpio->estop) estop_.emplace(*gpio_, *table_);
  imu_source_.emplace(*imu_, gpio_.get(), strobed_, bench_.imu.latency_s);
}

void BenchSession::activate() {
  if (!imu_source_) throw std::logic_error("BenchSession::activate() before configure()");
  active_ = true;  // from the first activation on, teardown() has work to do
  if (gpio_)
    drivers::throw_if_failed(gpio_->activate());  // first, so the first samples find their edges
  drivers::throw_if_failed(imu_->activate());
  if (adc_) drivers::throw_if_failed(adc_->activate());
  if (table_) drivers::throw_if_failed(table_->activate());
  activated_at_ = std::chrono::steady_clock::now();
  quiet_windows_ = 0;
  settle_timed_out_ = false;
}

bool BenchSession::settle_window() {
  const double imu_hz = options_.imu_rate_hz;
  const double adc_hz = adc_ ? adc_->sampling_frequency_hz() : 0.0;
  std::uint64_t imu_n = 0, adc_n = 0;
  const auto window_end = std::chrono::steady_clock::now() + std::chrono::milliseconds(50);
  while (std::chrono::steady_clock::now() < window_end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    const auto [imu, adc] = pop({}, false);
    imu_n += imu;
    adc_n += adc;
  }
  imu_discarded_ += imu_n;
  adc_discarded_ += adc_n;
  constexpr double kWindowS = 0.05;
  const bool imu_paced = imu_hz <= 0 || static_cast<double>(imu_n) <= 1.5 * imu_hz * kWindowS + 4;
  const bool adc_paced = adc_hz <= 0 || static_cast<double>(adc_n) <= 1.5 * adc_hz * kWindowS + 16;
  quiet_windows_ = imu_paced && adc_paced ? quiet_windows_ + 1 : 0;
  const auto since = std::chrono::steady_clock::now() - activated_at_;
  if (quiet_windows_ >= 2 && since >= kSettleMin) return true;
  if (since < kSettleMax) return false;
  settle_timed_out_ = true;
  return true;
}

void BenchSession::drain(const SampleSink& sink) {
  const auto [imu, adc] = pop(sink, false);
  imu_samples_ += imu;
  adc_samples_ += adc;
}

std::pair<std::uint64_t, std::uint64_t> BenchSession::pop(const SampleSink& sink, bool final) {
  if (!imu_source_) return {0, 0};
  if (final)
    imu_source_->finish(rate_buf_);
  else
    imu_source_->pop(rate_buf_);
  const std::uint64_t imu = rate_buf_.size();
  if (imu > 0 && sink.rates) sink.rates(rate_buf_.data(), rate_buf_.size());
  std::uint64_t adc = 0;
  if (!adc_) return {imu, adc};
  std::size_t n;
  while ((n = adc_->samples().pop_bulk(angle_buf_.data(), angle_buf_.size())) > 0) {
    if (sink.angles) sink.angles(angle_buf_.data(), n);
    adc += n;
  }
  return {imu, adc};
}

std::vector<std::string> BenchSession::teardown(const SampleSink& sink) {
  std::vector<std::string> problems;
  if (!active_) return problems;
  active_ = false;
  auto down = [&](drivers::Device* d) {
    if (d == nullptr) return;
    const auto s = d->deactivate();
    if (!s.ok) problems.push_back(s.message);
  };
  down(table_.get());  // stops the table (tried even when its link looks dead)
  down(adc_.get());
  down(imu_.get());
  const auto [imu, adc] = pop(sink, true);
  imu_samples_ += imu;
  adc_samples_ += adc;
  down(gpio_.get());
  return problems;
}

nlohmann::json BenchSession::counters() const {
  nlohmann::json c = {{"imu", counters_object(imu_->counters())}};
  if (adc_) c["adc"] = counters_object(adc_->counters());
  if (table_) c["table"] = counters_object(table_->counters());
  if (gpio_) c["gpio"] = counters_object(gpio_->counters());
  if (imu_source_ && imu_source_->strobed()) c["strobe"] = imu_source_->counters();
  if (estop_) c["estop"] = {{"trips", estop_->trips()}, {"failures", estop_->failures()}};
  return c;
}

}  // namespace sweepbench::daemon
