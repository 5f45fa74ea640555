#include "sim/live_imus.h"

#include <fstream>
#include <stdexcept>

#include "sim/recording.h"

namespace sweepbench::sim {
namespace {

using ull = unsigned long long;

drivers::ImuFrameLayout serial_layout(const DeviceTransports& tr) {
  return tr.imu_serial.layout.empty() ? drivers::ImuFrameLayout::default_serial()
                                      : drivers::ImuFrameLayout::load(tr.imu_serial.layout);
}

drivers::CanImuLayout can_layout(const DeviceTransports& tr) {
  return tr.imu_can.layout.empty() ? drivers::CanImuLayout::default_can()
                                   : drivers::CanImuLayout::load(tr.imu_can.layout);
}

}  // namespace

void write_file_atomically(const std::filesystem::path& file, const std::string& text) {
  const std::filesystem::path tmp = file.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << text << '\n';
    if (!out) throw std::runtime_error("cannot write " + tmp.string());
  }
  std::filesystem::rename(tmp, file);
}

nlohmann::json live_truth_json(const Scenario& scenario, const BenchWorld& world,
                               const SimImuDevice& device) {
  const ImuSimulator& imu = device.simulator();
  const Truth truth(imu.chain(), device.unit().latency_s, scenario.reference.delay_s,
                    scenario.reference.quantity, scenario.sweep.f_min_hz(),
                    scenario.sweep.f_max_hz());
  nlohmann::json j = truth_to_json(truth);
  j["scenario"] = scenario.name;
  j["live"] = {{"epoch_monotonic_ns", world.epoch_ns()},
               {"imu_output_rate_nominal_hz", imu.output_rate_nominal_hz()},
               {"reference_rate_hz", scenario.reference.rate_hz}};
  if (scenario.reference.adc)
    j["live"]["adc_scale_mv_per_lsb"] = scenario.reference.adc->scale_mv_per_lsb();
  j["live"]["imu_output_period_ns"] = imu.internal_period_host_s() * imu.spec().decimation * 1e9;
  j["live"]["imu_counter0_monotonic_ns"] = world.monotonic_ns(imu.host_time_of_internal_sample(0));
  return j;
}

LiveImuPositions::LiveImuPositions(BenchWorld& world, const Scenario& scenario,
                                   const DeviceScenario& devices,
                                   const std::filesystem::path& run_dir) {
  const DeviceTransports& tr = devices.transports;
  if (tr.imu_can.enabled)
    bus_ = std::make_shared<SimCanBus>((run_dir / "imu_can.sock").string(), tr.imu_can.interface);
  for (std::size_t i = 0; i < scenario.imus.size(); ++i) {
    const ImuPosition& p = scenario.imus[i];
    Unit u;
    u.position = &p;
    if (p.transport == ImuTransportKind::serial)
      u.serial = std::make_unique<SimImuSerial>(serial_layout(tr), devices.position_faults[i],
                                                derive_seed(p.seed, 400));
    else
      u.can = std::make_unique<SimImuCan>(can_layout(tr).with_id_offset(p.can_id_offset),
                                          devices.position_faults[i], bus_);
    u.device =
        std::make_unique<SimImuDevice>(world, ImuUnit::position_of(p, static_cast<int>(i) + 1),
                                       u.serial.get(), u.can.get(), nullptr);
    nlohmann::json truth = live_truth_json(scenario, world, *u.device);
    truth["position"] = p.position;
    truth["serial_number"] = p.serial_number;
    u.truth_file = run_dir / ("truth-" + p.position + ".json");
    write_file_atomically(u.truth_file, truth.dump(2));
    units_.push_back(std::move(u));
  }
}

LiveImuPositions::~LiveImuPositions() {
  stop();
}

void LiveImuPositions::start() {
  for (Unit& u : units_) u.device->start();
}

void LiveImuPositions::stop() {
  for (Unit& u : units_) u.device->stop();
}

void LiveImuPositions::add_endpoints(nlohmann::json& endpoints) const {
  if (bus_) {
    if (bus_->interface().empty())
      endpoints["imu_can_socket"] = bus_->socket_path();
    else
      endpoints["imu_can_interface"] = bus_->interface();
  }
  nlohmann::json imus = nlohmann::json::array();
  for (const Unit& u : units_) {
    nlohmann::json e = {{"position", u.position->position},
                        {"serial_number", u.position->serial_number}};
    if (u.serial) {
      e["imu_serial_pty"] = u.serial->slave_path();
    } else {
      if (bus_->interface().empty())
        e["imu_can_socket"] = bus_->socket_path();
      else
        e["imu_can_interface"] = bus_->interface();
      e["can_id_offset"] = u.position->can_id_offset;
    }
    e["truth"] = u.truth_file.string();
    imus.push_back(std::move(e));
  }
  endpoints["imus"] = std::move(imus);
}

void LiveImuPositions::print_stats(std::FILE* out) const {
  for (const Unit& u : units_) {
    const std::string& name = u.position->position;
    std::fprintf(out, "benchsim: lateness %s\n",
                 lateness_json("imu", u.device->lateness(), name).c_str());
    if (u.device->stalled_frames() > 0)
      std::fprintf(out,
                   "benchsim: imu position %s output stalled (magic register): %llu frames not "
                   "sent\n",
                   name.c_str(), static_cast<ull>(u.device->stalled_frames()));
    if (u.serial) {
      const auto& s = u.serial->stats();
      std::fprintf(out,
                   "benchsim: imu_serial position %s frames_sent %llu dropped_by_fault %llu "
                   "corrupted %llu lost_queue_full %llu stalled %llu\n",
                   name.c_str(), static_cast<ull>(s.frames_sent),
                   static_cast<ull>(s.frames_dropped_by_fault),
                   static_cast<ull>(s.frames_corrupted), static_cast<ull>(s.frames_lost_full),
                   static_cast<ull>(s.frames_stalled));
    }
    if (u.can) {
      const auto s = u.can->stats();
      std::fprintf(out,
                   "benchsim: imu_can position %s samples_sent %llu frames_sent %llu "
                   "lost_queue_full %llu dropped_by_fault %llu\n",
                   name.c_str(), static_cast<ull>(s.samples_sent), static_cast<ull>(s.frames_sent),
                   static_cast<ull>(s.frames_lost_full),
                   static_cast<ull>(s.samples_dropped_by_fault));
    }
  }
}

}  // namespace sweepbench::sim
