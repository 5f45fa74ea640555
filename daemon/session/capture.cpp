#include "daemon/session/capture.h"

#include <sys/resource.h>

#include <atomic>
#include <bit>
#include <chrono>
#include <stdexcept>
#include <thread>

#include "daemon/session/bench_devices.h"
#include "drivers/monotonic_clock.h"

namespace sweepbench::daemon {

namespace {

using drivers::AngleSample;
using drivers::monotonic_ns;
using drivers::RateSample;

double cpu_seconds(const timeval& tv) {
  return static_cast<double>(tv.tv_sec) + static_cast<double>(tv.tv_usec) * 1e-6;
}

// config.json's "capture" object.
nlohmann::json capture_json(const CaptureOptions& options, bool commanded) {
  nlohmann::json capture = {
      {"seconds", options.seconds}, {"started_monotonic_ns", monotonic_ns()}, {"sweep", nullptr}};
  if (options.sweep) {
    const auto& s = *options.sweep;
    capture["sweep"] = {{"kind", "log"},
                        {"f_start_hz", s.f_start_hz},
                        {"f_end_hz", s.f_end_hz},
                        {"duration_s", s.duration_s},
                        {"amplitude_dps", s.amplitude_dps},
                        {"preroll_s", s.preroll_s},
                        {"postroll_s", s.postroll_s},
                        {"commanded", commanded}};
  }
  return capture;
}

drivers::SweepCommand sweep_command(const SweepRequest& r) {
  drivers::SweepCommand cmd;
  cmd.mode = drivers::SweepModeCode::logarithmic;
  cmd.amplitude_unit = drivers::AmplitudeUnitCode::dps;
  cmd.f_start_hz = r.f_start_hz;
  cmd.f_end_hz = r.f_end_hz;
  cmd.duration_s = r.duration_s;
  cmd.amplitude = r.amplitude_dps;
  cmd.preroll_s = r.preroll_s;
  cmd.postroll_s = r.postroll_s;
  return cmd;
}

// One capture: the session, the recorder and the loop between them.
class Capture {
 public:
  Capture(const BenchConfig& bench, const CaptureOptions& options, DeviceFactory& factory)
      : bench_(bench),
        options_(options),
        session_(bench, factory,
                 {.table = options.sweep.has_value(),
                  .adc = true,
                  .imu_rate_hz = bench.imu().nominal_rate_hz.value_or(0.0)}) {}

  CaptureResult run() {
    notes();
    // Configure everything before anything moves: a bad path fails here, table untouched.
    session_.configure();
    open_recorder();
    const std::string thread_warning = drivers::apply_thread_spec(drivers::ThreadId::recorder);
    if (!thread_warning.empty()) log(thread_warning);
    try {
      start();
      loop();
      finish();
    } catch (...) {
      if (auto* table = session_.table()) (void)table->stop();
      (void)session_.teardown({});
      recorder_->event("capture_failed");
      recorder_->flush();
      throw;
    }
    return result();
  }

 private:
  void log(const std::string& m) {
    if (options_.log) options_.log(m);
  }

  void notes() {
    if (options_.sweep && !bench_.table)
      result_.notes.push_back("--sweep given but the bench config has no table: streams only");
    else if (!options_.sweep && bench_.table)
      result_.notes.push_back("no --sweep: the table is not commanded (streams only)");
    for (const auto& n : result_.notes) log(n);
  }

  void open_recorder() {
    std::vector<Recorder::StreamInfo> streams;
    for (const ImuConfig& imu : bench_.imus)
      streams.push_back(
          {imu.stream_name(), RecordKind::rate,
           imu_stream_description(bench_, imu, imu.sensitive_axis, 1, session_.strobed())});
    if (session_.adc())
      streams.push_back(
          {"adc", RecordKind::angle, adc_stream_description(bench_, *session_.adc())});
    capture_ = capture_json(options_, session_.table() != nullptr);
    recorder_.emplace(options_.out_dir,
                      nlohmann::json{{"bench", to_json(bench_)},
                                     {"capture", capture_},
                                     {"software_version", SWEEPBENCH_VERSION}},
                      streams, options_.recorder);
    recorder_->event("capture_start", {{"seconds", options_.seconds}});
    for (std::size_t i = 0; i < session_.imu_count(); ++i)
      session_.imu(i).set_on_stream_lost([this, i, name = bench_.imus[i].stream_name()](
                                             drivers::IoStatus status, const std::string& message) {
        lost_imus_ |= 1u << i;  // a stream lost twice is still one IMU
        recorder_->event(
            "stream_lost",
            {{"device", name}, {"status", drivers::to_string(status)}, {"message", message}});
      });
    if (auto* table = session_.table())
      table->set_abort_callback([this](const std::string& reason) {
        recorder_->event("table_abort", {{"reason", reason}});
      });
  }

  // Activate, settle, and start the sweep when there is one.
  void start() {
    session_.activate();
    while (!session_.settle_window()) {
    }
    if (session_.settle_timed_out()) log("the streams did not settle to their rates within 3 s");
    recorder_->event("streams_live", {{"imu_discarded", session_.imu_discarded()},
                                      {"adc_discarded", session_.adc_discarded()}});
    if (auto* table = session_.table()) {
      drivers::throw_if_failed(table->start_sweep(sweep_command(*options_.sweep)));
      result_.table_used = true;
      recorder_->event("sweep_started", capture_["sweep"]);
    }
  }

  SampleSink sink() {
    return {[this](std::size_t imu, const RateSample* s, std::size_t n) {
              recorder_->stream(bench_.imus[imu].stream_name()).append(s, n);
            },
            [this](const AngleSample* s, std::size_t n) { recorder_->stream("adc").append(s, n); }};
  }

  void loop() {
    const SampleSink to_recorder = sink();
    const auto end = std::chrono::steady_clock::now() +
                     std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                         std::chrono::duration<double>(options_.seconds));
    bool table_stopped_for_loss = false;
    while (std::chrono::steady_clock::now() < end) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      session_.drain(to_recorder);
      if (const auto* estop = session_.estop(); estop && estop->trips() > 0) {
        // The guard has already stopped the table from the GPIO thread; the capture ends.
        result_.estop = true;
        recorder_->event("estop", {{"edge_to_callback_ns", estop->last_delivery_ns()},
                                   {"edge_to_table_ack_ns", estop->last_ack_ns()},
                                   {"failures", estop->failures()},
                                   {"error", estop->last_error()}});
        log("e-stop: table stopped, capture ended");
        break;
      }
      if (std::popcount(lost_imus_.load()) == static_cast<int>(session_.imu_count()) &&
          session_.table() && !table_stopped_for_loss) {
        // The table stops when no IMU stream is left (one lost among several leaves the
        // others recording).
        table_stopped_for_loss = true;
        stop_table("IMU stream lost");
        log("IMU stream lost: table stopped");
      }
      recorder_->maybe_flush();
    }
  }

  void stop_table(const char* reason) {
    const auto s = session_.table()->stop();
    recorder_->event("table_stopped", {{"reason", reason}, {"ok", s.ok}, {"message", s.message}});
  }

  void finish() {
    if (session_.table()) stop_table("capture end");
    for (const auto& p : session_.teardown(sink())) log(p);
  }

  CaptureResult result() {
    result_.imu_samples = session_.imu_samples();
    result_.adc_samples = session_.adc_samples();
    result_.imu_discarded = session_.imu_discarded();
    result_.adc_discarded = session_.adc_discarded();
    result_.stream_lost = lost_imus_.load() != 0;
    for (std::size_t i = 0; i < session_.imu_count(); ++i)
      result_.imu_samples_by_stream.emplace_back(bench_.imus[i].stream_name(),
                                                 session_.imu_samples(i));
    const nlohmann::json counters = session_.counters();
    for (auto it = counters.begin(); it != counters.end(); ++it) {
      if (it.key() == "estop") continue;
      DeviceCounters d{it.key(), {}};
      for (auto c = it.value().begin(); c != it.value().end(); ++c)
        if (c.key() != "period_ns")
          d.counters.emplace_back(c.key(), c.value().get<std::uint64_t>());
      result_.counters.push_back(std::move(d));
    }
    rusage usage{};
    getrusage(RUSAGE_SELF, &usage);
    result_.cpu_user_s = cpu_seconds(usage.ru_utime) - cpu_seconds(usage0_.ru_utime);
    result_.cpu_system_s = cpu_seconds(usage.ru_stime) - cpu_seconds(usage0_.ru_stime);
    result_.wall_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0_).count();
    recorder_->event("capture_end", {{"imu_samples", result_.imu_samples},
                                     {"adc_samples", result_.adc_samples},
                                     {"counters", counters_json(result_.counters)},
                                     {"cpu_user_s", result_.cpu_user_s},
                                     {"cpu_system_s", result_.cpu_system_s},
                                     {"wall_s", result_.wall_s}});
    recorder_->flush();
    return result_;
  }

  static rusage usage_now() {
    rusage u{};
    getrusage(RUSAGE_SELF, &u);
    return u;
  }

  const BenchConfig& bench_;
  const CaptureOptions& options_;
  rusage usage0_ = usage_now();
  std::chrono::steady_clock::time_point wall0_ = std::chrono::steady_clock::now();
  // Declared before session_: the devices (whose callbacks write to it) go down first.
  std::optional<Recorder> recorder_;
  BenchSession session_;
  nlohmann::json capture_;
  // Bit i: IMU i's stream was lost at least once (kMaxImuPositions <= 32).
  std::atomic<std::uint32_t> lost_imus_{0};
  CaptureResult result_;
};

}  // namespace

nlohmann::json counters_json(const std::vector<DeviceCounters>& counters) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& d : counters) {
    nlohmann::json c = nlohmann::json::object();
    for (const auto& [k, v] : d.counters) c[k] = v;
    j[d.device] = c;
  }
  return j;
}

CaptureResult run_capture(const BenchConfig& bench, const CaptureOptions& options,
                          DeviceFactory& factory) {
  return Capture(bench, options, factory).run();
}

CaptureResult run_capture(const BenchConfig& bench, const CaptureOptions& options) {
  BenchDeviceFactory factory(bench);
  return run_capture(bench, options, factory);
}

}  // namespace sweepbench::daemon
