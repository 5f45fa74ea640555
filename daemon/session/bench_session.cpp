#include "daemon/session/bench_session.h"

#include <stdexcept>
#include <thread>

namespace sweepbench::daemon {

nlohmann::json counters_object(const std::vector<std::pair<std::string, std::uint64_t>>& c) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [k, v] : c) j[k] = v;
  return j;
}

BenchSession::BenchSession(const BenchConfig& bench, DeviceFactory& factory, Options options)
    : bench_(bench), options_(options), rate_buf_(), angle_buf_(8192) {
  for (std::size_t i = 0; i < bench_.imus.size(); ++i) {
    imus_.push_back(factory.make_imu(i));
    if (!imus_.back()) throw std::runtime_error("bench config: no " + bench_.imus[i].stream_name());
  }
  imus_stats_.resize(imus_.size());
  if (options_.adc && bench_.adc) adc_ = factory.make_adc();
  if (options_.table && bench_.table) table_ = factory.make_table();
  if (bench_.gpio) gpio_ = factory.make_gpio();
  // The strobe line times one IMU (the bench config refuses it with several).
  strobed_ = gpio_ && bench_.gpio->imu_strobe && imus_.size() == 1;
}

BenchSession::~BenchSession() {
  // Whatever is still up goes down in the safe order; the samples have nowhere to go now.
  (void)teardown({});
}

void BenchSession::configure() {
  for (auto& imu : imus_) drivers::throw_if_failed(imu->configure());
  if (adc_) drivers::throw_if_failed(adc_->configure());
  if (table_) drivers::throw_if_failed(table_->configure());
  if (gpio_) drivers::throw_if_failed(gpio_->configure());
  // The e-stop input stops the table straight from the GPIO event thread.
  if (gpio_ && table_ && bench_.gpio->estop) estop_.emplace(*gpio_, *table_);
  imu_sources_.clear();
  imu_sources_.reserve(imus_.size());
  for (std::size_t i = 0; i < imus_.size(); ++i)
    imu_sources_.emplace_back(*imus_[i], gpio_.get(), strobed_, bench_.imus[i].latency_s);
}

void BenchSession::activate() {
  if (imu_sources_.empty()) throw std::logic_error("BenchSession::activate() before configure()");
  active_ = true;  // from the first activation on, teardown() has work to do
  if (gpio_)
    drivers::throw_if_failed(gpio_->activate());  // first, so the first samples find their edges
  for (auto& imu : imus_) drivers::throw_if_failed(imu->activate());
  if (adc_) drivers::throw_if_failed(adc_->activate());
  if (table_) drivers::throw_if_failed(table_->activate());
  activated_at_ = std::chrono::steady_clock::now();
  quiet_windows_ = 0;
  settle_timed_out_ = false;
}

bool BenchSession::settle_window() {
  const double adc_hz = adc_ ? adc_->sampling_frequency_hz() : 0.0;
  std::uint64_t adc_n = 0;
  const auto window_end = std::chrono::steady_clock::now() + std::chrono::milliseconds(50);
  while (std::chrono::steady_clock::now() < window_end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    adc_n += pop({}, false);
  }
  adc_discarded_ += adc_n;
  constexpr double kWindowS = 0.05;
  bool paced = adc_hz <= 0 || static_cast<double>(adc_n) <= 1.5 * adc_hz * kWindowS + 16;
  for (std::size_t i = 0; i < imus_.size(); ++i) {
    const double hz = i == 0 ? options_.imu_rate_hz : bench_.imus[i].nominal_rate_hz.value_or(0.0);
    const auto n = static_cast<double>(imus_stats_[i].popped);
    paced = paced && (hz <= 0 || n <= 1.5 * hz * kWindowS + 4);
  }
  account(true);
  quiet_windows_ = paced ? quiet_windows_ + 1 : 0;
  const auto since = std::chrono::steady_clock::now() - activated_at_;
  if (quiet_windows_ >= 2 && since >= kSettleMin) return true;
  if (since < kSettleMax) return false;
  settle_timed_out_ = true;
  return true;
}

void BenchSession::drain(const SampleSink& sink) {
  adc_samples_ += pop(sink, false);
  account(false);
}

void BenchSession::account(bool discarded) {
  for (ImuStats& s : imus_stats_) {
    (discarded ? s.discarded : s.handed) += s.popped;
    s.popped = 0;
  }
}

std::uint64_t BenchSession::imu_samples() const {
  std::uint64_t n = 0;
  for (const ImuStats& s : imus_stats_) n += s.handed;
  return n;
}

std::uint64_t BenchSession::imu_discarded() const {
  std::uint64_t n = 0;
  for (const ImuStats& s : imus_stats_) n += s.discarded;
  return n;
}

std::uint64_t BenchSession::pop(const SampleSink& sink, bool final) {
  if (imu_sources_.empty()) return 0;
  for (std::size_t i = 0; i < imu_sources_.size(); ++i) {
    if (final)
      imu_sources_[i].finish(rate_buf_);
    else
      imu_sources_[i].pop(rate_buf_);
    imus_stats_[i].popped += rate_buf_.size();
    if (!rate_buf_.empty() && sink.rates) sink.rates(i, rate_buf_.data(), rate_buf_.size());
  }
  std::uint64_t adc = 0;
  if (!adc_) return adc;
  std::size_t n;
  while ((n = adc_->samples().pop_bulk(angle_buf_.data(), angle_buf_.size())) > 0) {
    if (sink.angles) sink.angles(angle_buf_.data(), n);
    adc += n;
  }
  return adc;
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
  for (auto& imu : imus_) down(imu.get());
  adc_samples_ += pop(sink, true);
  account(false);
  down(gpio_.get());
  return problems;
}

nlohmann::json BenchSession::counters() const {
  nlohmann::json c = nlohmann::json::object();
  for (std::size_t i = 0; i < imus_.size(); ++i)
    c[bench_.imus[i].stream_name()] = counters_object(imus_[i]->counters());
  if (adc_) c["adc"] = counters_object(adc_->counters());
  if (table_) c["table"] = counters_object(table_->counters());
  if (gpio_) c["gpio"] = counters_object(gpio_->counters());
  if (!imu_sources_.empty() && imu_sources_.front().strobed())
    c["strobe"] = imu_sources_.front().counters();
  if (estop_) c["estop"] = {{"trips", estop_->trips()}, {"failures", estop_->failures()}};
  return c;
}

}  // namespace sweepbench::daemon
