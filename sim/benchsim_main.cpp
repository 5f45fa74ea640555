// benchsim: the simulated bench (DESIGN.md "Simulator"; docs/benchsim.md).
//
//   benchsim --scenario FILE.json --offline-out DIR
//       Writes DIR/reference.csv, DIR/response.csv and DIR/truth.json (the recording the bench
//       would capture, and its exact truth) without opening any device; prints one line.
//
//   benchsim --scenario FILE.json --endpoints OUT.json
//       Runs the live bench in real time until SIGTERM/SIGINT: the table on Modbus TCP (and/or
//       RTU on a pty), the IMU
//       on a serial pty and/or the CAN test socket, the angle ADC as an IIO-like directory and
//       FIFO, the sim GPIO socket. Once everything listens it writes OUT.json (and prints the
//       same line on stdout) and the truth file; on exit it prints each worker's lateness.
//
// Exit status: 0 success, 2 bad scenario or arguments (one-line error naming the field or
// file), 1 failure while running (e.g. the output directory cannot be written).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <stdexcept>
#include <string>

#include <signal.h>
#include <stdlib.h>
#include <time.h>

#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>

#include "sim/bench_world.h"
#include "sim/recording.h"
#include "sim/scenario.h"
#include "sim/scenario_devices.h"
#include "sim/sim_gpio.h"
#include "sim/sim_iio_device.h"
#include "sim/sim_imu_can.h"
#include "sim/sim_imu_device.h"
#include "sim/sim_imu_serial.h"
#include "sim/sim_table_server.h"

namespace {

namespace fs = std::filesystem;

int run_offline(const sweepbench::sim::Scenario& scenario, const fs::path& out_dir) {
  const sweepbench::sim::Recording recording = sweepbench::sim::simulate_recording(scenario);
  sweepbench::sim::write_recording_csv(recording, out_dir);
  std::printf(
      "benchsim: wrote %s (%zu samples), %s (%zu samples), %s for scenario '%s'\n",
      (out_dir / "reference.csv").c_str(), recording.reference.size(),
      (out_dir / "response.csv").c_str(), recording.response.size(),
      (out_dir / "truth.json").c_str(), scenario.name.c_str());
  return 0;
}

// Writes `text` to `file` atomically (a reader polling for it never sees half of it).
void write_file_atomically(const fs::path& file, const std::string& text) {
  const fs::path tmp = file.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << text << '\n';
    if (!out) throw std::runtime_error("cannot write " + tmp.string());
  }
  fs::rename(tmp, file);
}

int run_live(const sweepbench::sim::Scenario& scenario, const std::string& scenario_path,
             const fs::path& endpoints_file) {
  using namespace sweepbench::sim;
  const DeviceScenario devices =
      parse_device_scenario(scenario, fs::absolute(scenario_path).parent_path().string());
  const DeviceTransports& tr = devices.transports;

  // SIGTERM/SIGINT are taken synchronously by the main thread (sigtimedwait); every worker
  // inherits the blocked mask. SIGPIPE: peers hang up, which each device handles itself.
  sigset_t quit;
  sigemptyset(&quit);
  sigaddset(&quit, SIGTERM);
  sigaddset(&quit, SIGINT);
  pthread_sigmask(SIG_BLOCK, &quit, nullptr);
  signal(SIGPIPE, SIG_IGN);

  fs::path run_dir = tr.run_dir;
  if (run_dir.empty()) {
    char tmpl[] = "/tmp/benchsim-XXXXXX";
    if (mkdtemp(tmpl) == nullptr) throw std::runtime_error("cannot create a run directory in /tmp");
    run_dir = tmpl;
  } else {
    fs::create_directories(run_dir);
  }
  run_dir = fs::absolute(run_dir);

  BenchWorld world;
  nlohmann::json endpoints = nlohmann::json::object();
  std::unique_ptr<SimGpio> gpio;
  std::unique_ptr<SimImuSerial> serial;
  std::unique_ptr<SimImuCan> can;
  std::unique_ptr<SimIioDevice> iio;
  std::unique_ptr<SimTableServer> table;
  if (tr.gpio.enabled) {
    gpio = std::make_unique<SimGpio>(world, devices.gpio, (run_dir / "gpio.sock").string());
    endpoints["gpio_socket"] = gpio->socket_path();
  }
  if (tr.imu_serial.enabled) {
    serial = std::make_unique<SimImuSerial>(
        tr.imu_serial.layout.empty() ? sweepbench::drivers::ImuFrameLayout::default_serial()
                                     : sweepbench::drivers::ImuFrameLayout::load(tr.imu_serial.layout),
        devices.faults.imu_serial, derive_seed(scenario.seed, 400));
    endpoints["imu_serial_pty"] = serial->slave_path();
  }
  if (tr.imu_can.enabled) {
    can = std::make_unique<SimImuCan>(
        tr.imu_can.layout.empty() ? sweepbench::drivers::CanImuLayout::default_can()
                                  : sweepbench::drivers::CanImuLayout::load(tr.imu_can.layout),
        devices.faults.imu_can, (run_dir / "imu_can.sock").string(), tr.imu_can.interface);
    if (can->interface().empty())
      endpoints["imu_can_socket"] = can->socket_path();
    else
      endpoints["imu_can_interface"] = can->interface();
  }
  if (tr.iio.enabled) {
    iio = std::make_unique<SimIioDevice>(world, scenario, devices,
                                         (run_dir / "iio" / "iio:device0").string(),
                                         (run_dir / "dev" / "iio:device0").string());
    endpoints["iio_dir"] = iio->dir();
    endpoints["iio_device"] = iio->device_path();
  }
  if (tr.modbus_tcp.enabled || tr.modbus_rtu.enabled) {
    table = std::make_unique<SimTableServer>(world, scenario, devices);
    if (tr.modbus_tcp.enabled)
      endpoints["modbus_tcp"] = {{"host", table->host()}, {"port", table->port()}};
    if (tr.modbus_rtu.enabled) endpoints["modbus_rtu_pty"] = table->rtu_pty_path();
  }
  SimImuDevice imu(world, scenario, serial.get(), can.get(), gpio.get());

  // The truth of this run's whole chain over the scenario's sweep range: the same quantities as
  // the offline truth.json (recording.h), plus the world's clock so clients can relate times.
  const Truth truth(imu.simulator().chain(), scenario.imu_latency_s, scenario.reference.delay_s,
                    scenario.reference.quantity, scenario.sweep.f_min_hz(),
                    scenario.sweep.f_max_hz());
  nlohmann::json truth_json = truth_to_json(truth);
  truth_json["scenario"] = scenario.name;
  truth_json["live"] = {{"epoch_monotonic_ns", world.epoch_ns()},
                        {"imu_output_rate_nominal_hz", imu.simulator().output_rate_nominal_hz()},
                        {"reference_rate_hz", scenario.reference.rate_hz}};
  if (scenario.reference.adc)
    truth_json["live"]["adc_scale_mv_per_lsb"] = scenario.reference.adc->scale_mv_per_lsb();
  // The IMU's output grid on CLOCK_MONOTONIC, so a client can put each frame at its sample
  // instant from the wire counter alone: output i (counter i mod 65536) is stamped
  // imu_counter0_monotonic_ns + i * imu_output_period_ns (the host period, drift included).
  const ImuSimulator& imu_sim = imu.simulator();
  truth_json["live"]["imu_output_period_ns"] =
      imu_sim.internal_period_host_s() * imu_sim.spec().decimation * 1e9;
  truth_json["live"]["imu_counter0_monotonic_ns"] =
      world.monotonic_ns(imu_sim.host_time_of_internal_sample(0));
  const fs::path truth_file = run_dir / "truth.json";
  write_file_atomically(truth_file, truth_json.dump(2));
  endpoints["truth"] = truth_file.string();

  if (gpio) gpio->start();
  if (iio) iio->start();
  if (table) table->start();
  imu.start();
  const std::string line = endpoints.dump();
  write_file_atomically(endpoints_file, line);
  std::printf("%s\n", line.c_str());
  std::fflush(stdout);

  for (;;) {
    timespec wait{0, 200'000'000};
    const int sig = sigtimedwait(&quit, nullptr, &wait);
    if (sig == SIGTERM || sig == SIGINT) break;
  }
  imu.stop();
  if (table) table->stop();
  if (iio) iio->stop();
  if (gpio) gpio->stop();
  std::fprintf(stderr, "benchsim: lateness %s\n", lateness_json("imu", imu.lateness()).c_str());
  if (iio) std::fprintf(stderr, "benchsim: lateness %s\n", lateness_json("iio", iio->lateness()).c_str());
  if (table)
    std::fprintf(stderr, "benchsim: lateness %s\n", lateness_json("table", table->lateness()).c_str());
  if (imu.stalled_frames() > 0)
    std::fprintf(stderr, "benchsim: imu output stalled (magic register): %llu frames not sent\n",
                 static_cast<unsigned long long>(imu.stalled_frames()));
  if (serial) {
    const auto& s = serial->stats();
    std::fprintf(stderr,
                 "benchsim: imu_serial frames_sent %llu dropped_by_fault %llu corrupted %llu "
                 "lost_queue_full %llu stalled %llu\n",
                 static_cast<unsigned long long>(s.frames_sent),
                 static_cast<unsigned long long>(s.frames_dropped_by_fault),
                 static_cast<unsigned long long>(s.frames_corrupted),
                 static_cast<unsigned long long>(s.frames_lost_full),
                 static_cast<unsigned long long>(s.frames_stalled));
  }
  if (can) {
    const auto& s = can->stats();
    std::fprintf(stderr, "benchsim: imu_can samples_sent %llu frames_sent %llu lost_queue_full %llu\n",
                 static_cast<unsigned long long>(s.samples_sent),
                 static_cast<unsigned long long>(s.frames_sent),
                 static_cast<unsigned long long>(s.frames_lost_full));
  }
  if (iio) {
    const auto s = iio->stats();
    std::fprintf(stderr, "benchsim: iio scans_sampled %llu written %llu overrun %llu\n",
                 static_cast<unsigned long long>(s.scans_sampled),
                 static_cast<unsigned long long>(s.scans_written),
                 static_cast<unsigned long long>(s.scans_overrun));
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"benchsim: a simulated vibration table, angle ADC, IMU and GPIO lines"};
  std::string scenario_path;
  std::string offline_out;
  app.add_option("--scenario", scenario_path, "scenario JSON (sim/scenarios/)")->required();
  std::string endpoints_out;
  auto* offline = app.add_option(
      "--offline-out", offline_out,
      "write reference.csv, response.csv and truth.json to this directory and exit");
  app.add_option("--endpoints", endpoints_out,
                 "run the live bench; write where it listens to this JSON file")
      ->excludes(offline);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : 2;
  }

  sweepbench::sim::Scenario scenario;
  try {
    scenario = sweepbench::sim::load_scenario(scenario_path);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "benchsim: %s\n", e.what());
    return 2;
  }

  try {
    if (!offline_out.empty()) return run_offline(scenario, offline_out);
    if (!endpoints_out.empty()) return run_live(scenario, scenario_path, endpoints_out);
    std::fprintf(stderr, "benchsim: nothing to do: give --offline-out DIR or --endpoints FILE\n");
    return 2;
  } catch (const std::invalid_argument& e) {
    // The simulators validate what the parser lets through (a ScenarioError is one of these):
    // still a bad scenario, so the same exit status.
    std::fprintf(stderr, "benchsim: %s: %s\n", scenario_path.c_str(), e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "benchsim: %s\n", e.what());
    return 1;
  }
}
