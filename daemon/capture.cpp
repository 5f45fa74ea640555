#include "daemon/capture.h"

#include <sys/resource.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <optional>
#include <stdexcept>
#include <thread>

#include "daemon/bench_devices.h"
#include "daemon/imu_timing.h"
#include "drivers/gpio_estop_guard.h"
#include "drivers/imu_can_driver.h"
#include "drivers/monotonic_clock.h"
#include "drivers/table_driver.h"

namespace sweepbench::daemon {

namespace {

using drivers::AngleSample;
using drivers::RateSample;

double cpu_seconds(const timeval& tv) {
  return static_cast<double>(tv.tv_sec) + static_cast<double>(tv.tv_usec) * 1e-6;
}

using drivers::monotonic_ns;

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

CaptureResult run_capture(const BenchConfig& bench, const CaptureOptions& options) {
  auto log = [&](const std::string& m) {
    if (options.log) options.log(m);
  };
  CaptureResult result;
  rusage usage0{};
  getrusage(RUSAGE_SELF, &usage0);
  const auto wall0 = std::chrono::steady_clock::now();

  auto imu = make_imu_driver(bench.imu);
  std::unique_ptr<drivers::IioAdcDriver> adc;
  if (bench.adc) adc = std::make_unique<drivers::IioAdcDriver>("adc", bench.adc->iio);
  std::unique_ptr<drivers::TableDriver> table;
  if (bench.table && options.sweep) {
    table = std::make_unique<drivers::TableDriver>(table_driver_config(*bench.table));
  } else if (options.sweep) {
    result.notes.push_back("--sweep given but the bench config has no table: streams only");
  } else if (bench.table) {
    result.notes.push_back("no --sweep: the table is not commanded (streams only)");
  }
  std::unique_ptr<drivers::GpioLines> gpio;
  if (bench.gpio) gpio = make_gpio(*bench.gpio);
  for (const auto& n : result.notes) log(n);

  // Configure everything before anything moves: a bad path fails here, table untouched.
  auto check = [](const drivers::DeviceStatus& s) {
    if (!s.ok) throw std::runtime_error(s.message);
  };
  check(imu->configure());
  if (adc) check(adc->configure());
  if (table) check(table->configure());
  if (gpio) check(gpio->configure());
  // The e-stop input stops the table straight from the GPIO event thread.
  std::optional<drivers::EstopGuard> estop;
  if (gpio && table && bench.gpio->estop) estop.emplace(*gpio, *table);
  const bool strobed = gpio && bench.gpio->imu_strobe;

  std::vector<Recorder::StreamInfo> streams;
  streams.push_back({"imu", RecordKind::rate,
                     imu_stream_description(bench, bench.imu.sensitive_axis, 1, strobed)});
  if (adc)
    streams.push_back({"adc", RecordKind::angle, adc_stream_description(bench, *adc)});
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
                        {"commanded", table != nullptr}};
  }
  Recorder recorder(
      options.out_dir,
      {{"bench", to_json(bench)}, {"capture", capture}, {"software_version", SWEEPBENCH_VERSION}},
      streams, options.recorder);
  recorder.event("capture_start", {{"seconds", options.seconds}});

  ImuSampleSource imu_source(*imu, gpio.get(), strobed, bench.imu.latency_s);
  std::atomic<bool> stream_lost{false};
  imu->set_on_stream_lost([&](drivers::IoStatus status, const std::string& message) {
    stream_lost = true;
    recorder.event(
        "stream_lost",
        {{"device", "imu"}, {"status", drivers::to_string(status)}, {"message", message}});
  });
  if (table)
    table->set_abort_callback([&](const std::string& reason) {
      recorder.event("table_abort", {{"reason", reason}});
    });

  const std::string recorder_warning = drivers::apply_thread_spec(drivers::ThreadId::recorder);
  if (!recorder_warning.empty()) log(recorder_warning);

  // From here on, every exit path stops the table (the drivers' destructors do too).
  try {
    if (gpio) check(gpio->activate());  // first, so the first samples find their edges
    check(imu->activate());
    if (adc) check(adc->activate());
    if (table) {
      check(table->activate());
      drivers::SweepCommand cmd;
      cmd.mode = drivers::SweepModeCode::logarithmic;
      cmd.amplitude_unit = drivers::AmplitudeUnitCode::dps;
      cmd.f_start_hz = options.sweep->f_start_hz;
      cmd.f_end_hz = options.sweep->f_end_hz;
      cmd.duration_s = options.sweep->duration_s;
      cmd.amplitude = options.sweep->amplitude_dps;
      cmd.preroll_s = options.sweep->preroll_s;
      cmd.postroll_s = options.sweep->postroll_s;
      check(table->start_sweep(cmd));
      result.table_used = true;
      recorder.event("sweep_started", capture["sweep"]);
    }

    std::vector<RateSample> rate_buf;
    std::vector<AngleSample> angle_buf(8192);
    auto drain = [&](bool final = false) {
      if (final)
        imu_source.finish(rate_buf);
      else
        imu_source.pop(rate_buf);
      recorder.stream("imu").append(rate_buf.data(), rate_buf.size());
      result.imu_samples += rate_buf.size();
      std::size_t n;
      if (adc) {
        while ((n = adc->samples().pop_bulk(angle_buf.data(), angle_buf.size())) > 0) {
          recorder.stream("adc").append(angle_buf.data(), n);
          result.adc_samples += n;
        }
      }
    };
    const auto end = std::chrono::steady_clock::now() +
                     std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                         std::chrono::duration<double>(options.seconds));
    bool table_stopped_for_loss = false;
    while (std::chrono::steady_clock::now() < end) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      drain();
      if (estop && estop->trips() > 0) {
        // The guard has already stopped the table from the GPIO thread; the capture ends.
        result.estop = true;
        recorder.event("estop", {{"edge_to_callback_ns", estop->last_delivery_ns()},
                                 {"edge_to_table_ack_ns", estop->last_ack_ns()},
                                 {"failures", estop->failures()},
                                 {"error", estop->last_error()}});
        log("e-stop: table stopped, capture ended");
        break;
      }
      if (stream_lost && table && !table_stopped_for_loss) {
        // DESIGN.md: the table stops when the IMU stream is lost.
        table_stopped_for_loss = true;
        const auto s = table->stop();
        recorder.event("table_stopped",
                       {{"reason", "IMU stream lost"}, {"ok", s.ok}, {"message", s.message}});
        log("IMU stream lost: table stopped");
      }
      recorder.maybe_flush();
    }
    if (table) {
      const auto s = table->stop();
      recorder.event("table_stopped",
                     {{"reason", "capture end"}, {"ok", s.ok}, {"message", s.message}});
    }
    imu->deactivate();
    if (adc) adc->deactivate();
    drain(true);
    if (gpio) gpio->deactivate();
  } catch (...) {
    if (table) (void)table->stop();
    imu->deactivate();
    if (adc) adc->deactivate();
    if (gpio) gpio->deactivate();
    recorder.event("capture_failed");
    recorder.flush();
    throw;
  }
  if (table) table->deactivate();

  result.stream_lost = stream_lost;
  result.counters.push_back({"imu", imu->counters()});
  if (adc) result.counters.push_back({"adc", adc->counters()});
  if (table) result.counters.push_back({"table", table->counters()});
  if (gpio) result.counters.push_back({"gpio", gpio->counters()});
  if (imu_source.strobed()) {
    std::vector<std::pair<std::string, std::uint64_t>> c;
    for (const char* k : {"matched", "unmatched", "relocks", "late", "edges"})
      c.emplace_back(k, imu_source.counters()[k].get<std::uint64_t>());
    result.counters.push_back({"strobe", c});
  }
  rusage usage1{};
  getrusage(RUSAGE_SELF, &usage1);
  result.cpu_user_s = cpu_seconds(usage1.ru_utime) - cpu_seconds(usage0.ru_utime);
  result.cpu_system_s = cpu_seconds(usage1.ru_stime) - cpu_seconds(usage0.ru_stime);
  result.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  recorder.event("capture_end", {{"imu_samples", result.imu_samples},
                                 {"adc_samples", result.adc_samples},
                                 {"counters", counters_json(result.counters)},
                                 {"cpu_user_s", result.cpu_user_s},
                                 {"cpu_system_s", result.cpu_system_s},
                                 {"wall_s", result.wall_s}});
  recorder.flush();
  return result;
}

}  // namespace sweepbench::daemon
