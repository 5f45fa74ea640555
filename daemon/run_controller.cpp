#include "daemon/run_controller.h"

#include <spdlog/spdlog.h>
#include <time.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>
#include <utility>

#include "daemon/bench_devices.h"
#include "daemon/disk.h"
#include "daemon/imu_timing.h"
#include "daemon/recorder.h"
#include "daemon/report.h"
#include "daemon/run_analysis.h"
#include "drivers/gpio_estop_guard.h"
#include "drivers/imu_can_driver.h"
#include "drivers/imu_serial_driver.h"
#include "drivers/monotonic_clock.h"
#include "drivers/table_driver.h"
#include "dsp/bode_metrics.h"
#include "dsp/clock_model.h"

namespace sweepbench::daemon {

namespace {

namespace fs = std::filesystem;
using drivers::AngleSample;
using drivers::RateSample;
using Clock = std::chrono::steady_clock;

using drivers::monotonic_ns;

std::string utc_now(const char* format) {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[64];
  std::strftime(buf, sizeof buf, format, &tm);
  return buf;
}

void check(const drivers::DeviceStatus& s) {
  if (!s.ok) throw std::runtime_error(s.message);
}

// A table in fault comm_loss stopped itself because its host went silent (a daemon that died,
// a link that broke during a run): a fault of the host, not of the table, so the daemon that
// has the link now clears it. Every other fault and an e-stop stay for the operator.
void clear_comm_loss(drivers::TableDriver& table, const char* when) {
  drivers::TableSnapshot snap;
  if (table.read_status(snap) != drivers::IoStatus::ok) return;
  if (snap.state != drivers::TableState::fault ||
      drivers::table_fault_from_register(snap.fault_code) != drivers::TableFault::comm_loss)
    return;
  const auto s = table.reset_fault();
  spdlog::warn("{}: the table was in fault comm_loss (its keep-alive had gone silent): {}", when,
               s.ok ? "reset" : "reset failed: " + s.message);
}

// "fault_code 8 (comm_loss)": a table fault register in words.
std::string fault_text(std::uint16_t code) {
  const auto f = drivers::table_fault_from_register(code);
  return "fault_code " + std::to_string(code) + (f ? std::string(" (") + drivers::to_string(*f) + ")" : "");
}

// Samples lost on the way, whatever the device calls them.
std::uint64_t drops(const std::vector<std::pair<std::string, std::uint64_t>>& counters) {
  std::uint64_t n = 0;
  for (const auto& [name, value] : counters)
    if (name == "lost_samples" || name == "overruns") n += value;
  return n;
}

// The ADC's rate from sysfs without configuring it (the kernel's names, most specific first);
// nullopt when none reads. Only for estimating a run's size before it starts.
std::optional<double> sysfs_sampling_frequency_hz(const drivers::IioAdcOptions& iio) {
  for (const std::string& name : {"in_" + iio.channel + "_sampling_frequency",
                                 std::string("in_voltage_sampling_frequency"),
                                 std::string("sampling_frequency")}) {
    std::ifstream in(fs::path(iio.sysfs_dir) / name);
    double hz = 0;
    if (in >> hz && std::isfinite(hz) && hz > 0) return hz;
  }
  return std::nullopt;
}

nlohmann::json counters_object(const std::vector<std::pair<std::string, std::uint64_t>>& c) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [k, v] : c) j[k] = v;
  return j;
}

nlohmann::json point_json(const dsp::BodePoint& p) {
  return {{"f_hz", p.f_hz},
          {"mag_db", p.mag_db},
          {"phase_deg", p.phase_deg},
          {"snr_db", p.snr_db},
          {"valid", p.valid}};
}

// Live Bode points while sweeping. The analyser needs each stream on a model grid from its
// first sample on, so the first ~0.5 s (the pre-roll) are buffered, a clock line is fitted to
// them and extrapolated; the drift this misses over a short run is far below what a live
// estimate needs. The final analysis refits the whole record (run_analysis.h).
class LiveBode {
 public:
  LiveBode(const dsp::BodeOptions& options, int axis, int sign, double imu_latency_s,
           double adc_latency_s)
      : options_(options),
        axis_(axis),
        sign_(sign),
        imu_latency_s_(imu_latency_s),
        adc_latency_s_(adc_latency_s) {}

  void add(const RateSample* s, std::size_t n) {
    if (failed_) return;
    for (std::size_t i = 0; i < n; ++i) imu_.push_back(s[i]);
    step();
  }
  void add(const AngleSample* s, std::size_t n) {
    if (failed_) return;
    for (std::size_t i = 0; i < n; ++i) adc_.push_back(s[i]);
    step();
  }
  void finish() {
    if (!analyzer_ || failed_) return;
    guarded([&] { analyzer_->finish(); });
  }
  std::vector<dsp::BodePoint> take() {
    if (!analyzer_ || failed_) return {};
    std::vector<dsp::BodePoint> out;
    guarded([&] { out = analyzer_->take_new_points(); });
    for (const auto& p : out) all_.push_back(p);
    return out;
  }
  std::optional<double> bandwidth_hz() const {
    if (all_.size() < 8) return std::nullopt;
    return dsp::summarise_bode(all_).bandwidth_hz;
  }
  const std::string& problem() const { return problem_; }
  std::size_t points() const { return all_.size(); }

 private:
  template <typename F>
  void guarded(F&& f) {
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
  double to_s(std::int64_t ns, double latency_s) const {
    return static_cast<double>(ns - origin_ns_) * 1e-9 - latency_s;
  }
  static std::int64_t imu_time(const RateSample& s) {
    return s.t_strobe_ns >= 0   ? s.t_strobe_ns
           : s.t_kernel_ns >= 0 ? s.t_kernel_ns
                                : s.t_host_before_ns;
  }
  static std::int64_t adc_time(const AngleSample& s) {
    return s.t_device_ns >= 0 ? s.t_device_ns : s.t_host_before_ns;
  }

  void step() {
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

  void start() {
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

  void push() {
    constexpr double nan = std::numeric_limits<double>::quiet_NaN();
    values_.clear();
    for (const auto& s : imu_) {
      if (s.counter < imu_next_) continue;  // a counter reset: the live curve just skips it
      while (imu_next_ < s.counter && values_.size() < 100000) {
        values_.push_back(nan);
        ++imu_next_;
      }
      values_.push_back(sign_ * s.rate_dps[axis_]);
      imu_next_ = s.counter + 1;
    }
    imu_.clear();
    if (!values_.empty()) analyzer_->push_response(values_);
    values_.clear();
    for (const auto& s : adc_) {
      if (s.index < adc_next_) continue;
      while (adc_next_ < s.index && values_.size() < 100000) {
        values_.push_back(nan);
        ++adc_next_;
      }
      values_.push_back(s.angle_deg);
      adc_next_ = s.index + 1;
    }
    adc_.clear();
    if (!values_.empty()) analyzer_->push_reference(values_);
  }

  dsp::BodeOptions options_;
  int axis_;
  int sign_;
  double imu_latency_s_;
  double adc_latency_s_;
  std::int64_t origin_ns_ = 0;
  std::vector<RateSample> imu_;
  std::vector<AngleSample> adc_;
  std::vector<double> values_;
  std::uint32_t imu_next_ = 0;
  std::uint64_t adc_next_ = 0;
  std::unique_ptr<dsp::BodeAnalyzer> analyzer_;
  std::vector<dsp::BodePoint> all_;
  bool failed_ = false;
  std::string problem_;
};

// LiveBode on the "analysis" thread (normal priority): the recorder thread runs SCHED_FIFO
// where it may, and the analysis' bursts (the first points, FFT planning) must not starve the
// capture side of anything sharing the CPUs (benchsim's writers, here).
class LiveWorker {
 public:
  LiveWorker(const dsp::BodeOptions& options, int axis, int sign, double imu_latency_s,
             double adc_latency_s)
      : live_(options, axis, sign, imu_latency_s, adc_latency_s),
        thread_(&LiveWorker::loop, this) {}
  ~LiveWorker() { finish(); }
  void add(const RateSample* s, std::size_t n) {
    std::lock_guard lock(mutex_);
    imu_.insert(imu_.end(), s, s + n);
    cv_.notify_one();
  }
  void add(const AngleSample* s, std::size_t n) {
    std::lock_guard lock(mutex_);
    adc_.insert(adc_.end(), s, s + n);
    cv_.notify_one();
  }
  // Evaluates what is pending and joins the thread.
  void finish() {
    {
      std::lock_guard lock(mutex_);
      if (finishing_) return;
      finishing_ = true;
      cv_.notify_one();
    }
    thread_.join();
  }
  std::vector<dsp::BodePoint> take() {
    std::lock_guard lock(mutex_);
    return std::exchange(points_, {});
  }
  std::optional<double> bandwidth_hz() const {
    std::lock_guard lock(mutex_);
    return bandwidth_hz_;
  }
  std::size_t points() const {
    std::lock_guard lock(mutex_);
    return count_;
  }
  std::string problem() const {
    std::lock_guard lock(mutex_);
    return problem_;
  }

 private:
  void loop() {
    (void)drivers::apply_thread_spec(drivers::ThreadId::analysis);
    std::vector<RateSample> imu;
    std::vector<AngleSample> adc;
    while (true) {
      bool last;
      {
        std::unique_lock lock(mutex_);
        cv_.wait_for(lock, std::chrono::milliseconds(100),
                     [&] { return finishing_ || !imu_.empty() || !adc_.empty(); });
        imu.swap(imu_);
        adc.swap(adc_);
        last = finishing_;
      }
      if (!imu.empty()) live_.add(imu.data(), imu.size());
      if (!adc.empty()) live_.add(adc.data(), adc.size());
      imu.clear();
      adc.clear();
      if (last) live_.finish();
      auto got = live_.take();
      const auto bw = got.empty() ? std::nullopt : live_.bandwidth_hz();
      {
        std::lock_guard lock(mutex_);
        points_.insert(points_.end(), got.begin(), got.end());
        if (!got.empty()) bandwidth_hz_ = bw;
        count_ = live_.points();
        problem_ = live_.problem();
      }
      if (last) return;
    }
  }

  LiveBode live_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<RateSample> imu_;
  std::vector<AngleSample> adc_;
  std::vector<dsp::BodePoint> points_;
  std::optional<double> bandwidth_hz_;
  std::size_t count_ = 0;
  std::string problem_;
  bool finishing_ = false;
  std::thread thread_;
};

// Modbus errors the table driver absorbed (an exception, a timeout, a dropped link and its
// reconnect): each is recorded in the step's events.jsonl as
// {"event":"table_io","kind","what","detail","count"} and logged, the first kLoggedPerKind of
// each kind and then every kLogEvery-th (a table that times out on every poll must not flood
// the journal). Called from any driver thread; the recorder may come and go between steps.
class TableIoLog {
 public:
  static constexpr std::uint64_t kLoggedPerKind = 5;
  static constexpr std::uint64_t kLogEvery = 100;
  static constexpr std::size_t kMaxPending = 1000;

  explicit TableIoLog(std::string run_id) : run_id_(std::move(run_id)) {}

  void record(const drivers::TableIoEvent& e) {
    if (e.count <= kLoggedPerKind || e.count % kLogEvery == 0)
      spdlog::warn("run {}: table: {} #{} {}: {}", run_id_, drivers::to_string(e.kind), e.count,
                   e.what, e.detail);
    nlohmann::json fields = {{"kind", drivers::to_string(e.kind)},
                             {"what", e.what},
                             {"detail", e.detail},
                             {"count", e.count}};
    std::lock_guard lock(mutex_);
    if (recorder_ != nullptr)
      recorder_->event("table_io", std::move(fields));
    else if (pending_.size() < kMaxPending)
      pending_.push_back(std::move(fields));
  }
  // Events from now on (and those that came while none was attached) go to `recorder`.
  void attach(Recorder* recorder) {
    std::lock_guard lock(mutex_);
    recorder_ = recorder;
    for (auto& f : pending_) recorder_->event("table_io", std::move(f));
    pending_.clear();
  }
  void detach() {
    std::lock_guard lock(mutex_);
    recorder_ = nullptr;
  }

 private:
  std::string run_id_;
  std::mutex mutex_;
  Recorder* recorder_ = nullptr;
  std::vector<nlohmann::json> pending_;
};

dsp::BodeOptions bode_options(const AnalysisPlan& a) {
  dsp::BodeOptions o;
  o.method = a.method;
  o.reference = dsp::ReferenceQuantity::angle;
  o.f_min_hz = a.f_min_hz;
  o.f_max_hz = a.f_max_hz;
  o.n_points = a.points;
  return o;
}

// Settling after the stop: the streams' tails, and the table's ramp down to rest.
constexpr std::chrono::milliseconds kSettleMin{200};
constexpr std::chrono::milliseconds kSettleMax{5000};

// How a step ended.
struct StepEnd {
  RunState state = RunState::done;  // done (recorded), aborted or fault
  std::string reason;
};

}  // namespace

const char* to_string(RunState state) {
  switch (state) {
    case RunState::idle:
      return "idle";
    case RunState::arming:
      return "arming";
    case RunState::sweeping:
      return "sweeping";
    case RunState::settling:
      return "settling";
    case RunState::analysing:
      return "analysing";
    case RunState::done:
      return "done";
    case RunState::aborted:
      return "aborted";
    case RunState::fault:
      return "fault";
  }
  return "unknown";
}

RunController::RunController(BenchConfig bench, EventSink sink)
    : bench_(std::move(bench)), sink_(std::move(sink)) {
  status_ = {{"state", "idle"}, {"run_id", nullptr}};
}

RunController::~RunController() {
  abort("daemon shutting down");
  if (thread_.joinable()) thread_.join();
}

std::string RunController::runs_dir() const {
  return (fs::path(bench_.data_dir) / "runs").string();
}

void RunController::self_check() {
  if (!bench_.table) throw std::runtime_error("bench config: no table: the daemon needs one");
  if (!bench_.adc)
    throw std::runtime_error("bench config: no adc: the analysis needs the table's angle feedback");
  {
    drivers::TableDriver table(table_driver_config(*bench_.table));
    check(table.configure());
    // A daemon that died mid-sweep (kill -9, power) left the table moving: stop it first.
    check(table.stop());
    clear_comm_loss(table, "start-up");
    capabilities_.table_limits = table.effective_limits();
  }
  if (bench_.gpio) {
    // A missing chip or line is a clear error now, not at the first run.
    auto gpio = make_gpio(*bench_.gpio);
    check(gpio->configure());
  }
  auto imu = make_imu_driver(bench_.imu);
  check(imu->configure());
  check(imu->activate());
  std::vector<RateSample> buf(8192);
  std::vector<RateSample> got;
  const auto end = Clock::now() + std::chrono::milliseconds(600);
  while (Clock::now() < end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    const std::size_t n = imu->samples().pop_bulk(buf.data(), buf.size());
    got.insert(got.end(), buf.begin(), buf.begin() + n);
  }
  imu->deactivate();
  if (got.size() < 16)
    throw std::runtime_error("imu: self-check: only " + std::to_string(got.size()) +
                             " samples in 0.6 s (is the IMU streaming?)");
  const double dt_s =
      static_cast<double>(got.back().t_host_before_ns - got.front().t_host_before_ns) * 1e-9;
  const double n = static_cast<double>(got.back().counter - got.front().counter);
  if (dt_s > 0 && n > 0) capabilities_.imu_rate_hz = n / dt_s;
  adc_rate_hz_ = sysfs_sampling_frequency_hz(bench_.adc->iio).value_or(kAssumedAdcRateHz);
  std::error_code ec;
  fs::create_directories(runs_dir(), ec);
  if (ec) throw std::runtime_error(runs_dir() + ": cannot create: " + ec.message());
  // Reserves of runs a dead daemon left behind (the files would hold their space forever).
  for (const auto& e : fs::directory_iterator(runs_dir(), ec))
    if (e.path().filename().string().rfind(".reserve-", 0) == 0) fs::remove(e.path(), ec);
  spdlog::info(
      "self-check: table limits angle {} deg, rate {} deg/s, accel {} deg/s^2, f_max {} Hz; "
      "IMU {:.1f} Hz",
      capabilities_.table_limits.max_angle_deg, capabilities_.table_limits.max_rate_dps,
      capabilities_.table_limits.max_accel_dps2, capabilities_.table_limits.f_max_hz,
      capabilities_.imu_rate_hz.value_or(0.0));
}

std::string RunController::start(const nlohmann::json& test_json, const std::string& context) {
  TestConfig test = parse_test_config(test_json, context);
  const auto problems = check_against_bench(test, capabilities_);
  if (!problems.empty()) {
    std::string m = "test config: " + context + ": does not fit the bench:";
    for (const auto& p : problems) m += " " + p + ";";
    m.pop_back();
    throw std::invalid_argument(m);
  }
  std::unique_lock lock(mutex_);
  if (active_)
    throw std::runtime_error("a run is active: " + status_.value("run_id", std::string()));
  if (const std::string why = disk_refusal(test); !why.empty()) throw std::runtime_error(why);
  if (thread_.joinable()) thread_.join();
  std::string run_id = utc_now("%Y%m%dT%H%M%SZ") + "-" + test.serial_number;
  for (int k = 2; fs::exists(fs::path(runs_dir()) / run_id); ++k)
    run_id = utc_now("%Y%m%dT%H%M%SZ") + "-" + test.serial_number + "-" + std::to_string(k);
  const std::string run_dir = (fs::path(runs_dir()) / run_id).string();
  active_ = true;
  abort_requested_ = false;
  abort_reason_.clear();
  awaiting_confirm_ = false;
  confirmed_ = false;
  status_ = {{"state", "arming"}, {"run_id", run_id}, {"run_dir", run_dir}};
  thread_ = std::thread(&RunController::run_thread, this, std::move(test), run_id, run_dir);
  return run_id;
}

bool RunController::abort(const std::string& reason) {
  std::lock_guard lock(mutex_);
  if (!active_) return false;
  if (!abort_requested_) {
    abort_requested_ = true;
    abort_reason_ = reason;
  }
  cv_.notify_all();
  return true;
}

bool RunController::confirm() {
  std::lock_guard lock(mutex_);
  if (!active_ || !awaiting_confirm_) return false;
  confirmed_ = true;
  cv_.notify_all();
  return true;
}

bool RunController::active() const {
  std::lock_guard lock(mutex_);
  return active_;
}

nlohmann::json RunController::status() const {
  std::lock_guard lock(mutex_);
  nlohmann::json s = status_;
  s["active"] = active_;
  s["awaiting_confirm"] = awaiting_confirm_;
  s["disk"] = disk_status();
  return s;
}

std::string RunController::reserve_path(const std::string& run_id) const {
  return (fs::path(runs_dir()) / (".reserve-" + run_id)).string();
}

std::uint64_t RunController::estimated_run_bytes(const TestConfig& test) const {
  const double seconds = test.sweep.total_s() * static_cast<double>(test.steps.size()) +
                         kSettleBudgetS * static_cast<double>(test.steps.size());
  const double bytes_per_s = capabilities_.imu_rate_hz.value_or(kAssumedImuRateHz) *
                                 static_cast<double>(kRateRecordBytes) +
                             adc_rate_hz_ * static_cast<double>(kAngleRecordBytes);
  // Block headers, events, config and report files: a few percent plus a fixed part.
  return static_cast<std::uint64_t>(seconds * bytes_per_s * 1.05) + (1u << 20);
}

std::string RunController::disk_refusal(const TestConfig& test) const {
  const auto space = disk_space(bench_.data_dir);
  if (!space) return "";  // a data_dir that cannot be stat'ed fails at arming, naming itself
  const std::uint64_t need = estimated_run_bytes(test);
  const std::uint64_t margin = bench_.storage.min_free_mb << 20;
  const std::uint64_t reserve = bench_.storage.reserve_mb << 20;
  if (space->free_bytes >= need + margin + reserve) return "";
  auto mb = [](std::uint64_t b) {
    char text[32];
    std::snprintf(text, sizeof text, "%.1f MB", static_cast<double>(b) / (1 << 20));
    return std::string(text);
  };
  return "not enough free space on data_dir " + bench_.data_dir + ": " + mb(space->free_bytes) +
         " free (" + std::to_string(space->free_bytes) + " bytes), the run needs " +
         mb(need + margin + reserve) + " (recording about " + mb(need) + " + storage.min_free_mb " +
         mb(margin) + " + storage.reserve_mb " + mb(reserve) + ")";
}

nlohmann::json RunController::disk_status() const {
  const auto space = disk_space(bench_.data_dir);
  if (!space) return {{"data_dir", bench_.data_dir}, {"free_bytes", nullptr}, {"low", true}};
  const std::uint64_t low = (bench_.storage.min_free_mb + bench_.storage.reserve_mb) << 20;
  return {{"data_dir", bench_.data_dir},
          {"free_bytes", space->free_bytes},
          {"total_bytes", space->total_bytes},
          {"low", space->free_bytes < low}};
}

void RunController::wait_idle() {
  std::unique_lock lock(mutex_);
  cv_.wait(lock, [&] { return !active_; });
}

void RunController::run_thread(TestConfig test, std::string run_id, std::string run_dir) {
  try {
    run_body(test, run_id, run_dir);
  } catch (const std::exception& e) {
    last_resort(run_id, run_dir, e.what());
  } catch (...) {
    last_resort(run_id, run_dir, "unknown exception");
  }
}

void RunController::last_resort(const std::string& run_id, const std::string& run_dir,
                                const std::string& what) {
  {
    std::lock_guard lock(mutex_);
    if (!active_) {
      // The run had ended (its report written, the controller idle) when this escaped: the
      // table may belong to the next run by now, so leave it alone.
      spdlog::error("run {}: after the run ended: {}", run_id, what);
      return;
    }
  }
  const std::string reason = "internal error: " + what;
  spdlog::critical("run {}: {}; stopping the table", run_id, reason);
  // The step's drivers stopped the table as they unwound; say it again on a link of our own in
  // case the escape came from where nothing had.
  try {
    drivers::TableDriver table(table_driver_config(*bench_.table));
    if (table.configure().ok) (void)table.stop();
  } catch (...) {
  }
  std::error_code ec;
  fs::remove(reserve_path(run_id), ec);
  try {
    if (fs::is_directory(run_dir)) {
      std::ofstream(fs::path(run_dir) / "events.jsonl", std::ios::app)
          << nlohmann::json({{"t_ns", 0}, {"event", "state"}, {"to", "fault"}, {"reason", reason}})
                 .dump()
          << "\n";
      if (!fs::exists(fs::path(run_dir) / "report.json"))
        write_short_report(run_dir, run_id, "fault", reason);
    }
  } catch (const std::exception& e) {
    spdlog::error("run {}: {}", run_id, e.what());
  }
  {
    std::lock_guard lock(mutex_);
    status_ = {{"state", "idle"},
               {"run_id", nullptr},
               {"last_run",
                {{"run_id", run_id},
                 {"state", "fault"},
                 {"reason", reason},
                 {"verdict", "error"},
                 {"run_dir", run_dir}}}};
    active_ = false;
  }
  cv_.notify_all();
  try {
    if (sink_)
      sink_({{"event", "finished"},
             {"run_id", run_id},
             {"state", "fault"},
             {"reason", reason},
             {"verdict", "error"},
             {"run_dir", run_dir},
             {"summary", nlohmann::json::object()}});
  } catch (...) {
  }
}

void RunController::run_body(const TestConfig& test, const std::string& run_id,
                             const std::string& run_dir) {
  const std::string thread_warning = drivers::apply_thread_spec(drivers::ThreadId::recorder);
  const auto wall0 = Clock::now();
  const std::string started_utc = utc_now("%Y-%m-%dT%H:%M:%SZ");
  const std::string hash = config_hash(test.source);
  const bool multi = test.steps.size() > 1;
  std::unique_ptr<Recorder> recorder;
  std::vector<nlohmann::json> pending_events;  // before the step's recorder exists
  RunState state = RunState::arming;
  std::size_t step_index = 0;

  auto emit = [&](nlohmann::json e) {
    e["run_id"] = run_id;
    if (sink_) sink_(e);
  };
  auto set_status = [&](const nlohmann::json& fields) {
    std::lock_guard lock(mutex_);
    for (auto it = fields.begin(); it != fields.end(); ++it) status_[it.key()] = it.value();
  };
  auto transition = [&](RunState to, const std::string& why) {
    spdlog::info("run {}: {} -> {}{}{}", run_id, to_string(state), to_string(to),
                 why.empty() ? "" : ": ", why);
    nlohmann::json fields = {
        {"from", to_string(state)}, {"to", to_string(to)}, {"step", step_index}, {"reason", why}};
    if (recorder)
      recorder->event("state", fields);
    else
      pending_events.push_back(fields);
    state = to;
    set_status({{"state", to_string(to)}, {"step", step_index}, {"reason", why}});
    nlohmann::json e = fields;
    e["event"] = "state";
    emit(e);
  };
  auto aborted = [&](std::string& reason) {
    std::lock_guard lock(mutex_);
    if (abort_requested_) reason = abort_reason_;
    return abort_requested_;
  };

  spdlog::info("run {}: {} ({} {}), {} step(s), config {}", run_id, test.name, test.part_number,
               test.serial_number, test.steps.size(), hash);
  pending_events.push_back({{"from", "idle"}, {"to", "arming"}, {"step", 0}, {"reason", ""}});
  emit({{"event", "state"}, {"from", "idle"}, {"to", "arming"}, {"step", 0}, {"reason", ""}});
  if (!thread_warning.empty()) spdlog::warn("run {}: {}", run_id, thread_warning);

  std::vector<StepReport> reports;
  StepEnd end;
  const double total_s = test.sweep.total_s() * static_cast<double>(test.steps.size());
  set_status(
      {{"total_s", total_s}, {"steps", test.steps.size()}, {"serial_number", test.serial_number}});

  // Space for the report files, held from now until they are written (daemon/disk.h).
  SpaceReserve reserve(reserve_path(run_id), bench_.storage.reserve_mb << 20);
  TableIoLog table_io(run_id);
  try {
    if (multi) fs::create_directories(run_dir);
    for (step_index = 0; step_index < test.steps.size(); ++step_index) {
      const AxisStep step = test.steps[step_index];
      const std::string step_dir =
          multi ? (fs::path(run_dir) /
                   ("step" + std::to_string(step_index + 1) + "-" + axis_name(step.axis)))
                      .string()
                : run_dir;
      if (step_index > 0) {
        if (state != RunState::arming) transition(RunState::arming, "next step");
        if (test.confirm_between_steps) {
          std::unique_lock lock(mutex_);
          awaiting_confirm_ = true;
          confirmed_ = false;
          lock.unlock();
          emit({{"event", "awaiting_confirm"},
                {"step", step_index},
                {"axis", axis_name(step.axis)},
                {"sign", step.sign}});
          spdlog::info("run {}: waiting for confirmation: mount axis {} sign {:+d}", run_id,
                       axis_name(step.axis), step.sign);
          lock.lock();
          cv_.wait(lock, [&] { return confirmed_ || abort_requested_; });
          awaiting_confirm_ = false;
        }
      }
      std::string reason;
      if (aborted(reason)) {
        end = {RunState::aborted, reason};
        break;
      }

      // ---- arming: everything configured and checked before anything moves.
      StepReport report;
      report.step = step;
      report.dir = step_dir;
      auto imu = make_imu_driver(bench_.imu);
      auto adc = std::make_unique<drivers::IioAdcDriver>("adc", bench_.adc->iio);
      auto table = std::make_unique<drivers::TableDriver>(table_driver_config(*bench_.table));
      table->set_io_event_callback([&](const drivers::TableIoEvent& e) { table_io.record(e); });
      check(imu->configure());
      check(adc->configure());
      check(table->configure());
      clear_comm_loss(*table, ("run " + run_id).c_str());
      std::unique_ptr<drivers::GpioLines> gpio;
      if (bench_.gpio) {
        gpio = make_gpio(*bench_.gpio);
        check(gpio->configure());
      }
      // The e-stop input stops the table straight from the GPIO event thread.
      std::optional<drivers::EstopGuard> estop;
      if (gpio && bench_.gpio->estop) estop.emplace(*gpio, *table);
      const bool strobed = gpio && bench_.gpio->imu_strobe;
      BenchCapabilities caps = capabilities_;
      caps.table_limits = table->effective_limits();
      const auto problems = check_against_bench(test, caps);
      if (!problems.empty())
        throw std::invalid_argument("test config: the table's limits changed: " + problems.front());

      std::vector<Recorder::StreamInfo> streams;
      streams.push_back(
          {"imu", RecordKind::rate, imu_stream_description(bench_, step.axis, step.sign, strobed)});
      streams.push_back({"adc", RecordKind::angle, adc_stream_description(bench_, *adc)});
      const auto& sw = test.sweep;
      nlohmann::json capture = {
          {"seconds", sw.total_s()},
          {"started_monotonic_ns", monotonic_ns()},
          {"sweep",
           {{"kind", sw.law == drivers::SweepModeCode::linear ? "linear" : "log"},
            {"f_start_hz", sw.f_start_hz},
            {"f_end_hz", sw.f_end_hz},
            {"duration_s", sw.duration_s},
            {"amplitude", sw.amplitude},
            {"amplitude_unit",
             sw.amplitude_unit == drivers::AmplitudeUnitCode::deg ? "deg" : "deg/s"},
            {"preroll_s", sw.preroll_s},
            {"postroll_s", sw.postroll_s},
            {"commanded", true}}}};
      recorder = std::make_unique<Recorder>(
          step_dir,
          nlohmann::json{
              {"bench", to_json(bench_)},
              {"capture", capture},
              {"test", test.source},
              {"run_id", run_id},
              {"step",
               {{"index", step_index}, {"axis", axis_name(step.axis)}, {"sign", step.sign}}},
              {"config_hash", hash},
              {"software_version", SWEEPBENCH_VERSION}},
          streams);
      for (auto& e : pending_events) recorder->event("state", e);
      pending_events.clear();
      table_io.attach(recorder.get());
      if (!multi || step_index == 0)
        write_file_atomically((fs::path(run_dir) / "test.json").string(),
                              test.source.dump() + "\n");

      std::mutex fault_mutex;
      std::string fault_reason;  // set from driver threads
      auto raise_fault = [&](const std::string& why) {
        std::lock_guard lock(fault_mutex);
        if (fault_reason.empty()) fault_reason = why;
      };
      drivers::TableDriver* table_ptr = table.get();
      imu->set_on_stream_lost([&, table_ptr](drivers::IoStatus status, const std::string& message) {
        // DESIGN.md: the table stops when the IMU stream is lost; do it here, not a poll later.
        (void)table_ptr->stop();
        recorder->event(
            "stream_lost",
            {{"device", "imu"}, {"status", drivers::to_string(status)}, {"message", message}});
        raise_fault("IMU stream lost: " + message);
      });
      table->set_abort_callback([&](const std::string& why) {
        recorder->event("table_abort", {{"reason", why}});
        raise_fault("table: " + why);
      });
      auto current_fault = [&] {
        std::lock_guard lock(fault_mutex);
        return fault_reason;
      };

      // Strobe times are the sample instants: only the IMU's declared strobe offset applies.
      LiveWorker live(bode_options(test.analysis), step.axis, step.sign,
                      strobed ? bench_.gpio->strobe_offset_s : bench_.imu.latency_s,
                      bench_.adc->latency_s);
      ImuSampleSource imu_source(*imu, gpio.get(), strobed, bench_.imu.latency_s);
      std::vector<RateSample> rate_buf;
      std::vector<AngleSample> angle_buf(8192);
      // The disk: a write it refuses, or less than the reserve left free, ends the step as a
      // fault (disk_problem); the rings are still drained so the drivers lose nothing they
      // would report as overruns, but nothing more is recorded.
      std::string disk_problem;
      const std::uint64_t reserve_bytes = bench_.storage.reserve_mb << 20;
      auto on_disk = [&](auto&& write) {
        if (!disk_problem.empty()) return;
        try {
          write();
        } catch (const DiskWriteError& e) {
          disk_problem = e.disk_full() ? no_space_reason(bench_.data_dir) : e.what();
          spdlog::error("run {}: {}", run_id, e.what());
        }
      };
      auto watch_disk = [&] {
        on_disk([&] {
          if (!recorder->maybe_flush()) return;
          const auto space = disk_space(bench_.data_dir);
          if (space && space->free_bytes < reserve_bytes)
            disk_problem = no_space_reason(bench_.data_dir);
        });
      };
      auto drain = [&](bool final = false) {
        if (final)
          imu_source.finish(rate_buf);
        else
          imu_source.pop(rate_buf);
        if (!rate_buf.empty()) {
          on_disk([&] { recorder->stream("imu").append(rate_buf.data(), rate_buf.size()); });
          live.add(rate_buf.data(), rate_buf.size());
          report.imu_samples += rate_buf.size();
        }
        std::size_t n;
        while ((n = adc->samples().pop_bulk(angle_buf.data(), angle_buf.size())) > 0) {
          on_disk([&] { recorder->stream("adc").append(angle_buf.data(), n); });
          live.add(angle_buf.data(), n);
          report.adc_samples += n;
        }
      };
      auto publish_live = [&] {
        const auto points = live.take();
        if (points.empty()) return;
        nlohmann::json arr = nlohmann::json::array();
        for (const auto& p : points) arr.push_back(point_json(p));
        emit({{"event", "bode_points"}, {"step", step_index}, {"points", arr}});
      };

      try {
        if (gpio) check(gpio->activate());  // first, so the first samples find their edges
        check(imu->activate());
        check(adc->activate());
        check(table->activate());
        // A source that nobody read since the last run (a pty, a FIFO) hands over its backlog
        // in a burst on open, and a simulated one may catch up on what it could not write:
        // recorded, that is a clock step at the start of the stream. Discard until both
        // streams arrive at their own rate (two quiet 50 ms windows), at least 300 ms, at
        // most 3 s.
        {
          const double imu_hz = capabilities_.imu_rate_hz.value_or(0.0);
          const double adc_hz = adc->sampling_frequency_hz();
          const auto t_open = Clock::now();
          int quiet_windows = 0;
          while (Clock::now() - t_open < std::chrono::seconds(3)) {
            std::size_t imu_n = 0, adc_n = 0, n;
            const auto window_end = Clock::now() + std::chrono::milliseconds(50);
            while (Clock::now() < window_end) {
              std::this_thread::sleep_for(std::chrono::milliseconds(10));
              imu_source.pop(rate_buf);
              imu_n += rate_buf.size();
              while ((n = adc->samples().pop_bulk(angle_buf.data(), angle_buf.size())) > 0)
                adc_n += n;
            }
            const bool imu_paced =
                imu_hz <= 0 || static_cast<double>(imu_n) <= 1.5 * imu_hz * 0.05 + 4;
            const bool adc_paced =
                adc_hz <= 0 || static_cast<double>(adc_n) <= 1.5 * adc_hz * 0.05 + 16;
            quiet_windows = imu_paced && adc_paced ? quiet_windows + 1 : 0;
            if (quiet_windows >= 2 && Clock::now() - t_open >= std::chrono::milliseconds(300))
              break;
          }
          if (quiet_windows < 2)
            spdlog::warn("run {}: the streams did not settle to their rates within 3 s", run_id);
        }
        recorder->event("streams_live");
        if (aborted(reason)) throw std::runtime_error("");  // handled below as an abort

        // ---- sweeping
        check(table->start_sweep(sw.command()));
        transition(RunState::sweeping, "");
        recorder->event("sweep_started", capture["sweep"]);
        const auto t0 = Clock::now();
        const double timeout_s = sw.total_s() + 5.0;  // the table says done long before this
        bool seen_running = false;
        auto next_progress = Clock::now();
        while (true) {
          std::this_thread::sleep_for(std::chrono::milliseconds(5));
          drain();
          watch_disk();
          if (!disk_problem.empty()) {
            const auto s = table->stop();
            recorder->event("table_stopped",
                            {{"reason", disk_problem}, {"ok", s.ok}, {"message", s.message}});
            end = {RunState::fault, disk_problem};
            break;
          }
          if (aborted(reason)) {
            const auto s = table->stop();
            recorder->event("table_stopped",
                            {{"reason", reason}, {"ok", s.ok}, {"message", s.message}});
            end = {RunState::aborted, reason};
            break;
          }
          if (estop && estop->trips() > 0) {
            // The guard has already sent the table's e-stop from the GPIO thread.
            const auto s = table->stop();
            recorder->event("estop", {{"edge_to_callback_ns", estop->last_delivery_ns()},
                                      {"edge_to_table_ack_ns", estop->last_ack_ns()},
                                      {"failures", estop->failures()},
                                      {"error", estop->last_error()}});
            recorder->event("table_stopped",
                            {{"reason", "e-stop"}, {"ok", s.ok}, {"message", s.message}});
            end = {RunState::aborted, "e-stop pressed"};
            break;
          }
          if (const std::string f = current_fault(); !f.empty()) {
            const auto s = table->stop();
            recorder->event("table_stopped", {{"reason", f}, {"ok", s.ok}, {"message", s.message}});
            end = {RunState::fault, f};
            break;
          }
          const drivers::TableSnapshot snap = table->snapshot();
          const double elapsed_s = std::chrono::duration<double>(Clock::now() - t0).count();
          if (snap.state == drivers::TableState::running) seen_running = true;
          if (snap.state == drivers::TableState::fault ||
              snap.state == drivers::TableState::estopped) {
            const auto s = table->stop();
            const std::string f = std::string("table ") + drivers::to_string(*snap.state) + " (" +
                                  fault_text(snap.fault_code) + ")";
            recorder->event("table_stopped", {{"reason", f}, {"ok", s.ok}, {"message", s.message}});
            end = {RunState::fault, f};
            break;
          }
          if (seen_running &&
              (snap.state == drivers::TableState::done || snap.state == drivers::TableState::idle))
            break;
          if (elapsed_s > timeout_s) {
            (void)table->stop();
            end = {RunState::fault,
                   "table did not finish the sweep within " + std::to_string(timeout_s) + " s"};
            break;
          }
          if (Clock::now() >= next_progress) {
            next_progress += std::chrono::milliseconds(200);
            publish_live();
            const auto bw = live.bandwidth_hz();
            const nlohmann::json progress = {
                {"step", step_index},
                {"elapsed_s", static_cast<double>(step_index) * sw.total_s() + elapsed_s},
                {"total_s", total_s},
                {"current_freq_hz", snap.current_freq_hz},
                {"imu_samples", report.imu_samples},
                {"adc_samples", report.adc_samples},
                {"drops", drops(imu->counters()) + drops(adc->counters())},
                {"live_points", live.points()},
                {"live_bandwidth_hz", bw ? nlohmann::json(*bw) : nlohmann::json()}};
            set_status(progress);
            nlohmann::json e = progress;
            e["event"] = "progress";
            e["state"] = to_string(state);
            emit(e);
          }
        }
      } catch (const std::exception& e) {
        (void)table->stop();
        if (aborted(reason))
          end = {RunState::aborted, reason};
        else
          end = {RunState::fault, e.what()};
      }

      // ---- settling: the table is stopped whatever happened; the streams' tails recorded
      // until it is at rest (a stop ramps down: the run is not over while the table moves),
      // at least kSettleMin, at most kSettleMax (a table that never says so is logged).
      transition(RunState::settling, end.state == RunState::done ? "" : end.reason);
      (void)table->stop();
      const auto settle_start = Clock::now();
      while (true) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
        drain();
        const auto settled = Clock::now() - settle_start;
        const bool moving = table->snapshot().state == drivers::TableState::running;
        if (settled >= kSettleMin && !moving) break;
        if (settled >= kSettleMax) {
          spdlog::warn("run {}: the table still reports running {} s after the stop", run_id,
                       std::chrono::duration<double>(settled).count());
          recorder->event("table_not_at_rest", {{"after_s", std::chrono::duration<double>(settled).count()}});
          break;
        }
      }
      imu->deactivate();
      adc->deactivate();
      drain(true);
      if (gpio) gpio->deactivate();
      table->deactivate();
      live.finish();
      publish_live();
      if (!live.problem().empty()) spdlog::warn("run {}: {}", run_id, live.problem());
      report.counters = {{"imu", counters_object(imu->counters())},
                         {"adc", counters_object(adc->counters())},
                         {"table", counters_object(table->counters())}};
      if (gpio) report.counters["gpio"] = counters_object(gpio->counters());
      if (imu_source.strobed()) report.counters["strobe"] = imu_source.counters();
      if (estop)
        report.counters["estop"] = {{"trips", estop->trips()}, {"failures", estop->failures()}};
      recorder->event("step_end", {{"step", step_index},
                                   {"imu_samples", report.imu_samples},
                                   {"adc_samples", report.adc_samples},
                                   {"counters", report.counters}});
      on_disk([&] { recorder->flush(); });
      if (!disk_problem.empty() && end.state == RunState::done) end = {RunState::fault, disk_problem};
      reports.push_back(std::move(report));
      if (end.state != RunState::done) break;
      // The recorder of a finished step stays open only until the next one starts.
      if (step_index + 1 < test.steps.size()) {
        table_io.detach();
        recorder.reset();
      }
    }
  } catch (const DiskWriteError& e) {
    // The run directory could not be written (at arming, or between steps): nothing moved, or
    // the drivers' destructors stopped it.
    end = {RunState::fault, e.disk_full() ? no_space_reason(bench_.data_dir) : e.what()};
  } catch (const std::exception& e) {
    // Arming failed (a device, the run directory): nothing moved, or the drivers' destructors
    // stopped it.
    end = {RunState::fault, e.what()};
  }

  // ---- analysing (what was recorded; an aborted run keeps its data but gets no verdict)
  if (end.state == RunState::done) {
    transition(RunState::analysing, "");
    for (auto& r : reports) {
      try {
        RunStreams streams = load_run_streams(r.dir);
        for (double& v : streams.response.values) v *= r.step.sign;
        std::vector<double> at_hz;
        for (const auto& g : test.limits.gains) at_hz.push_back(g.f_hz);
        r.result = analyze_gridded(streams.reference, streams.response, bode_options(test.analysis),
                                   at_hz);
        r.analysed = true;
        r.verdicts = judge(test.limits, r.result);
        // Cross-axis coupling: the two channels not aligned with the table, against the same
        // reference over the sensitive axis' valid band (unsigned ratios: no mounting sign).
        // A cross axis that cannot be analysed costs only its own coupling figure (and fails
        // a coupling limit), not the sensitive axis' result.
        std::vector<std::string> coupling_problems;
        for (int other = 0; other < 3; ++other) {
          if (other == r.step.axis) continue;
          try {
            const RunStreams cross = load_run_streams(r.dir, other);
            r.coupling.push_back(analyze_coupling(streams.reference, cross.response,
                                                  bode_options(test.analysis), axis_name(other),
                                                  r.result.summary, at_hz));
          } catch (const std::exception& e) {
            coupling_problems.push_back(std::string("coupling of axis ") + axis_name(other) +
                                        " not analysed: " + e.what());
            if (test.limits.max_cross_coupling_pct) {
              LimitVerdict v;
              v.limit = std::string("max_cross_coupling_pct.") + axis_name(other);
              v.text = coupling_problems.back();
              r.verdicts.push_back(v);
            }
          }
        }
        const auto coupling_verdicts = judge_coupling(test.limits, r.coupling);
        r.verdicts.insert(r.verdicts.end(), coupling_verdicts.begin(), coupling_verdicts.end());
        r.time_source_reference = streams.time_source_reference;
        r.time_source_response = streams.time_source_response;
        r.notes = streams.notes;
        r.notes.insert(r.notes.end(), coupling_problems.begin(), coupling_problems.end());
      } catch (const std::exception& e) {
        end = {RunState::fault, std::string("analysis: ") + e.what()};
        break;
      }
    }
  }
  RunFacts facts{run_id,
                 to_string(end.state),
                 end.reason,
                 started_utc,
                 std::chrono::duration<double>(Clock::now() - wall0).count(),
                 bench_.name,
                 hash};
  nlohmann::json report;
  // The space held back for this moment is the report's now.
  reserve.release();
  try {
    report = report_json(facts, test, reports);
    if (fs::exists(run_dir)) write_report_files(run_dir, report, reports);
  } catch (const std::exception& e) {
    spdlog::error("run {}: cannot write the report: {}", run_id, e.what());
    const auto* disk = dynamic_cast<const DiskWriteError*>(&e);
    const std::string why = disk && disk->disk_full() ? no_space_reason(bench_.data_dir) : e.what();
    if (end.state == RunState::done || end.reason.empty())
      end = {RunState::fault, std::string("report: ") + why};
    report["state"] = to_string(end.state);
    report["reason"] = end.reason;
    report["verdict"] = "error";
    // At least the verdict-free facts under the run's name: without a report.json the next
    // daemon would call this run interrupted.
    try {
      if (fs::exists(run_dir))
        write_file_atomically((fs::path(run_dir) / "report.json").string(), report.dump() + "\n");
    } catch (const std::exception& e2) {
      spdlog::error("run {}: cannot write even the short report: {}", run_id, e2.what());
    }
  }
  transition(end.state, end.reason);
  if (recorder) {
    try {
      recorder->flush();
    } catch (const std::exception& e) {
      spdlog::error("run {}: events.jsonl: {}", run_id, e.what());
    }
  }
  table_io.detach();
  recorder.reset();
  if (!pending_events.empty()) {
    // Arming failed before any recorder existed: keep the story in the run directory anyway.
    std::error_code ec;
    fs::create_directories(run_dir, ec);
    std::string text;
    for (auto& e : pending_events) {
      nlohmann::json line = {{"t_ns", monotonic_ns()}, {"event", "state"}};
      line.update(e);
      text += line.dump() + "\n";
    }
    try {
      write_file_atomically((fs::path(run_dir) / "events.jsonl").string(), text);
      write_file_atomically((fs::path(run_dir) / "test.json").string(), test.source.dump() + "\n");
      if (!report.is_null()) write_report_files(run_dir, report, reports);
    } catch (const std::exception& e) {
      spdlog::error("run {}: {}", run_id, e.what());
    }
  }
  nlohmann::json finished = {
      {"event", "finished"},  {"state", to_string(end.state)},
      {"reason", end.reason}, {"verdict", report.value("verdict", "error")},
      {"run_dir", run_dir},   {"summary", report.value("summary", nlohmann::json::object())}};
  {
    std::lock_guard lock(mutex_);
    status_ = {{"state", "idle"},
               {"run_id", nullptr},
               {"last_run",
                {{"run_id", run_id},
                 {"state", to_string(end.state)},
                 {"reason", end.reason},
                 {"verdict", finished["verdict"]},
                 {"run_dir", run_dir}}}};
    active_ = false;
  }
  cv_.notify_all();
  emit(finished);
}

}  // namespace sweepbench::daemon
