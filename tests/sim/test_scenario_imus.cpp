// Several IMUs on one table (scenario "imus", docs/scenario.md "imus"): parsing with every error
// naming its path, the device sections they imply (transports, per-position faults, the CAN
// buses of imus[i].can_bus and the ids on each), and the offline recording with one response
// and truth per position (in process and through the real benchsim binary).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include "sim/recording.h"
#include "sim/scenario.h"
#include "sim/scenario_devices.h"
#include "tests/sim/benchsim_process.h"

namespace sweepbench::sim {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

const fs::path kScenarioDir = fs::path(SWEEPBENCH_SOURCE_DIR) / "sim" / "scenarios";

// The short scenario with `imus` instead of `imu`: P1 serial, P2 serial, P3 CAN, P4 CAN at
// offset 0x10, noise-free paper units.
json two_by_two() {
  json j = sweepbench::testing::short_scenario("imus-test");
  j.erase("imu");
  j["imus"] = json::parse(R"([
    {"position": "P1", "transport": "serial", "latency_s": 0.001},
    {"position": "P2", "serial_number": "S-2", "transport": "serial"},
    {"position": "P3", "transport": "can"},
    {"position": "P4", "transport": "can", "can_id_offset": 16}
  ])");
  return j;
}

// The message of the ScenarioError that parsing `j` (scenario, then the device sections)
// throws, or "" if it does not.
std::string error_of(const json& j) {
  try {
    const Scenario sc = parse_scenario(j);
    (void)parse_device_scenario(sc, SWEEPBENCH_SOURCE_DIR);
  } catch (const ScenarioError& e) {
    return e.what();
  }
  return "";
}

// two_by_two() with `patch` merged into imus[index].
json with_entry(std::size_t index, const std::string& patch) {
  json j = two_by_two();
  j["imus"][index].merge_patch(json::parse(patch));
  return j;
}

// two_by_two() with P3 on `p3_bus` and P4 on `p4_bus` at `p4_offset` ("" = no can_bus: the
// default bus).
json on_buses(const std::string& p3_bus, std::uint32_t p4_offset, const std::string& p4_bus) {
  json j = two_by_two();
  if (!p3_bus.empty()) j["imus"][2]["can_bus"] = p3_bus;
  if (!p4_bus.empty()) j["imus"][3]["can_bus"] = p4_bus;
  j["imus"][3]["can_id_offset"] = p4_offset;
  return j;
}

TEST(ScenarioImus, FourUnitsParsesWithItsPositionsTransportsAndOffsets) {
  const Scenario sc = load_scenario(kScenarioDir / "four-units.json");
  ASSERT_EQ(sc.imus.size(), 4u);
  const char* names[] = {"P1", "P2", "P3", "P4"};
  std::set<std::uint64_t> seeds;
  for (std::size_t i = 0; i < 4; ++i) {
    const ImuPosition& p = sc.imus[i];
    EXPECT_EQ(p.position, names[i]);
    EXPECT_EQ(p.serial_number, "SIM-4U-" + std::to_string(i + 1));
    EXPECT_EQ(p.transport, i < 2 ? ImuTransportKind::serial : ImuTransportKind::can);
    EXPECT_EQ(p.imu.model.name(), "paper");
    seeds.insert(p.seed);
  }
  EXPECT_EQ(seeds.size(), 4u) << "every position has its own seed";
  EXPECT_EQ(sc.imus[2].can_id_offset, 0u);
  EXPECT_EQ(sc.imus[3].can_id_offset, 0x10u);
  EXPECT_NE(sc.imus[0].imu.clock.drift_ppm, sc.imus[1].imu.clock.drift_ppm);
  EXPECT_NE(sc.imus[0].imu.noise.white_rms, sc.imus[1].imu.noise.white_rms);
  // `imu` is the first position's, for what knows one IMU.
  EXPECT_EQ(sc.imu.noise.white_rms, sc.imus[0].imu.noise.white_rms);
  EXPECT_EQ(sc.imu_latency_s, sc.imus[0].latency_s);

  const DeviceScenario d = parse_device_scenario(sc, kScenarioDir.string());
  EXPECT_TRUE(d.transports.imu_serial.enabled);
  EXPECT_TRUE(d.transports.imu_can.enabled);
  EXPECT_EQ(d.position_faults.size(), 4u);
}

TEST(ScenarioImus, DefaultsAndTheTransportsThePositionsNeed) {
  const Scenario sc = parse_scenario(two_by_two());
  EXPECT_EQ(sc.imus[0].serial_number, "SIM-P1");
  EXPECT_EQ(sc.imus[1].serial_number, "S-2");
  EXPECT_EQ(sc.imus[0].latency_s, 0.001);
  EXPECT_EQ(sc.imus[1].latency_s, 0.0);
  EXPECT_EQ(sc.imus[1].imu.average, 5) << "today's imu defaults";
  EXPECT_EQ(sc.imus[1].imu.model.name(), "paper");

  json serial_only = two_by_two();
  serial_only["imus"].erase(3);
  serial_only["imus"].erase(2);
  const Scenario s1 = parse_scenario(serial_only);
  DeviceScenario d = parse_device_scenario(s1, SWEEPBENCH_SOURCE_DIR);
  EXPECT_TRUE(d.transports.imu_serial.enabled);
  EXPECT_FALSE(d.transports.imu_can.enabled);

  json can_only = two_by_two();
  can_only["imus"].erase(1);
  can_only["imus"].erase(0);
  can_only["transports"]["imu_serial"] = json::object();  // an object: layout options only
  d = parse_device_scenario(parse_scenario(can_only), SWEEPBENCH_SOURCE_DIR);
  EXPECT_FALSE(d.transports.imu_serial.enabled);
  EXPECT_TRUE(d.transports.imu_can.enabled);
}

TEST(ScenarioImus, CanPositionsWithoutABusShareTheDefaultOne) {
  const Scenario sc = parse_scenario(two_by_two());
  EXPECT_EQ(sc.imus[2].can_bus, "");
  const DeviceScenario d = parse_device_scenario(sc, SWEEPBENCH_SOURCE_DIR);
  ASSERT_EQ(d.can_buses.size(), 1u);
  EXPECT_EQ(d.can_buses[0].name, "");
  EXPECT_EQ(d.can_buses[0].socket_file, "imu_can.sock");
  EXPECT_EQ(d.can_buses[0].interface, "");
  EXPECT_EQ(d.can_buses[0].positions, (std::vector<std::size_t>{2, 3}));

  json serial_only = two_by_two();
  serial_only["imus"].erase(3);
  serial_only["imus"].erase(2);
  EXPECT_TRUE(
      parse_device_scenario(parse_scenario(serial_only), SWEEPBENCH_SOURCE_DIR).can_buses.empty());
}

TEST(ScenarioImus, PositionsOnDifferentBusesMayShareIds) {
  // P3 on the default bus, P4 on "b-2", both at offset 0: the same ids, on two buses.
  const Scenario sc = parse_scenario(on_buses("", 0, "b-2"));
  EXPECT_EQ(sc.imus[3].can_bus, "b-2");
  DeviceScenario d = parse_device_scenario(sc, SWEEPBENCH_SOURCE_DIR);
  ASSERT_EQ(d.can_buses.size(), 2u);
  EXPECT_EQ(d.can_buses[0].name, "");
  EXPECT_EQ(d.can_buses[0].socket_file, "imu_can.sock");
  EXPECT_EQ(d.can_buses[0].positions, (std::vector<std::size_t>{2}));
  EXPECT_EQ(d.can_buses[1].name, "b-2");
  EXPECT_EQ(d.can_buses[1].socket_file, "imu_can-b-2.sock");
  EXPECT_EQ(d.can_buses[1].positions, (std::vector<std::size_t>{3}));

  // Two named buses, in order of their first position; a fifth position shares P4's bus with
  // its own ids.
  json j = on_buses("zeta", 0, "alpha");
  j["imus"].push_back(
      {{"position", "P5"}, {"transport", "can"}, {"can_bus", "alpha"}, {"can_id_offset", 16}});
  d = parse_device_scenario(parse_scenario(j), SWEEPBENCH_SOURCE_DIR);
  ASSERT_EQ(d.can_buses.size(), 2u);
  EXPECT_EQ(d.can_buses[0].name, "zeta");
  EXPECT_EQ(d.can_buses[0].positions, (std::vector<std::size_t>{2}));
  EXPECT_EQ(d.can_buses[1].name, "alpha");
  EXPECT_EQ(d.can_buses[1].positions, (std::vector<std::size_t>{3, 4}));
  // ... but not P4's ids.
  j["imus"][4]["can_id_offset"] = 0;
  EXPECT_EQ(error_of(j).rfind("scenario: imus[4].can_id_offset: imus[4] (\"P5\") and imus[3] "
                              "(\"P4\") both send CAN id 0x101 on bus \"alpha\"",
                              0),
            0u)
      << error_of(j);

  // On SocketCAN a bus is an interface: the default bus is transports.imu_can.interface, a
  // named one the interface of that name.
  json socketcan = on_buses("", 0, "vcan1");
  socketcan["transports"]["imu_can"] = {{"interface", "vcan0"}};
  d = parse_device_scenario(parse_scenario(socketcan), SWEEPBENCH_SOURCE_DIR);
  ASSERT_EQ(d.can_buses.size(), 2u);
  EXPECT_EQ(d.can_buses[0].interface, "vcan0");
  EXPECT_EQ(d.can_buses[1].interface, "vcan1");
  EXPECT_EQ(d.can_buses[1].socket_file, "");
}

TEST(ScenarioImus, ThroughputEightImuPutsEachCanPositionOnABusOfItsOwn) {
  const Scenario sc = load_scenario(kScenarioDir / "throughput-8imu.json");
  const DeviceScenario d = parse_device_scenario(sc, kScenarioDir.string());
  ASSERT_EQ(d.can_buses.size(), 4u);
  for (std::size_t b = 0; b < 4; ++b) {
    SCOPED_TRACE(b);
    EXPECT_EQ(d.can_buses[b].name, "can" + std::to_string(b + 1));
    EXPECT_EQ(d.can_buses[b].positions, (std::vector<std::size_t>{4 + b})) << "P5..P8";
    // The bench config (config/benches/sim-throughput-8imu.json) reads these offsets.
    EXPECT_EQ(sc.imus[4 + b].can_id_offset, 0x10 * b);
  }
}

TEST(ScenarioImus, PerPositionFaultsByTransport) {
  json j =
      with_entry(1, R"({"faults": {"stall_at_s": 1.5, "stall_s": 0.5, "corrupt_every_n": 9}})");
  j["imus"][3]["faults"] = {{"drop_every_n", 10}};
  const Scenario sc = parse_scenario(j);
  const DeviceScenario d = parse_device_scenario(sc, SWEEPBENCH_SOURCE_DIR);
  EXPECT_EQ(d.position_faults[0].stall_at_s, kNever);
  EXPECT_EQ(d.position_faults[1].stall_at_s, 1.5);
  EXPECT_EQ(d.position_faults[1].corrupt_every_n, 9u);
  EXPECT_EQ(d.position_faults[2].drop_every_n, 0u);
  EXPECT_EQ(d.position_faults[3].drop_every_n, 10u);
}

struct BadCase {
  std::string what;
  json scenario;
  std::string message;  // the start of the error after "scenario: "
};

TEST(ScenarioImus, EveryErrorNamesItsPath) {
  json both = two_by_two();
  both["imu"] = json::object();
  json empty = two_by_two();
  empty["imus"] = json::array();
  json nine = two_by_two();
  for (int i = 0; i < 5; ++i)
    nine["imus"].push_back({{"position", "Q" + std::to_string(i)}, {"transport", "serial"}});
  json missing = two_by_two();
  missing["imus"][1].erase("position");
  json strobe = two_by_two();
  strobe["gpio"] = {{"imu_strobe", true}};
  json global_fault = two_by_two();
  global_fault["faults"] = {{"imu_serial", {{"drop_every_n", 3}}}};
  json serial_off = two_by_two();
  serial_off["transports"]["imu_serial"] = false;
  json interface_bus = on_buses("", 0, "vcan0123456789ab");
  interface_bus["transports"]["imu_can"] = {{"interface", "vcan0"}};
  json named_interface = on_buses("", 0, "vcan0");
  named_interface["transports"]["imu_can"] = {{"interface", "vcan0"}};
  const BadCase cases[] = {
      {"both imu and imus", both, "imus: not with imu"},
      {"empty", empty, "imus: expected an array of 1 to 8 IMU positions, got 0 entries"},
      {"nine", nine, "imus: expected an array of 1 to 8 IMU positions, got 9 entries"},
      {"position missing", missing, "imus[1].position: missing"},
      {"position charset", with_entry(0, R"({"position": "P 1"})"), "imus[0].position: must be"},
      {"position length", with_entry(0, R"({"position": "ABCDEFGHIJKLMNOPQ"})"),
       "imus[0].position: must be 1-16"},
      {"duplicate", with_entry(2, R"({"position": "P1"})"),
       "imus[2].position: \"P1\" is already imus[0]'s position"},
      {"serial number", with_entry(1, R"({"serial_number": ""})"), "imus[1].serial_number:"},
      {"serial number ascii", with_entry(1, "{\"serial_number\": \"S\\u00e9\"}"),
       "imus[1].serial_number: must be 1-64 printable ASCII"},
      {"transport", with_entry(0, R"({"transport": "usb"})"),
       "imus[0].transport: unknown transport 'usb'"},
      {"offset on serial", with_entry(0, R"({"can_id_offset": 16})"),
       "imus[0].can_id_offset: only with transport \"can\""},
      {"offset negative", with_entry(3, R"({"can_id_offset": -1})"), "imus[3].can_id_offset:"},
      {"noise", with_entry(2, R"({"noise": {"white_dps": -1}})"),
       "imus[2].noise.white_dps: must be a number >= 0"},
      {"unknown key", with_entry(1, R"({"averge": 3})"), "imus[1].averge: unknown key"},
      {"average", with_entry(1, R"({"average": 0})"), "imus[1].average:"},
      {"axis sign", with_entry(3, R"({"axis_sign": 0})"), "imus[3].axis_sign: must be 1 or -1"},
      {"model", with_entry(0, R"({"model": "nope"})"), "imus[0].model:"},
      {"jitter", with_entry(1, R"({"jitter_s": 0.01})"), "imus[1].jitter_s: must be < half"},
      {"nyquist", with_entry(2, R"({"decimation": 50})"),
       "sweep: highest frequency 40 Hz must be below the IMU output's Nyquist frequency 20 Hz "
       "(imus[2].internal_rate_hz"},
      {"faults key by transport", with_entry(2, R"({"faults": {"corrupt_every_n": 3}})"),
       "imus[2].faults.corrupt_every_n: unknown key"},
      {"faults value", with_entry(0, R"({"faults": {"stall_s": 0}})"),
       "imus[0].faults.stall_s: must be a number > 0"},
      {"faults type", with_entry(0, R"({"faults": 3})"), "imus[0].faults:"},
      {"offset beyond 11 bits", with_entry(3, R"({"can_id_offset": 1792})"),
       "imus[3].can_id_offset: can layout: id 0x101 + offset 0x700 exceeds 0x7FF"},
      {"overlapping ids", with_entry(3, R"({"can_id_offset": 2})"),
       "imus[3].can_id_offset: imus[3] (\"P4\") and imus[2] (\"P3\") both send CAN id 0x103 "
       "on the shared bus"},
      {"bus on serial", with_entry(1, R"({"can_bus": "can1"})"),
       "imus[1].can_bus: only with transport \"can\""},
      {"bus charset", with_entry(2, R"({"can_bus": "can 1"})"),
       "imus[2].can_bus: must be 1-16 characters of [A-Za-z0-9_-] (got \"can 1\")"},
      {"bus path", with_entry(2, R"({"can_bus": "../x"})"),
       "imus[2].can_bus: must be 1-16 characters of [A-Za-z0-9_-] (got \"../x\")"},
      {"bus empty", with_entry(2, R"({"can_bus": ""})"),
       "imus[2].can_bus: must be 1-16 characters of [A-Za-z0-9_-] (got \"\")"},
      {"bus length", with_entry(3, R"({"can_bus": "ABCDEFGHIJKLMNOPQ"})"),
       "imus[3].can_bus: must be 1-16 characters of [A-Za-z0-9_-] (got \"ABCDEFGHIJKLMNOPQ\")"},
      {"bus type", with_entry(3, R"({"can_bus": 1})"), "imus[3].can_bus:"},
      {"overlapping ids on a named bus", on_buses("b1", 2, "b1"),
       "imus[3].can_id_offset: imus[3] (\"P4\") and imus[2] (\"P3\") both send CAN id 0x103 "
       "on bus \"b1\""},
      {"interface name too long", interface_bus,
       "imus[3].can_bus: \"vcan0123456789ab\" is not a SocketCAN interface name (at most 15 "
       "characters"},
      {"a bus named as the interface is the default bus", named_interface,
       "imus[3].can_id_offset: imus[3] (\"P4\") and imus[2] (\"P3\") both send CAN id 0x101 "
       "on the shared bus"},
      {"strobe", strobe, "gpio.imu_strobe: the strobe times a single IMU; use imu"},
      {"global stream faults", global_fault, "faults.imu_serial: not with imus"},
      {"serial transport off", serial_off,
       "transports.imu_serial: false, but imus[0] (\"P1\") sends on it"},
  };
  for (const BadCase& c : cases) {
    const std::string e = error_of(c.scenario);
    EXPECT_EQ(e.rfind("scenario: " + c.message, 0), 0u) << c.what << ": got \"" << e << "\"";
  }
}

TEST(ScenarioImus, ASinglePositionDiffersFromImuOnlyInItsNoiseStreams) {
  json single = sweepbench::testing::short_scenario("one");
  single["imu"]["noise"] = {{"white_dps", 0.001}};
  json one = single;
  json entry = single["imu"];
  entry["position"] = "P1";
  entry["transport"] = "serial";
  one.erase("imu");
  one["imus"] = json::array({entry});
  const Recording a = simulate_recording(parse_scenario(single));
  const Recording b = simulate_recording(parse_scenario(one));
  ASSERT_EQ(b.units.size(), 1u);
  ASSERT_EQ(a.response.size(), b.units[0].response.size());
  EXPECT_EQ(truth_to_json(a.truth).dump(), truth_to_json(b.units[0].truth).dump());
  EXPECT_EQ(a.reference.size(), b.reference.size());
  for (std::size_t i = 0; i < a.reference.size(); ++i)
    ASSERT_EQ(a.reference[i].value, b.reference[i].value) << "one reference";
  std::size_t same = 0;
  for (std::size_t i = 0; i < a.response.size(); ++i) {
    // The same output grid; each stamp has its own jitter draw within +-0.2 ms.
    ASSERT_NEAR(a.response[i].t_s, b.units[0].response[i].t_s, 2 * 0.0002 + 1e-12);
    if (a.response[i].value == b.units[0].response[i].value) ++same;
  }
  EXPECT_LT(same, a.response.size() / 10) << "the position's noise is its own realisation";
}

TEST(ScenarioImus, OfflineRecordingHasOneResponseAndTruthPerPosition) {
  json j = two_by_two();
  j["imus"][0]["noise"] = {{"white_dps", 0.001}};
  j["imus"][1]["noise"] = {{"white_dps", 0.001}};
  j["imus"][2]["model"] = "ideal";
  j["imus"][3]["scale_factor"] = 0.9;
  j["imus"][3]["clock"] = {{"drift_ppm", 50}};
  const Scenario sc = parse_scenario(j);
  const Recording rec = simulate_recording(sc);
  ASSERT_EQ(rec.units.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(rec.units[i].position, sc.imus[i].position);
    EXPECT_GT(rec.units[i].response.size(), 2000u) << "400 Hz over 5.5 s";
  }
  // P1 and P2: the same model, independent noise: the responses differ, the truths agree up to
  // P1's 1 ms latency.
  std::size_t same = 0;
  for (std::size_t i = 0; i < rec.units[0].response.size(); ++i)
    if (rec.units[0].response[i].value == rec.units[1].response[i].value) ++same;
  EXPECT_LT(same, 100u);
  const auto& p1 = rec.units[0].truth.points();
  const auto& p2 = rec.units[1].truth.points();
  const auto& p3 = rec.units[2].truth.points();
  const auto& p4 = rec.units[3].truth.points();
  EXPECT_NEAR(p1.back().mag_db, p2.back().mag_db, 1e-12);
  EXPECT_NEAR(p2.back().phase_deg - p1.back().phase_deg, 360.0 * 40.0 * 0.001, 1e-6);
  // P3 (ideal) and P4 (scale 0.9, 50 ppm slow) have truths of their own.
  EXPECT_GT(std::abs(p3.back().mag_db - p2.back().mag_db), 0.05);
  EXPECT_NEAR(p4.front().mag_db - p2.front().mag_db, 20.0 * std::log10(0.9), 1e-3);
  EXPECT_NE(rec.units[3].truth.imu_chain().internal_period_host_s,
            rec.units[1].truth.imu_chain().internal_period_host_s);
  // The legacy fields are the first position's.
  EXPECT_EQ(rec.response.size(), rec.units[0].response.size());
  // Deterministic.
  const Recording again = simulate_recording(sc);
  EXPECT_EQ(again.units[1].response.back().value, rec.units[1].response.back().value);
}

TEST(ScenarioImus, BenchsimOfflineWritesUnitsDirectories) {
  testing::ScratchDir dir;
  const auto out = dir.path() / "out";
  const testing::RunResult r = testing::run_benchsim(
      {"--scenario", (kScenarioDir / "four-units.json").string(), "--offline-out", out.string()},
      dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(fs::exists(out / "reference.csv"));
  EXPECT_FALSE(fs::exists(out / "response.csv")) << "per position only";
  EXPECT_FALSE(fs::exists(out / "truth.json"));
  std::set<std::string> periods;
  for (const char* p : {"P1", "P2", "P3", "P4"}) {
    const fs::path unit = out / "units" / p;
    ASSERT_TRUE(fs::exists(unit / "response.csv")) << p;
    std::ifstream csv(unit / "response.csv");
    std::string header;
    std::getline(csv, header);
    EXPECT_EQ(header, "t_s,value");
    const json truth = json::parse(std::ifstream(unit / "truth.json"));
    EXPECT_EQ(truth.at("position"), p);
    EXPECT_EQ(truth.at("scenario"), "four-units");
    EXPECT_EQ(truth.at("points").size(), 400u);
    EXPECT_EQ(truth.at("imu_points").size(), 400u);
    periods.insert(truth.at("imu").at("internal_period_host_s").dump());
  }
  EXPECT_EQ(periods.size(), 4u) << "each unit's own clock is in its truth";

  // A bad position is refused offline too, naming its path.
  json bad = json::parse(std::ifstream(kScenarioDir / "four-units.json"));
  bad["imus"][3]["can_id_offset"] = 1;
  const auto file = dir.write("bad.json", bad.dump());
  const testing::RunResult b =
      testing::run_benchsim({"--scenario", file.string(), "--offline-out", out.string()}, dir);
  EXPECT_EQ(b.exit_code, 2);
  EXPECT_NE(b.err.find("imus[3].can_id_offset: imus[3] (\"P4\") and imus[2] (\"P3\")"),
            std::string::npos)
      << b.err;
}

}  // namespace
}  // namespace sweepbench::sim
