#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <vector>

#include "drivers/register_map.h"
#include "tests/drivers/test_util.h"

namespace sweepbench::drivers {
namespace {

using ::testing::HasSubstr;
using testing::invalid_argument_message;
using testing::source_path;
using Json = nlohmann::json;

struct Expected {
  const char* name;
  RegisterTable table;
  std::uint16_t address;
  RegisterType type;
};

// DESIGN.md's table, typed in again rather than derived, so the shipped file is checked
// against the document.
const std::vector<Expected> kDesignTable = {
    {"command", RegisterTable::holding, 0, RegisterType::u16},
    {"sweep_mode", RegisterTable::holding, 1, RegisterType::u16},
    {"amplitude_unit", RegisterTable::holding, 2, RegisterType::u16},
    // The host keep-alive (docs/daemon.md "Host keep-alive", docs/benchsim.md).
    {"keepalive", RegisterTable::holding, 3, RegisterType::u16},
    {"comm_timeout_ms", RegisterTable::holding, 4, RegisterType::u16},
    {"f_start_hz", RegisterTable::holding, 10, RegisterType::f32},
    {"f_end_hz", RegisterTable::holding, 12, RegisterType::f32},
    {"duration_s", RegisterTable::holding, 14, RegisterType::f32},
    {"amplitude", RegisterTable::holding, 16, RegisterType::f32},
    {"preroll_s", RegisterTable::holding, 18, RegisterType::f32},
    {"postroll_s", RegisterTable::holding, 20, RegisterType::f32},
    {"state", RegisterTable::input, 0, RegisterType::u16},
    {"fault_code", RegisterTable::input, 1, RegisterType::u16},
    {"heartbeat", RegisterTable::input, 2, RegisterType::u16},
    {"current_freq_hz", RegisterTable::input, 10, RegisterType::f32},
    {"elapsed_s", RegisterTable::input, 12, RegisterType::f32},
    {"angle_deg", RegisterTable::input, 14, RegisterType::f32},
    {"max_angle_deg", RegisterTable::input, 20, RegisterType::f32},
    {"max_rate_dps", RegisterTable::input, 22, RegisterType::f32},
    {"max_accel_dps2", RegisterTable::input, 24, RegisterType::f32},
    {"f_max_hz", RegisterTable::input, 26, RegisterType::f32},
};

void expect_design_points(const RegisterMap& map, WordOrder order) {
  ASSERT_EQ(map.points().size(), kDesignTable.size());
  EXPECT_EQ(map.unit_id(), 1);
  for (const Expected& e : kDesignTable) {
    const RegisterPoint* p = map.find(e.name);
    ASSERT_NE(p, nullptr) << e.name;
    EXPECT_EQ(p->table, e.table) << e.name;
    EXPECT_EQ(p->address, e.address) << e.name;
    EXPECT_EQ(p->type, e.type) << e.name;
    EXPECT_EQ(p->scale, 1.0) << e.name;
    if (p->words() == 2) {
      EXPECT_EQ(p->word_order, order) << e.name;
    }
  }
  EXPECT_NO_THROW(require_vibration_table_points(map));
  EXPECT_TRUE(has_keepalive_points(map));
}

TEST(RegisterMap, ShippedGenericMapIsTheDesignTable) {
  expect_design_points(RegisterMap::load(source_path("config/tables/generic.json")),
                       WordOrder::high_first);
}

TEST(RegisterMap, BuiltInGenericEqualsTheShippedFile) {
  const RegisterMap file = RegisterMap::load(source_path("config/tables/generic.json"));
  const RegisterMap builtin = RegisterMap::generic();
  EXPECT_EQ(builtin.name(), file.name());
  expect_design_points(builtin, WordOrder::high_first);
  for (const RegisterPoint& p : file.points()) EXPECT_EQ(builtin.at(p.name).unit, p.unit);
}

TEST(RegisterMap, LowFirstMapDiffersOnlyInWordOrder) {
  expect_design_points(RegisterMap::load(source_path("config/tables/generic-lowfirst.json")),
                       WordOrder::low_first);
}

TEST(RegisterCodec, F32WordOrderIsData) {
  const RegisterMap high = RegisterMap::load(source_path("config/tables/generic.json"));
  const RegisterMap low = RegisterMap::load(source_path("config/tables/generic-lowfirst.json"));
  // 1.5f = 0x3FC00000; 180.25f = 0x43344000.
  EXPECT_EQ(encode(high.at("f_end_hz"), 1.5), (std::vector<std::uint16_t>{0x3FC0, 0x0000}));
  EXPECT_EQ(encode(low.at("f_end_hz"), 1.5), (std::vector<std::uint16_t>{0x0000, 0x3FC0}));
  const std::uint16_t hf[2] = {0x4334, 0x4000};
  const std::uint16_t lf[2] = {0x4000, 0x4334};
  EXPECT_EQ(decode(high.at("f_max_hz"), hf), 180.25);
  EXPECT_EQ(decode(low.at("f_max_hz"), lf), 180.25);
  EXPECT_NE(decode(low.at("f_max_hz"), hf), 180.25);
}

Json one_point(const Json& point) {
  return Json{{"name", "t"}, {"points", Json::array({point})}};
}

RegisterPoint point_of(const Json& point) {
  return RegisterMap::from_json(one_point(point)).points().at(0);
}

TEST(RegisterCodec, IntegerTypesWithScaleRoundTrip) {
  const RegisterPoint u16 = point_of(
      {{"name", "a"}, {"table", "input"}, {"address", 0}, {"type", "u16"}, {"scale", 0.1}});
  EXPECT_EQ(encode(u16, 123.4), (std::vector<std::uint16_t>{1234}));
  const std::uint16_t r1[1] = {1234};
  EXPECT_NEAR(decode(u16, r1), 123.4, 1e-12);

  const RegisterPoint i16 = point_of(
      {{"name", "a"}, {"table", "input"}, {"address", 0}, {"type", "i16"}, {"scale", 0.01}});
  EXPECT_EQ(encode(i16, -1.5), (std::vector<std::uint16_t>{static_cast<std::uint16_t>(-150)}));
  const std::uint16_t r2[1] = {0xFF6A};  // -150
  EXPECT_NEAR(decode(i16, r2), -1.5, 1e-12);

  const RegisterPoint u32h = point_of({{"name", "a"},
                                       {"table", "holding"},
                                       {"address", 0},
                                       {"type", "u32"},
                                       {"word_order", "high_first"}});
  const RegisterPoint u32l = point_of({{"name", "a"},
                                       {"table", "holding"},
                                       {"address", 0},
                                       {"type", "u32"},
                                       {"word_order", "low_first"}});
  EXPECT_EQ(encode(u32h, 0x12345678), (std::vector<std::uint16_t>{0x1234, 0x5678}));
  EXPECT_EQ(encode(u32l, 0x12345678), (std::vector<std::uint16_t>{0x5678, 0x1234}));
  const std::uint16_t r3[2] = {0xFFFF, 0x0001};
  EXPECT_EQ(decode(u32h, r3), 4294901761.0);
  EXPECT_EQ(decode(u32l, r3), 131071.0);
}

TEST(RegisterCodec, EveryGenericPointRoundTrips) {
  for (const char* file : {"config/tables/generic.json", "config/tables/generic-lowfirst.json"}) {
    const RegisterMap map = RegisterMap::load(source_path(file));
    for (const RegisterPoint& p : map.points()) {
      const double value = p.type == RegisterType::f32 ? 123.5 : 3.0;
      const auto regs = encode(p, value);
      ASSERT_EQ(regs.size(), p.words()) << p.name;
      EXPECT_EQ(decode(p, regs.data()), value) << file << " " << p.name;
    }
  }
}

TEST(RegisterCodec, OutOfRangeValuesAreRejectedNamingThePoint) {
  const RegisterPoint u16 =
      point_of({{"name", "heartbeat"}, {"table", "input"}, {"address", 0}, {"type", "u16"}});
  const RegisterPoint i16 =
      point_of({{"name", "temp"}, {"table", "input"}, {"address", 0}, {"type", "i16"}});
  const RegisterPoint f32 = point_of({{"name", "f"},
                                      {"table", "input"},
                                      {"address", 0},
                                      {"type", "f32"},
                                      {"word_order", "high_first"}});
  auto message = [](const RegisterPoint& p, double v) -> std::string {
    try {
      (void)encode(p, v);
    } catch (const std::out_of_range& e) {
      return e.what();
    }
    return "no error";
  };
  EXPECT_THAT(message(u16, 65536), HasSubstr("register point 'heartbeat': value 65536"));
  EXPECT_THAT(message(u16, -1), HasSubstr("out of range for u16"));
  EXPECT_THAT(message(i16, 32768), HasSubstr("out of range for i16"));
  EXPECT_THAT(message(u16, std::nan("")), HasSubstr("is not finite"));
  EXPECT_THAT(message(f32, 1e39), HasSubstr("does not fit f32"));
  EXPECT_EQ(encode(u16, 65535.4), (std::vector<std::uint16_t>{65535}));
  EXPECT_EQ(encode(i16, -32768), (std::vector<std::uint16_t>{0x8000}));
}

std::string map_error(const Json& json) {
  return invalid_argument_message([&] { (void)RegisterMap::from_json(json); });
}

TEST(RegisterMap, ValidationErrorsNameThePoint) {
  const Json base = Json::parse(R"({"name": "t", "word_order": "high_first", "points": [
      {"name": "command", "table": "holding", "address": 0, "type": "u16"},
      {"name": "f_start_hz", "table": "holding", "address": 10, "type": "f32"},
      {"name": "f_end_hz", "table": "holding", "address": 12, "type": "f32"},
      {"name": "state", "table": "input", "address": 10, "type": "u32"}]})");
  ASSERT_NO_THROW((void)RegisterMap::from_json(base));
  struct Case {
    const char* why;
    std::function<void(Json&)> edit;
    const char* expected;
  };
  const std::vector<Case> cases = {
      {"overlap", [](Json& j) { j["points"][2]["address"] = 11; },
       "register map: point 'f_end_hz': points[2].address: holding registers 11..12 overlap "
       "point 'f_start_hz' (10..11)"},
      {"unknown type", [](Json& j) { j["points"][1]["type"] = "f64"; },
       "point 'f_start_hz': points[1].type: unknown type 'f64'"},
      {"missing address", [](Json& j) { j["points"][3].erase("address"); },
       "point 'state': points[3].address: missing"},
      {"missing table", [](Json& j) { j["points"][0].erase("table"); },
       "point 'command': points[0].table: missing"},
      {"missing name", [](Json& j) { j["points"][0].erase("name"); }, "points[0].name: missing"},
      {"unknown table", [](Json& j) { j["points"][0]["table"] = "coil"; },
       "point 'command': points[0].table: unknown table 'coil'"},
      {"duplicate", [](Json& j) { j["points"][2]["name"] = "f_start_hz"; },
       "point 'f_start_hz': points[2].name: duplicate name (also points[1])"},
      {"word order on u16", [](Json& j) { j["points"][0]["word_order"] = "low_first"; },
       "point 'command': points[0].word_order: only 32-bit points have a word order"},
      {"no word order", [](Json& j) { j.erase("word_order"); },
       "point 'f_start_hz': points[1].word_order: missing (required for f32"},
      {"bad word order", [](Json& j) { j["points"][1]["word_order"] = "big"; },
       "points[1].word_order: unknown word order 'big'"},
      {"past the end", [](Json& j) { j["points"][1]["address"] = 65535; },
       "point 'f_start_hz': points[1].address: f32 at 65535 runs past register 65535"},
      {"address too big", [](Json& j) { j["points"][0]["address"] = 65536; },
       "points[0].address: value 65536 exceeds maximum 65535"},
      {"unknown key", [](Json& j) { j["points"][0]["adress"] = 3; },
       "points[0].adress: unknown key"},
      {"zero scale", [](Json& j) { j["points"][0]["scale"] = 0.0; },
       "points[0].scale: must not be 0"},
      {"unit id", [](Json& j) { j["unit_id"] = 0; }, "unit_id: must be 1..247"},
      {"empty", [](Json& j) { j["points"] = Json::array(); }, "points: must not be empty"},
      {"points not array", [](Json& j) { j["points"] = 3; }, "points: expected an array"},
      {"address as float", [](Json& j) { j["points"][0]["address"] = 1.5; },
       "points[0].address: expected an unsigned integer"},
  };
  for (const Case& c : cases) {
    Json j = base;
    c.edit(j);
    EXPECT_THAT(map_error(j), HasSubstr(c.expected)) << c.why;
  }
}

TEST(RegisterMap, SameAddressInDifferentTablesIsFine) {
  const Json j = Json::parse(R"({"points": [
      {"name": "a", "table": "holding", "address": 5, "type": "u16"},
      {"name": "b", "table": "input", "address": 5, "type": "u16"}]})");
  EXPECT_NO_THROW((void)RegisterMap::from_json(j));
}

TEST(RegisterMap, LookupByName) {
  const RegisterMap map = RegisterMap::generic();
  EXPECT_EQ(map.at(table_points::heartbeat).address, 2);
  EXPECT_EQ(map.find("nonexistent"), nullptr);
  try {
    (void)map.at("nonexistent");
    FAIL() << "no throw";
  } catch (const std::out_of_range& e) {
    EXPECT_STREQ(e.what(), "register map 'generic': no point 'nonexistent'");
  }
}

TEST(RegisterMap, RequireVibrationTablePointsNamesWhatIsMissing) {
  Json j = Json::parse(R"({"name": "partial", "points": [
      {"name": "command", "table": "holding", "address": 0, "type": "u16"}]})");
  EXPECT_THAT(
      invalid_argument_message([&] { require_vibration_table_points(RegisterMap::from_json(j)); }),
      HasSubstr("register map 'partial': missing point 'sweep_mode' (holding)"));
  j["points"][0]["table"] = "input";
  EXPECT_THAT(
      invalid_argument_message([&] { require_vibration_table_points(RegisterMap::from_json(j)); }),
      HasSubstr("point 'command' must be in the holding table"));
}

TEST(RegisterMap, LoadErrorsNameTheFile) {
  EXPECT_THAT(invalid_argument_message([] { (void)RegisterMap::load("/nonexistent/t.json"); }),
              HasSubstr("register map: /nonexistent/t.json: cannot open"));
}

TEST(TableProtocol, EnumValuesAreTheDesignValues) {
  EXPECT_EQ(static_cast<int>(TableCommand::start), 1);
  EXPECT_EQ(static_cast<int>(TableCommand::stop), 2);
  EXPECT_EQ(static_cast<int>(TableCommand::reset_fault), 3);
  EXPECT_EQ(static_cast<int>(TableCommand::estop), 4);
  EXPECT_EQ(static_cast<int>(TableState::idle), 0);
  EXPECT_EQ(static_cast<int>(TableState::running), 1);
  EXPECT_EQ(static_cast<int>(TableState::done), 2);
  EXPECT_EQ(static_cast<int>(TableState::fault), 3);
  EXPECT_EQ(static_cast<int>(TableState::estopped), 4);
  EXPECT_EQ(static_cast<int>(SweepModeCode::logarithmic), 0);
  EXPECT_EQ(static_cast<int>(SweepModeCode::linear), 1);
  EXPECT_EQ(static_cast<int>(AmplitudeUnitCode::deg), 0);
  EXPECT_EQ(static_cast<int>(AmplitudeUnitCode::dps), 1);
  EXPECT_EQ(static_cast<int>(TableFault::servo_fault), 7);
  EXPECT_EQ(static_cast<int>(TableFault::comm_loss), 8);
}

TEST(TableProtocol, KeepalivePointsAreBothOrNeither) {
  const Json command = {{"name", "command"}, {"table", "holding"}, {"address", 0}, {"type", "u16"}};
  const Json keepalive = {
      {"name", "keepalive"}, {"table", "holding"}, {"address", 3}, {"type", "u16"}};
  const Json timeout = {
      {"name", "comm_timeout_ms"}, {"table", "holding"}, {"address", 4}, {"type", "u16"}};
  auto map_of = [](std::vector<Json> points) {
    return RegisterMap::from_json(Json{{"name", "t"}, {"points", points}});
  };
  EXPECT_FALSE(has_keepalive_points(map_of({command})));
  EXPECT_TRUE(has_keepalive_points(map_of({command, keepalive, timeout})));
  EXPECT_THAT(invalid_argument_message([&] {
                has_keepalive_points(map_of({command, keepalive}));
              }),
              HasSubstr("register map 't': has 'keepalive' but not 'comm_timeout_ms'"));
  EXPECT_THAT(invalid_argument_message([&] {
                has_keepalive_points(map_of({command, timeout}));
              }),
              HasSubstr("has 'comm_timeout_ms' but not 'keepalive'"));
  Json input_timeout = timeout;
  input_timeout["table"] = "input";
  EXPECT_THAT(invalid_argument_message([&] {
                has_keepalive_points(map_of({command, keepalive, input_timeout}));
              }),
              HasSubstr("must be holding registers"));
}

TEST(TableProtocol, RegisterValuesConvertAndName) {
  EXPECT_EQ(table_state_from_register(3), TableState::fault);
  EXPECT_EQ(table_state_from_register(5), std::nullopt);
  EXPECT_EQ(table_fault_from_register(2), TableFault::rate_limit);
  EXPECT_EQ(table_fault_from_register(8), TableFault::comm_loss);
  EXPECT_EQ(table_fault_from_register(9), std::nullopt);
  EXPECT_STREQ(to_string(TableFault::comm_loss), "comm_loss");
  EXPECT_STREQ(to_string(TableState::estopped), "estopped");
  EXPECT_STREQ(to_string(TableFault::accel_limit), "accel_limit");
  EXPECT_STREQ(to_string(static_cast<TableFault>(99)), "unknown");
  EXPECT_STREQ(to_string(TableCommand::reset_fault), "reset_fault");
}

}  // namespace
}  // namespace sweepbench::drivers
