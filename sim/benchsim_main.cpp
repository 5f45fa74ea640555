// benchsim: the simulated bench (DESIGN.md "Simulator"; docs/benchsim.md).
//
//   benchsim --scenario FILE.json --offline-out DIR
//       Writes DIR/reference.csv, DIR/response.csv and DIR/truth.json (the recording the bench
//       would capture, and its exact truth) without opening any device; prints one line.
//       With `imus`: DIR/reference.csv and DIR/units/<position>/{response.csv,truth.json}.
//
//   benchsim --scenario FILE.json --endpoints OUT.json
//       Runs the live bench in real time until SIGTERM/SIGINT: the table on Modbus TCP (and/or
//       RTU on a pty), the IMU
//       on a serial pty and/or the CAN test socket, the angle ADC as an IIO-like directory and
//       FIFO, the sim GPIO socket. Once everything listens it writes OUT.json (and prints the
//       same line on stdout) and the truth file; on exit it prints each worker's lateness.
//       With `imus`: one IMU worker per position (sim/live_imus.h), a pty per serial position,
//       one CAN transport per CAN bus (imus[i].can_bus; each bus's name, socket or interface,
//       positions and nominal frame rate printed on stderr at start), the endpoints' "imus"
//       list, a truth file each.
//
// Exit status: 0 success, 2 bad scenario or arguments (one-line error naming the field or
// file), 1 failure while running (e.g. the output directory cannot be written).
#include <signal.h>
#include <stdlib.h>
#include <time.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "sim/bench_world.h"
#include "sim/live_imus.h"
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
using namespace sweepbench::sim;
using ull = unsigned long long;

int run_offline(const Scenario& scenario, const std::string& scenario_path,
                const fs::path& out_dir) {
  if (!scenario.imus.empty()) {
    // The positions' device keys (faults, CAN ids) are checked offline too: the same scenario
    // must be servable live.
    (void)parse_device_scenario(scenario, fs::absolute(scenario_path).parent_path().string());
  }
  const Recording recording = simulate_recording(scenario);
  write_recording_csv(recording, out_dir);
  if (!scenario.imus.empty()) {
    std::printf(
        "benchsim: wrote %s (%zu samples) and %s/<position>/{response.csv,truth.json} "
        "for %zu positions of scenario '%s'\n",
        (out_dir / "reference.csv").c_str(), recording.reference.size(),
        (out_dir / "units").c_str(), recording.units.size(), scenario.name.c_str());
    return 0;
  }
  std::printf(
      "benchsim: wrote %s (%zu samples), %s (%zu samples), %s for scenario '%s'\n",
      (out_dir / "reference.csv").c_str(), recording.reference.size(),
      (out_dir / "response.csv").c_str(), recording.response.size(),
      (out_dir / "truth.json").c_str(), scenario.name.c_str());
  return 0;
}

fs::path make_run_dir(const DeviceTransports& tr) {
  fs::path run_dir = tr.run_dir;
  if (run_dir.empty()) {
    char tmpl[] = "/tmp/benchsim-XXXXXX";
    if (mkdtemp(tmpl) == nullptr) throw std::runtime_error("cannot create a run directory in /tmp");
    run_dir = tmpl;
  } else {
    fs::create_directories(run_dir);
  }
  return fs::absolute(run_dir);
}

// The scenario's single `imu`: its serial pty and/or CAN socket, its device, its truth file.
struct SingleImu {
  std::unique_ptr<SimImuSerial> serial;
  std::unique_ptr<SimImuCan> can;
  std::unique_ptr<SimImuDevice> device;

  void open_transports(const Scenario& scenario, const DeviceScenario& devices,
                       const fs::path& run_dir, nlohmann::json& endpoints) {
    const DeviceTransports& tr = devices.transports;
    if (tr.imu_serial.enabled) {
      serial = std::make_unique<SimImuSerial>(
          tr.imu_serial.layout.empty()
              ? sweepbench::drivers::ImuFrameLayout::default_serial()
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
  }

  void make_device(BenchWorld& world, const Scenario& scenario, SimGpio* gpio,
                   const fs::path& run_dir, nlohmann::json& endpoints) {
    device = std::make_unique<SimImuDevice>(world, scenario, serial.get(), can.get(), gpio);
    // The truth of this run's whole chain over the scenario's sweep range: the same quantities
    // as the offline truth.json (recording.h), plus the world's clock so clients can relate
    // times (live_truth_json).
    const fs::path truth_file = run_dir / "truth.json";
    write_file_atomically(truth_file, live_truth_json(scenario, world, *device).dump(2));
    endpoints["truth"] = truth_file.string();
  }

  void print_stats() const {
    if (device->stalled_frames() > 0)
      std::fprintf(stderr, "benchsim: imu output stalled (magic register): %llu frames not sent\n",
                   static_cast<ull>(device->stalled_frames()));
    if (serial) {
      const auto& s = serial->stats();
      std::fprintf(stderr,
                   "benchsim: imu_serial frames_sent %llu dropped_by_fault %llu corrupted %llu "
                   "lost_queue_full %llu stalled %llu\n",
                   static_cast<ull>(s.frames_sent), static_cast<ull>(s.frames_dropped_by_fault),
                   static_cast<ull>(s.frames_corrupted), static_cast<ull>(s.frames_lost_full),
                   static_cast<ull>(s.frames_stalled));
    }
    if (can) {
      const auto s = can->stats();
      std::fprintf(stderr,
                   "benchsim: imu_can samples_sent %llu frames_sent %llu lost_queue_full %llu\n",
                   static_cast<ull>(s.samples_sent), static_cast<ull>(s.frames_sent),
                   static_cast<ull>(s.frames_lost_full));
    }
  }
};

void wait_for_quit(const sigset_t& quit) {
  for (;;) {
    timespec wait{0, 200'000'000};
    const int sig = sigtimedwait(&quit, nullptr, &wait);
    if (sig == SIGTERM || sig == SIGINT) return;
  }
}

int run_live(const Scenario& scenario, const std::string& scenario_path,
             const fs::path& endpoints_file) {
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
  const fs::path run_dir = make_run_dir(tr);

  BenchWorld world;
  nlohmann::json endpoints = nlohmann::json::object();
  std::unique_ptr<SimGpio> gpio;
  SingleImu single;
  std::unique_ptr<LiveImuPositions> positions;
  std::unique_ptr<SimIioDevice> iio;
  std::unique_ptr<SimTableServer> table;
  if (tr.gpio.enabled) {
    gpio = std::make_unique<SimGpio>(world, devices.gpio, (run_dir / "gpio.sock").string());
    endpoints["gpio_socket"] = gpio->socket_path();
  }
  if (scenario.imus.empty()) single.open_transports(scenario, devices, run_dir, endpoints);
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
  if (scenario.imus.empty()) {
    single.make_device(world, scenario, gpio.get(), run_dir, endpoints);
  } else {
    positions = std::make_unique<LiveImuPositions>(world, scenario, devices, run_dir);
    positions->add_endpoints(endpoints);
    positions->print_buses(stderr);
  }

  if (gpio) gpio->start();
  if (iio) iio->start();
  if (table) table->start();
  if (single.device) single.device->start();
  if (positions) positions->start();
  const std::string line = endpoints.dump();
  write_file_atomically(endpoints_file, line);
  std::printf("%s\n", line.c_str());
  std::fflush(stdout);

  wait_for_quit(quit);
  if (single.device) single.device->stop();
  if (positions) positions->stop();
  if (table) table->stop();
  if (iio) iio->stop();
  if (gpio) gpio->stop();
  if (single.device) {
    std::fprintf(stderr, "benchsim: lateness %s\n",
                 lateness_json("imu", single.device->lateness()).c_str());
  }
  if (positions) positions->print_stats(stderr);
  if (iio) std::fprintf(stderr, "benchsim: lateness %s\n", lateness_json("iio", iio->lateness()).c_str());
  if (table)
    std::fprintf(stderr, "benchsim: lateness %s\n", lateness_json("table", table->lateness()).c_str());
  if (single.device) single.print_stats();
  if (iio) {
    const auto s = iio->stats();
    std::fprintf(stderr, "benchsim: iio scans_sampled %llu written %llu overrun %llu\n",
                 static_cast<ull>(s.scans_sampled), static_cast<ull>(s.scans_written),
                 static_cast<ull>(s.scans_overrun));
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

  Scenario scenario;
  try {
    scenario = load_scenario(scenario_path);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "benchsim: %s\n", e.what());
    return 2;
  }

  try {
    if (!offline_out.empty()) return run_offline(scenario, scenario_path, offline_out);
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
