#include "tests/support/device_twins.h"

#include <chrono>
#include <cmath>
#include <numbers>

#include "drivers/monotonic_clock.h"
#include "drivers/motion_limits.h"

namespace sweepbench::testing {

namespace {

using drivers::DeviceStatus;
using drivers::LifecycleState;
using drivers::monotonic_ns;
constexpr double kTwoPi = 2.0 * std::numbers::pi;

}  // namespace

// ---- TwinMotion ----------------------------------------------------------------------------

void TwinMotion::start(const drivers::SweepCommand& sweep, std::int64_t t_ns) {
  std::lock_guard lock(mutex_);
  sweep_ = sweep;
  start_ns_ = t_ns;
  stop_ns_ = -1;
  ramp_s_ = kRampS;
  started_ = true;
}

void TwinMotion::stop(std::int64_t t_ns, bool immediate) {
  std::lock_guard lock(mutex_);
  if (!started_) return;
  if (stop_ns_ < 0 || (immediate && ramp_s_ > 0)) {
    if (stop_ns_ < 0) stop_ns_ = t_ns;
    if (immediate) ramp_s_ = 0.0;
  }
}

double TwinMotion::total_s() const {
  return sweep_.preroll_s + sweep_.duration_s + sweep_.postroll_s;
}

TwinMotion::State TwinMotion::at(std::int64_t t_ns) const {
  State s;
  if (!started_ || t_ns < start_ns_) return s;
  const double t = static_cast<double>(t_ns - start_ns_) * 1e-9;
  if (t > total_s()) return s;
  const double f0 = sweep_.f_start_hz, f1 = sweep_.f_end_hz, T = sweep_.duration_s;
  const double pre = sweep_.preroll_s;
  const bool log = sweep_.mode == drivers::SweepModeCode::logarithmic;
  const double k = f1 / f0;
  auto sweep_phase = [&](double tau) {
    return log ? kTwoPi * f0 * T / std::log(k) * (std::pow(k, tau / T) - 1.0)
               : kTwoPi * (f0 * tau + (f1 - f0) * tau * tau / (2.0 * T));
  };
  if (t < pre) {
    s.phi = kTwoPi * f0 * t;
    s.f_hz = f0;
  } else if (t < pre + T) {
    const double tau = t - pre;
    s.phi = kTwoPi * f0 * pre + sweep_phase(tau);
    s.f_hz = log ? f0 * std::pow(k, tau / T) : f0 + (f1 - f0) * tau / T;
    s.df_hz_s = log ? s.f_hz * std::log(k) / T : (f1 - f0) / T;
  } else {
    s.phi = kTwoPi * f0 * pre + sweep_phase(T) + kTwoPi * f1 * (t - pre - T);
    s.f_hz = f1;
  }
  s.gain = 1.0;
  if (stop_ns_ >= 0 && t_ns >= stop_ns_) {
    const double since = static_cast<double>(t_ns - stop_ns_) * 1e-9;
    s.gain = ramp_s_ > 0 ? std::max(0.0, 1.0 - since / ramp_s_) : 0.0;
    s.dgain_s = s.gain > 0 ? -1.0 / ramp_s_ : 0.0;
  }
  return s;
}

double TwinMotion::angle_deg(std::int64_t t_ns) const {
  std::lock_guard lock(mutex_);
  const State s = at(t_ns);
  if (s.gain == 0.0) return 0.0;
  const bool dps = sweep_.amplitude_unit == drivers::AmplitudeUnitCode::dps;
  const double a = dps ? sweep_.amplitude / (kTwoPi * s.f_hz) : sweep_.amplitude;
  return s.gain * a * std::sin(s.phi);
}

double TwinMotion::rate_dps(std::int64_t t_ns) const {
  std::lock_guard lock(mutex_);
  const State s = at(t_ns);
  if (s.gain == 0.0) return 0.0;
  const bool dps = sweep_.amplitude_unit == drivers::AmplitudeUnitCode::dps;
  const double a = dps ? sweep_.amplitude / (kTwoPi * s.f_hz) : sweep_.amplitude;
  const double da = dps ? -sweep_.amplitude * s.df_hz_s / (kTwoPi * s.f_hz * s.f_hz) : 0.0;
  // d/dt [g a sin(phi)], exactly.
  return (s.dgain_s * a + s.gain * da) * std::sin(s.phi) +
         s.gain * a * kTwoPi * s.f_hz * std::cos(s.phi);
}

bool TwinMotion::moving(std::int64_t t_ns) const {
  std::lock_guard lock(mutex_);
  return at(t_ns).gain > 0.0;
}

bool TwinMotion::completed(std::int64_t t_ns) const {
  std::lock_guard lock(mutex_);
  return started_ && stop_ns_ < 0 && static_cast<double>(t_ns - start_ns_) * 1e-9 > total_s();
}

double TwinMotion::current_freq_hz(std::int64_t t_ns) const {
  std::lock_guard lock(mutex_);
  return at(t_ns).f_hz;
}

// ---- TwinTable -----------------------------------------------------------------------------

TwinTable::TwinTable(std::shared_ptr<TwinMotion> motion, drivers::MotionLimits limits,
                     std::string fail)
    : motion_(std::move(motion)), limits_(limits), fail_(std::move(fail)) {}

DeviceStatus TwinTable::configure() {
  if (!fail_.empty()) {
    lifecycle_ = LifecycleState::error;
    return DeviceStatus::failure(fail_);
  }
  lifecycle_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

DeviceStatus TwinTable::activate() {
  if (lifecycle_.load() != LifecycleState::inactive)
    return DeviceStatus::failure("table-twin: activate() before configure()");
  lifecycle_ = LifecycleState::active;
  return DeviceStatus::success();
}

DeviceStatus TwinTable::deactivate() {
  // The real driver stops the table on deactivate, tried even when the link looks dead.
  (void)stop();
  if (lifecycle_.load() == LifecycleState::active) lifecycle_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

std::vector<std::pair<std::string, std::uint64_t>> TwinTable::counters() const {
  return {{"stops_sent", stops_.load()}};
}

drivers::IoStatus TwinTable::read_status(drivers::TableSnapshot& out) {
  out = snapshot();
  return drivers::IoStatus::ok;
}

drivers::TableSnapshot TwinTable::snapshot() const {
  const std::int64_t now = monotonic_ns();
  drivers::TableSnapshot s;
  s.io = drivers::IoStatus::ok;
  s.connected = true;
  s.read_ns = now;
  s.table_limits = limits_;
  s.current_freq_hz = motion_->current_freq_hz(now);
  s.angle_deg = motion_->angle_deg(now);
  s.fault_code = fault_code_.load();
  if (estopped_.load())
    s.state = drivers::TableState::estopped;
  else if (s.fault_code != 0)
    s.state = drivers::TableState::fault;
  else if (motion_->moving(now))
    s.state = drivers::TableState::running;
  else
    s.state = motion_->completed(now) ? drivers::TableState::done : drivers::TableState::idle;
  s.state_raw = static_cast<std::uint16_t>(*s.state);
  return s;
}

DeviceStatus TwinTable::start_sweep(const drivers::SweepCommand& sweep) {
  if (const std::string why = drivers::check_sweep(sweep, limits_); !why.empty())
    return DeviceStatus::failure("table-twin: " + why);
  if (estopped_.load() || fault_code_.load() != 0)
    return DeviceStatus::failure("table-twin: start refused: the table is in fault or e-stopped");
  motion_->start(sweep, monotonic_ns());
  motion_->sweeps_started.fetch_add(1);
  return DeviceStatus::success();
}

DeviceStatus TwinTable::stop() {
  stops_.fetch_add(1);
  motion_->stop_commands.fetch_add(1);
  motion_->stop(monotonic_ns(), false);
  return DeviceStatus::success();
}

DeviceStatus TwinTable::estop() {
  motion_->estop_commands.fetch_add(1);
  motion_->stop(monotonic_ns(), true);
  estopped_ = true;
  return DeviceStatus::success();
}

DeviceStatus TwinTable::reset_fault() {
  estopped_ = false;
  fault_code_ = 0;
  return DeviceStatus::success();
}

void TwinTable::inject_fault(std::uint16_t fault_code) {
  // A table in fault stops itself (ramped), as benchsim's does.
  motion_->stop(monotonic_ns(), false);
  fault_code_ = fault_code;
}

void TwinTable::trigger_abort(const std::string& reason) {
  (void)stop();  // the driver has tried stop() when it calls back
  if (abort_) abort_(reason);
}

// ---- TwinStream ----------------------------------------------------------------------------

template <typename Sample, typename Base>
TwinStream<Sample, Base>::TwinStream(std::string name, std::shared_ptr<TwinMotion> motion,
                                     double rate_hz, std::string fail)
    : name_(std::move(name)),
      motion_(std::move(motion)),
      rate_hz_(rate_hz),
      fail_(std::move(fail)) {}

template <typename Sample, typename Base>
TwinStream<Sample, Base>::~TwinStream() {
  (void)TwinStream::deactivate();
}

template <typename Sample, typename Base>
DeviceStatus TwinStream<Sample, Base>::configure() {
  if (!fail_.empty()) {
    lifecycle_ = LifecycleState::error;
    return DeviceStatus::failure(fail_);
  }
  lifecycle_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

template <typename Sample, typename Base>
DeviceStatus TwinStream<Sample, Base>::activate() {
  if (lifecycle_.load() != LifecycleState::inactive)
    return DeviceStatus::failure(name_ + ": activate() before configure()");
  stopping_ = false;
  thread_ = std::thread(&TwinStream::run, this);
  lifecycle_ = LifecycleState::active;
  return DeviceStatus::success();
}

template <typename Sample, typename Base>
DeviceStatus TwinStream<Sample, Base>::deactivate() {
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
  if (lifecycle_.load() == LifecycleState::active) lifecycle_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

template <typename Sample, typename Base>
std::vector<std::pair<std::string, std::uint64_t>> TwinStream<Sample, Base>::counters() const {
  return {{"samples", produced_.load()}, {"overruns", overruns_.load()}};
}

template <typename Sample, typename Base>
void TwinStream<Sample, Base>::run() {
  const std::int64_t t0_ns = monotonic_ns();
  const double period_ns = 1e9 / rate_hz_;
  std::uint64_t next = 0;
  while (!stopping_.load()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    const std::int64_t now = monotonic_ns();
    while (producing()) {
      const auto t_ns =
          t0_ns + static_cast<std::int64_t>(std::llround(static_cast<double>(next) * period_ns));
      if (t_ns > now) break;
      if (ring_.try_push(make(next, t_ns)))
        produced_.fetch_add(1);
      else
        overruns_.fetch_add(1);
      ++next;
    }
  }
}

template class TwinStream<drivers::RateSample, drivers::RateStreamDevice>;
template class TwinStream<drivers::AngleSample, drivers::AngleStreamDevice>;

TwinImu::TwinImu(std::shared_ptr<TwinMotion> motion, double rate_hz, int axis, std::string fail)
    : TwinStream("imu-twin", std::move(motion), rate_hz, std::move(fail)), axis_(axis) {}

drivers::RateSample TwinImu::make(std::uint64_t index, std::int64_t t_ns) const {
  drivers::RateSample s;
  s.counter = static_cast<std::uint32_t>(index);
  s.t_host_before_ns = s.t_host_after_ns = t_ns;
  s.rate_dps[axis_] = motion_->rate_dps(t_ns);
  return s;
}

void TwinImu::lose_stream() {
  lost_ = true;
  if (on_lost_) on_lost_(drivers::IoStatus::timeout, "imu-twin: no frame for 200 ms");
}

TwinAdc::TwinAdc(std::shared_ptr<TwinMotion> motion, double rate_hz, std::string fail)
    : TwinStream("adc-twin", std::move(motion), rate_hz, std::move(fail)) {}

drivers::AngleSample TwinAdc::make(std::uint64_t index, std::int64_t t_ns) const {
  drivers::AngleSample s;
  s.index = index;
  s.t_host_before_ns = s.t_host_after_ns = s.t_device_ns = t_ns;
  s.angle_deg = motion_->angle_deg(t_ns);
  return s;
}

// ---- TwinGpio ------------------------------------------------------------------------------

TwinGpio::TwinGpio(std::string fail) : GpioLines(drivers::GpioConfig{}), fail_(std::move(fail)) {}

TwinGpio::~TwinGpio() {
  (void)TwinGpio::deactivate();
}

DeviceStatus TwinGpio::configure() {
  if (!fail_.empty()) {
    lifecycle_ = LifecycleState::error;
    return DeviceStatus::failure(fail_);
  }
  lifecycle_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

DeviceStatus TwinGpio::deactivate() {
  if (lifecycle_.load() != LifecycleState::active) return DeviceStatus::success();
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
  lifecycle_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

DeviceStatus TwinGpio::set_table_enable(bool) {
  return DeviceStatus::success();
}

void TwinGpio::press_estop() {
  pending_estops_.fetch_add(1);
}

void TwinGpio::run() {
  std::uint64_t seq = 0;
  while (!stopping_.load()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    for (; pending_estops_.load() > 0; pending_estops_.fetch_sub(1))
      deliver(
          {drivers::GpioLine::estop, drivers::GpioEdgeType::falling, true, monotonic_ns(), ++seq});
  }
}

// ---- TwinFactory ---------------------------------------------------------------------------

TwinFactory::TwinFactory(Options options) : options_(options) {}

std::string TwinFactory::take_failure(const std::string& device) {
  std::lock_guard lock(mutex_);
  for (auto it = failures_.begin(); it != failures_.end(); ++it) {
    if (it->first != device) continue;
    std::string m = it->second;
    failures_.erase(it);
    return m;
  }
  return "";
}

void TwinFactory::fail_configure(const std::string& device, const std::string& message) {
  std::lock_guard lock(mutex_);
  failures_.emplace_back(device, message);
}

std::unique_ptr<drivers::TableDevice> TwinFactory::make_table() {
  auto t = std::make_unique<TwinTable>(motion_, options_.limits, take_failure("table"));
  table_ = t.get();
  return t;
}

std::unique_ptr<drivers::AngleStreamDevice> TwinFactory::make_adc() {
  auto a = std::make_unique<TwinAdc>(motion_, options_.adc_rate_hz, take_failure("adc"));
  adc_ = a.get();
  return a;
}

std::unique_ptr<drivers::RateStreamDevice> TwinFactory::make_imu(std::size_t index) {
  auto i = std::make_unique<TwinImu>(motion_, options_.imu_rate_hz, options_.imu_axis,
                                     take_failure("imu"));
  if (index < imus_.size()) imus_[index] = i.get();
  return i;
}

std::unique_ptr<drivers::GpioLines> TwinFactory::make_gpio() {
  if (!options_.gpio) return nullptr;
  auto g = std::make_unique<TwinGpio>(take_failure("gpio"));
  gpio_ = g.get();
  return g;
}

daemon::BenchConfig twin_bench(const std::string& data_dir, bool gpio) {
  daemon::BenchConfig b;
  b.name = "twins (tests/support/device_twins.h)";
  b.data_dir = data_dir;
  b.storage.min_free_mb = 1;
  b.storage.reserve_mb = 1;
  b.adc = daemon::AdcConfig{};
  b.table = daemon::TableConfig{};
  if (gpio) {
    daemon::GpioBenchConfig g;
    g.backend = daemon::GpioBenchConfig::Backend::sim;
    g.estop = true;
    g.imu_strobe = false;
    b.gpio = g;
  }
  return b;
}

}  // namespace sweepbench::testing
