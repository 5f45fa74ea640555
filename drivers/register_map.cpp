#include "drivers/register_map.h"

#include <bit>
#include <cmath>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "drivers/config_json.h"

namespace sweepbench::drivers {
namespace {

using config_json::index_path;
using config_json::Json;
using config_json::key_path;
using config_json::Reader;

constexpr const char* kContext = "register map";

// Kept byte-for-byte equal to config/tables/generic.json (a test checks it).
constexpr const char* kGenericJson = R"json({
  "name": "generic",
  "description": "DESIGN.md generic vibration table map, served by benchsim at unit id 1. PDU (0-based) addresses; f32 in two registers, high word first.",
  "unit_id": 1,
  "word_order": "high_first",
  "points": [
    {"name": "command", "table": "holding", "address": 0, "type": "u16", "description": "1 start, 2 stop, 3 reset fault, 4 e-stop"},
    {"name": "sweep_mode", "table": "holding", "address": 1, "type": "u16", "description": "0 log, 1 linear"},
    {"name": "amplitude_unit", "table": "holding", "address": 2, "type": "u16", "description": "0 deg, 1 deg/s"},
    {"name": "keepalive", "table": "holding", "address": 3, "type": "u16", "description": "host keep-alive: write a changed value (a counter) at least every comm_timeout_ms while running"},
    {"name": "comm_timeout_ms", "table": "holding", "address": 4, "type": "u16", "unit": "ms", "description": "communication-loss watchdog, read at start: 0 off, else 50..60000; expiry while running -> ramped stop, fault comm_loss (8)"},
    {"name": "f_start_hz", "table": "holding", "address": 10, "type": "f32", "unit": "Hz"},
    {"name": "f_end_hz", "table": "holding", "address": 12, "type": "f32", "unit": "Hz"},
    {"name": "duration_s", "table": "holding", "address": 14, "type": "f32", "unit": "s"},
    {"name": "amplitude", "table": "holding", "address": 16, "type": "f32", "unit": "deg or deg/s (amplitude_unit)"},
    {"name": "preroll_s", "table": "holding", "address": 18, "type": "f32", "unit": "s"},
    {"name": "postroll_s", "table": "holding", "address": 20, "type": "f32", "unit": "s"},
    {"name": "state", "table": "input", "address": 0, "type": "u16", "description": "0 idle, 1 running, 2 done, 3 fault, 4 e-stopped"},
    {"name": "fault_code", "table": "input", "address": 1, "type": "u16", "description": "0 none; see drivers/register_map.h TableFault"},
    {"name": "heartbeat", "table": "input", "address": 2, "type": "u16", "description": "+1 every 100 ms, wraps"},
    {"name": "current_freq_hz", "table": "input", "address": 10, "type": "f32", "unit": "Hz"},
    {"name": "elapsed_s", "table": "input", "address": 12, "type": "f32", "unit": "s"},
    {"name": "angle_deg", "table": "input", "address": 14, "type": "f32", "unit": "deg"},
    {"name": "max_angle_deg", "table": "input", "address": 20, "type": "f32", "unit": "deg"},
    {"name": "max_rate_dps", "table": "input", "address": 22, "type": "f32", "unit": "deg/s"},
    {"name": "max_accel_dps2", "table": "input", "address": 24, "type": "f32", "unit": "deg/s^2"},
    {"name": "f_max_hz", "table": "input", "address": 26, "type": "f32", "unit": "Hz"}
  ]
}
)json";

RegisterTable parse_table(const Reader& reader, const Json& value, const std::string& path) {
  const std::string& text = reader.string(value, path);
  if (text == "holding") return RegisterTable::holding;
  if (text == "input") return RegisterTable::input;
  reader.fail(path, "unknown table '" + text + "' (expected holding or input)");
}

constexpr config_json::Choice<RegisterType> kTypes[] = {{"u16", RegisterType::u16},
                                                        {"i16", RegisterType::i16},
                                                        {"u32", RegisterType::u32},
                                                        {"f32", RegisterType::f32}};
constexpr config_json::Choice<WordOrder> kWordOrders[] = {{"high_first", WordOrder::high_first},
                                                          {"low_first", WordOrder::low_first}};

RegisterType parse_type(const Reader& reader, const Json& value, const std::string& path) {
  return config_json::choice(reader, value, path, "type", kTypes);
}

WordOrder parse_word_order(const Reader& reader, const Json& value, const std::string& path) {
  return config_json::choice(reader, value, path, "word order", kWordOrders);
}

const char* table_name(RegisterTable table) {
  return table == RegisterTable::holding ? "holding" : "input";
}

const char* type_name(RegisterType type) {
  switch (type) {
    case RegisterType::u16:
      return "u16";
    case RegisterType::i16:
      return "i16";
    case RegisterType::u32:
      return "u32";
    case RegisterType::f32:
      return "f32";
  }
  return "?";
}

std::string range_text(std::uint32_t first, std::size_t words) {
  return std::to_string(first) + ".." + std::to_string(first + words - 1);
}

}  // namespace

const char* to_string(TableState state) noexcept {
  switch (state) {
    case TableState::idle:
      return "idle";
    case TableState::running:
      return "running";
    case TableState::done:
      return "done";
    case TableState::fault:
      return "fault";
    case TableState::estopped:
      return "estopped";
  }
  return "unknown";
}

const char* to_string(TableFault fault) noexcept {
  switch (fault) {
    case TableFault::none:
      return "none";
    case TableFault::amplitude_limit:
      return "amplitude_limit";
    case TableFault::rate_limit:
      return "rate_limit";
    case TableFault::accel_limit:
      return "accel_limit";
    case TableFault::frequency_limit:
      return "frequency_limit";
    case TableFault::bad_parameters:
      return "bad_parameters";
    case TableFault::estop:
      return "estop";
    case TableFault::servo_fault:
      return "servo_fault";
    case TableFault::comm_loss:
      return "comm_loss";
  }
  return "unknown";
}

const char* to_string(TableCommand command) noexcept {
  switch (command) {
    case TableCommand::none:
      return "none";
    case TableCommand::start:
      return "start";
    case TableCommand::stop:
      return "stop";
    case TableCommand::reset_fault:
      return "reset_fault";
    case TableCommand::estop:
      return "estop";
  }
  return "unknown";
}

std::optional<TableState> table_state_from_register(std::uint16_t value) noexcept {
  if (value > static_cast<std::uint16_t>(TableState::estopped)) return std::nullopt;
  return static_cast<TableState>(value);
}

std::optional<TableFault> table_fault_from_register(std::uint16_t value) noexcept {
  if (value > static_cast<std::uint16_t>(TableFault::comm_loss)) return std::nullopt;
  return static_cast<TableFault>(value);
}

RegisterMap RegisterMap::from_json(const nlohmann::json& json) {
  const Reader reader(kContext);
  reader.expect_object(json, "", {"name", "unit_id", "word_order", "points"});
  RegisterMap map;
  if (const Json* name = Reader::optional(json, "name")) {
    map.name_ = reader.string(*name, "name");
  }
  if (const Json* unit = Reader::optional(json, "unit_id")) {
    map.unit_id_ = static_cast<int>(reader.unsigned_integer(*unit, "unit_id", 247));
    if (map.unit_id_ == 0) reader.fail("unit_id", "must be 1..247 (0 is broadcast)");
  }
  std::optional<WordOrder> default_order;
  if (const Json* order = Reader::optional(json, "word_order")) {
    default_order = parse_word_order(reader, *order, "word_order");
  }
  const Json& points = reader.expect_array(reader.required(json, "", "points"), "points");
  if (points.empty()) reader.fail("points", "must not be empty");

  // Owner (point index) of every register, per table, for the overlap check.
  std::map<std::uint32_t, std::size_t> owners[2];
  for (std::size_t i = 0; i < points.size(); ++i) {
    const std::string path = index_path("points", i);
    const Json& j = points[i];
    reader.expect_object(j, path,
                         {"name", "table", "address", "type", "word_order", "scale", "unit"});
    RegisterPoint point;
    point.name = reader.string(reader.required(j, path, "name"), key_path(path, "name"));
    if (point.name.empty()) reader.fail(key_path(path, "name"), "must not be empty");
    // From here on, messages name the point as well as the path.
    const Reader at(std::string(kContext) + ": point '" + point.name + "'");
    if (map.by_name_.count(point.name) != 0) {
      at.fail(key_path(path, "name"),
              "duplicate name (also points[" + std::to_string(map.by_name_[point.name]) + "])");
    }
    point.table = parse_table(at, at.required(j, path, "table"), key_path(path, "table"));
    point.address = static_cast<std::uint16_t>(
        at.unsigned_integer(at.required(j, path, "address"), key_path(path, "address"), 0xFFFF));
    point.type = parse_type(at, at.required(j, path, "type"), key_path(path, "type"));
    const Json* order = Reader::optional(j, "word_order");
    if (point.words() == 2) {
      if (order != nullptr) {
        point.word_order = parse_word_order(at, *order, key_path(path, "word_order"));
      } else if (default_order) {
        point.word_order = *default_order;
      } else {
        at.fail(key_path(path, "word_order"), std::string("missing (required for ") +
                                                  type_name(point.type) +
                                                  "; or set a map-wide word_order)");
      }
    } else if (order != nullptr) {
      at.fail(key_path(path, "word_order"),
              std::string("only 32-bit points have a word order, not ") + type_name(point.type));
    }
    if (const Json* scale = Reader::optional(j, "scale")) {
      point.scale = at.number(*scale, key_path(path, "scale"));
      if (point.scale == 0.0) at.fail(key_path(path, "scale"), "must not be 0");
    }
    if (const Json* unit = Reader::optional(j, "unit")) {
      point.unit = at.string(*unit, key_path(path, "unit"));
    }
    const std::uint32_t first = point.address;
    if (first + point.words() > 0x10000) {
      at.fail(key_path(path, "address"), std::string(type_name(point.type)) + " at " +
                                             std::to_string(first) + " runs past register 65535");
    }
    auto& table_owners = owners[static_cast<int>(point.table)];
    for (std::uint32_t r = first; r < first + point.words(); ++r) {
      auto [it, inserted] = table_owners.emplace(r, i);
      if (!inserted) {
        const RegisterPoint& other = map.points_[it->second];
        at.fail(key_path(path, "address"), std::string(table_name(point.table)) + " registers " +
                                               range_text(first, point.words()) +
                                               " overlap point '" + other.name + "' (" +
                                               range_text(other.address, other.words()) + ")");
      }
    }
    map.by_name_.emplace(point.name, map.points_.size());
    map.points_.push_back(std::move(point));
  }
  return map;
}

RegisterMap RegisterMap::load(const std::string& file_path) {
  return config_json::load_as<RegisterMap>(kContext, file_path);
}

RegisterMap RegisterMap::generic() {
  static const RegisterMap map = from_json(Json::parse(kGenericJson));
  return map;
}

const RegisterPoint* RegisterMap::find(std::string_view point_name) const noexcept {
  auto it = by_name_.find(point_name);
  return it == by_name_.end() ? nullptr : &points_[it->second];
}

const RegisterPoint& RegisterMap::at(std::string_view point_name) const {
  const RegisterPoint* point = find(point_name);
  if (point == nullptr) {
    throw std::out_of_range("register map '" + name_ + "': no point '" + std::string(point_name) +
                            "'");
  }
  return *point;
}

void require_vibration_table_points(const RegisterMap& map) {
  namespace tp = table_points;
  struct Required {
    std::string_view name;
    RegisterTable table;
  };
  static constexpr Required kRequired[] = {
      {tp::command, RegisterTable::holding},        {tp::sweep_mode, RegisterTable::holding},
      {tp::amplitude_unit, RegisterTable::holding}, {tp::f_start_hz, RegisterTable::holding},
      {tp::f_end_hz, RegisterTable::holding},       {tp::duration_s, RegisterTable::holding},
      {tp::amplitude, RegisterTable::holding},      {tp::preroll_s, RegisterTable::holding},
      {tp::postroll_s, RegisterTable::holding},     {tp::state, RegisterTable::input},
      {tp::fault_code, RegisterTable::input},       {tp::heartbeat, RegisterTable::input},
      {tp::current_freq_hz, RegisterTable::input},  {tp::elapsed_s, RegisterTable::input},
      {tp::angle_deg, RegisterTable::input},        {tp::max_angle_deg, RegisterTable::input},
      {tp::max_rate_dps, RegisterTable::input},     {tp::max_accel_dps2, RegisterTable::input},
      {tp::f_max_hz, RegisterTable::input},
  };
  for (const Required& r : kRequired) {
    const RegisterPoint* point = map.find(r.name);
    if (point == nullptr) {
      throw std::invalid_argument("register map '" + map.name() + "': missing point '" +
                                  std::string(r.name) + "' (" + table_name(r.table) + ")");
    }
    if (point->table != r.table) {
      throw std::invalid_argument("register map '" + map.name() + "': point '" +
                                  std::string(r.name) + "' must be in the " + table_name(r.table) +
                                  " table");
    }
  }
}

bool has_keepalive_points(const RegisterMap& map) {
  namespace tp = table_points;
  const RegisterPoint* keepalive = map.find(tp::keepalive);
  const RegisterPoint* timeout = map.find(tp::comm_timeout_ms);
  if (keepalive == nullptr && timeout == nullptr) return false;
  if (keepalive == nullptr || timeout == nullptr) {
    // Half a watchdog is a mistake in the map, not a table without one.
    const std::string_view has = keepalive ? tp::keepalive : tp::comm_timeout_ms;
    const std::string_view lacks = keepalive ? tp::comm_timeout_ms : tp::keepalive;
    throw std::invalid_argument("register map '" + map.name() + "': has '" + std::string(has) +
                                "' but not '" + std::string(lacks) +
                                "' (the host keep-alive needs both, or neither)");
  }
  if (keepalive->table != RegisterTable::holding || timeout->table != RegisterTable::holding)
    throw std::invalid_argument("register map '" + map.name() + "': points '" +
                                std::string(tp::keepalive) + "' and '" +
                                std::string(tp::comm_timeout_ms) + "' must be holding registers");
  return true;
}

void encode_into(const RegisterPoint& point, double value, std::uint16_t* registers) {
  auto out_of_range = [&](const std::string& why) {
    return std::out_of_range("register point '" + point.name + "': value " + std::to_string(value) +
                             " " + why);
  };
  std::uint32_t bits = 0;
  if (point.type == RegisterType::f32) {
    const double raw = value / point.scale;
    if (std::isfinite(raw) && std::fabs(raw) > 3.4028234663852886e38) {
      throw out_of_range("does not fit f32");
    }
    bits = std::bit_cast<std::uint32_t>(static_cast<float>(raw));
  } else {
    const double raw = std::nearbyint(value / point.scale);
    if (!std::isfinite(raw)) throw out_of_range("is not finite");
    double lo = 0.0;
    double hi = 0.0;
    switch (point.type) {
      case RegisterType::u16:
        hi = 65535.0;
        break;
      case RegisterType::i16:
        lo = -32768.0;
        hi = 32767.0;
        break;
      case RegisterType::u32:
        hi = 4294967295.0;
        break;
      case RegisterType::f32:
        break;
    }
    if (raw < lo || raw > hi) {
      throw out_of_range(std::string("out of range for ") + type_name(point.type) + " (scale " +
                         std::to_string(point.scale) + ")");
    }
    bits = static_cast<std::uint32_t>(static_cast<std::int64_t>(raw));
  }
  if (point.words() == 1) {
    registers[0] = static_cast<std::uint16_t>(bits & 0xFFFFu);
    return;
  }
  const auto high = static_cast<std::uint16_t>(bits >> 16);
  const auto low = static_cast<std::uint16_t>(bits & 0xFFFFu);
  registers[0] = point.word_order == WordOrder::high_first ? high : low;
  registers[1] = point.word_order == WordOrder::high_first ? low : high;
}

std::vector<std::uint16_t> encode(const RegisterPoint& point, double value) {
  std::vector<std::uint16_t> registers(point.words());
  encode_into(point, value, registers.data());
  return registers;
}

double decode(const RegisterPoint& point, const std::uint16_t* registers) noexcept {
  switch (point.type) {
    case RegisterType::u16:
      return static_cast<double>(registers[0]) * point.scale;
    case RegisterType::i16:
      return static_cast<double>(static_cast<std::int16_t>(registers[0])) * point.scale;
    case RegisterType::u32:
    case RegisterType::f32: {
      const std::uint32_t high =
          point.word_order == WordOrder::high_first ? registers[0] : registers[1];
      const std::uint32_t low =
          point.word_order == WordOrder::high_first ? registers[1] : registers[0];
      const std::uint32_t bits = (high << 16) | low;
      if (point.type == RegisterType::u32) return static_cast<double>(bits) * point.scale;
      return static_cast<double>(std::bit_cast<float>(bits)) * point.scale;
    }
  }
  return 0.0;
}

}  // namespace sweepbench::drivers
