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

// "imu_can_socket" or "imu_can_interface" of `bus` into `entry`.
void add_bus_endpoint(nlohmann::json& entry, const SimCanBus& bus) {
  if (bus.interface().empty())
    entry["imu_can_socket"] = bus.socket_path();
  else
    entry["imu_can_interface"] = bus.interface();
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
  const drivers::CanImuLayout layout =
      tr.imu_can.enabled ? can_layout(tr) : drivers::CanImuLayout::default_can();
  buses_.reserve(devices.can_buses.size());
  std::vector<const Bus*> bus_of(scenario.imus.size(), nullptr);  // by position index
  for (const CanBusSpec& spec : devices.can_buses) {
    Bus b;
    b.spec = spec;
    b.bus = std::make_shared<SimCanBus>(
        spec.interface.empty() ? (run_dir / spec.socket_file).string() : std::string(),
        spec.interface);
    for (const std::size_t i : spec.positions) {
      const ImuSpec& imu = scenario.imus[i].imu;
      b.nominal_frames_per_s +=
          static_cast<double>(layout.frames().size()) * imu.internal_rate_hz / imu.decimation;
    }
    buses_.push_back(std::move(b));
    for (const std::size_t i : spec.positions) bus_of.at(i) = &buses_.back();
  }
  for (std::size_t i = 0; i < scenario.imus.size(); ++i) {
    const ImuPosition& p = scenario.imus[i];
    Unit u;
    u.position = &p;
    if (p.transport == ImuTransportKind::serial) {
      u.serial = std::make_unique<SimImuSerial>(serial_layout(tr), devices.position_faults[i],
                                                derive_seed(p.seed, 400));
    } else {
      u.bus = bus_of[i];
      if (u.bus == nullptr)
        throw std::logic_error("live imus: CAN position " + p.position + " is on no bus");
      u.can = std::make_unique<SimImuCan>(layout.with_id_offset(p.can_id_offset),
                                          devices.position_faults[i], u.bus->bus);
    }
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
  // The top level names one bus, for a client that reads a single one: the default bus's,
  // else the first CAN position's (buses_ is in order of first position).
  const Bus* top = nullptr;
  for (const Bus& b : buses_)
    if (b.spec.name.empty()) top = &b;
  if (top == nullptr && !buses_.empty()) top = &buses_.front();
  if (top != nullptr) add_bus_endpoint(endpoints, *top->bus);
  nlohmann::json imus = nlohmann::json::array();
  for (const Unit& u : units_) {
    nlohmann::json e = {{"position", u.position->position},
                        {"serial_number", u.position->serial_number}};
    if (u.serial) {
      e["imu_serial_pty"] = u.serial->slave_path();
    } else {
      add_bus_endpoint(e, *u.bus->bus);
      e["can_id_offset"] = u.position->can_id_offset;
    }
    e["truth"] = u.truth_file.string();
    imus.push_back(std::move(e));
  }
  endpoints["imus"] = std::move(imus);
}

void LiveImuPositions::print_buses(std::FILE* out) const {
  for (const Bus& b : buses_) {
    std::string positions;
    for (const Unit& u : units_)
      if (u.bus == &b) positions += (positions.empty() ? "" : ",") + u.position->position;
    const SimCanBus& bus = *b.bus;
    std::fprintf(out, "benchsim: imu_can bus %s %s %s positions %s nominal_frames_per_s %.0f\n",
                 b.spec.name.empty() ? "(default)" : b.spec.name.c_str(),
                 bus.interface().empty() ? "socket" : "interface",
                 bus.interface().empty() ? bus.socket_path().c_str() : bus.interface().c_str(),
                 positions.c_str(), b.nominal_frames_per_s);
  }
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
