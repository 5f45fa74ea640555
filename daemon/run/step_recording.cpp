#include "daemon/run/step_recording.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>

#include "daemon/record/disk.h"

namespace sweepbench::daemon {

void clear_comm_loss(drivers::TableDevice& table, const std::string& when) {
  drivers::TableSnapshot snap;
  if (table.read_status(snap) != drivers::IoStatus::ok) return;
  if (snap.state != drivers::TableState::fault ||
      drivers::table_fault_from_register(snap.fault_code) != drivers::TableFault::comm_loss)
    return;
  const auto s = table.reset_fault();
  spdlog::warn("{}: the table was in fault comm_loss (its keep-alive had gone silent): {}", when,
               s.ok ? "reset" : "reset failed: " + s.message);
}

StepRecording::StepRecording(const BenchConfig& bench, DeviceFactory& factory, double imu_rate_hz,
                             TableIoLog& io_log, std::string run_id)
    : bench_(bench),
      run_id_(std::move(run_id)),
      session_(bench, factory, {.table = true, .adc = true, .imu_rate_hz = imu_rate_hz}),
      imu_rate_hz_(imu_rate_hz) {
  if (session_.table() == nullptr) throw std::runtime_error("bench config: no table");
  if (session_.adc() == nullptr) throw std::runtime_error("bench config: no adc");
  session_.table()->set_io_event_callback(
      [&io_log](const drivers::TableIoEvent& e) { io_log.record(e); });
}

StepRecording::~StepRecording() {
  // An exception between attach() and finish(): the devices go down before the recorder the
  // callbacks write to can go.
  if (!finished_) (void)session_.teardown({});
}

void StepRecording::configure() {
  session_.configure();
  clear_comm_loss(table(), "run " + run_id_);
}

void StepRecording::attach(Recorder& recorder, const dsp::BodeOptions& live_options,
                           const AxisStep& step) {
  recorder_ = &recorder;
  drivers::TableDevice* table_ptr = session_.table();
  lost_.assign(session_.imu_count(), "");
  for (std::size_t k = 0; k < session_.imu_count(); ++k)
    session_.imu(k).set_on_stream_lost(
        [this, table_ptr, k](drivers::IoStatus status, const std::string& message) {
          recorder_->event("stream_lost", {{"device", bench_.imus[k].stream_name()},
                                           {"status", drivers::to_string(status)},
                                           {"message", message}});
          if (!stream_lost(k, message)) return;
          // The table stops when the last IMU stream is lost: here, not a poll later.
          (void)table_ptr->stop();
          raise_fault(lost_.size() == 1 ? "IMU stream lost: " + message
                                        : "every unit's IMU stream lost (the last: " +
                                              bench_.imus[k].stream_name() + ": " + message + ")");
        });
  table_ptr->set_abort_callback([this](const std::string& why) {
    recorder_->event("table_abort", {{"reason", why}});
    raise_fault("table: " + why);
  });
  // Strobe times are the sample instants: only the IMU's declared strobe offset applies.
  const bool strobed = session_.strobed();
  live_.emplace(live_options, step.axis, step.sign,
                strobed ? bench_.gpio->strobe_offset_s : bench_.imus.at(0).latency_s,
                bench_.adc->latency_s);
}

void StepRecording::raise_fault(const std::string& why) {
  std::lock_guard lock(fault_mutex_);
  if (fault_.empty()) fault_ = why;
}

bool StepRecording::stream_lost(std::size_t imu, const std::string& why) {
  std::lock_guard lock(fault_mutex_);
  if (lost_[imu].empty()) lost_[imu] = why.empty() ? "stream lost" : why;
  return std::none_of(lost_.begin(), lost_.end(), [](const std::string& w) { return w.empty(); });
}

std::vector<std::string> StepRecording::lost_streams() const {
  std::lock_guard lock(fault_mutex_);
  return lost_;
}

std::string StepRecording::fault() const {
  std::lock_guard lock(fault_mutex_);
  return fault_;
}

template <typename F>
void StepRecording::on_disk(F&& write) {
  if (!disk_problem_.empty()) return;
  try {
    write();
  } catch (const DiskWriteError& e) {
    disk_problem_ = e.disk_full() ? no_space_reason(bench_.data_dir) : e.what();
    spdlog::error("run {}: {}", run_id_, e.what());
  }
}

SampleSink StepRecording::sink() {
  return {[this](std::size_t imu, const drivers::RateSample* s, std::size_t n) {
            on_disk([&] { recorder_->stream(bench_.imus[imu].stream_name()).append(s, n); });
            if (imu == 0) live_->add(s, n);  // the live curve is the first unit's
            if (resting_) rest_samples_[imu].insert(rest_samples_[imu].end(), s, s + n);
          },
          [this](const drivers::AngleSample* s, std::size_t n) {
            on_disk([&] { recorder_->stream("adc").append(s, n); });
            live_->add(s, n);
          }};
}

void StepRecording::drain() {
  session_.drain(sink());
}

void StepRecording::watch_disk() {
  on_disk([&] {
    if (!recorder_->maybe_flush()) return;
    const auto space = disk_space(bench_.data_dir);
    if (space && space->free_bytes < (bench_.storage.reserve_mb << 20))
      disk_problem_ = no_space_reason(bench_.data_dir);
  });
}

void StepRecording::stop_table(const std::string& reason) {
  const auto s = table().stop();
  recorder_->event("table_stopped", {{"reason", reason}, {"ok", s.ok}, {"message", s.message}});
}

nlohmann::json StepRecording::finish() {
  for (const auto& p : session_.teardown(sink())) spdlog::warn("run {}: {}", run_id_, p);
  finished_ = true;
  live_->finish();
  if (!live_->problem().empty()) spdlog::warn("run {}: {}", run_id_, live_->problem());
  if (live_->dropped() > 0)
    spdlog::warn("run {}: the live curve missed {} samples (its ring was full)", run_id_,
                 live_->dropped());
  return session_.counters();
}

void StepRecording::start_rest() {
  rest_samples_.assign(session_.imu_count(), {});
  resting_ = true;
}

RestCapture StepRecording::take_rest(std::size_t imu) {
  resting_ = false;
  RestCapture out;
  if (imu >= rest_samples_.size()) return out;
  std::vector<drivers::RateSample> samples = std::move(rest_samples_[imu]);
  rest_samples_[imu].clear();
  if (samples.empty()) return out;
  const std::uint32_t c0 = samples.front().counter;
  std::uint32_t span = samples.back().counter - c0;
  // Counters increase within a stream; one that did not (a device reset mid-rest) or a gap
  // far beyond the samples there are: lay the samples out in their order instead.
  const bool by_counter = samples.back().counter >= c0 && span <= 4 * samples.size() + 1000;
  if (!by_counter) span = static_cast<std::uint32_t>(samples.size() - 1);
  for (auto& v : out.values) v.assign(static_cast<std::size_t>(span) + 1, std::nan(""));
  for (std::size_t k = 0; k < samples.size(); ++k) {
    const auto& s = samples[k];
    const std::uint32_t i = by_counter ? s.counter - c0 : static_cast<std::uint32_t>(k);
    if (i > span) continue;
    for (int a = 0; a < 3; ++a) out.values[a][i] = s.rate_dps[a];
  }
  const double t_s =
      1e-9 * static_cast<double>(samples.back().t_host_after_ns - samples.front().t_host_after_ns);
  const double nominal_hz =
      imu == 0 ? imu_rate_hz_ : bench_.imus.at(imu).nominal_rate_hz.value_or(0.0);
  out.rate_hz = nominal_hz > 0.0 ? nominal_hz : t_s > 0.0 ? static_cast<double>(span) / t_s : 0.0;
  return out;
}

void StepRecording::flush() {
  on_disk([&] { recorder_->flush(); });
}

}  // namespace sweepbench::daemon
