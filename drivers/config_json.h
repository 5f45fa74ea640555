// Strict reading of the drivers' JSON layout files (IMU frames, CAN signals, register maps).
//
// Why a helper: every loader must reject the same mistakes the same way (missing keys, unknown
// keys, wrong types, out-of-range numbers) and every message must name the offending path, e.g.
//   "imu frame: fields[2].type: unknown type 'i24'"
// All failures throw std::invalid_argument with "<context>: <path>: <message>". Unknown keys
// are errors because a misspelt optional key ("byte_ordr") would otherwise silently default.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "drivers/wire_bytes.h"

namespace sweepbench::drivers::config_json {

using Json = nlohmann::json;

// "fields" + 2 -> "fields[2]"; "fields[2]" + "type" -> "fields[2].type"; "" + "sync" -> "sync".
std::string index_path(const std::string& path, std::size_t index);
std::string key_path(const std::string& path, std::string_view key);

class Reader {
 public:
  explicit Reader(std::string context) : context_(std::move(context)) {}

  [[noreturn]] void fail(const std::string& path, const std::string& message) const;

  // Requires `value` to be an object whose keys are all in `allowed` ("description" and
  // "comment" are always allowed, for humans).
  void expect_object(const Json& value, const std::string& path,
                     std::initializer_list<std::string_view> allowed) const;
  const Json& expect_array(const Json& value, const std::string& path) const;

  // Member access on an object already checked by expect_object.
  const Json& required(const Json& object, const std::string& path, const char* key) const;
  static const Json* optional(const Json& object, const char* key);

  // Non-negative integer <= max_value; accepts a JSON integer or a string "0x1A" / "26"
  // (hex is how CAN ids and sync bytes are written in datasheets).
  std::uint64_t unsigned_integer(const Json& value, const std::string& path,
                                 std::uint64_t max_value) const;
  // A JSON integer (not a string, not 2.0) in [min_value, max_value], judged on the exact
  // int64/uint64 value before any conversion, so 4294967295 is not taken for -1.
  std::int64_t integer(const Json& value, const std::string& path, std::int64_t min_value,
                       std::int64_t max_value) const;
  // Any finite JSON number.
  double number(const Json& value, const std::string& path) const;
  const std::string& string(const Json& value, const std::string& path) const;
  bool boolean(const Json& value, const std::string& path) const;
  // "little" | "big".
  ByteOrder byte_order(const Json& value, const std::string& path) const;
  // An angular-rate LSB of `object` (a field or signal): required non-zero "scale" in units
  // per LSB and optional "unit" "deg/s" (default) or "rad/s"; returns deg/s per LSB.
  double rate_scale_dps_per_lsb(const Json& object, const std::string& path) const;

  const std::string& context() const { return context_; }

 private:
  std::string context_;
};

// Reads and parses a JSON file. Throws std::invalid_argument "<context>: <file>: ..." when it
// cannot be opened or is not valid JSON (a number beyond the double range, 1e309, included).
Json load_file(const std::string& context, const std::string& file_path);

// A file read with T::from_json, errors prefixed with the file's path.
template <typename T>
T load_as(const std::string& context, const std::string& file_path) {
  const Json json = load_file(context, file_path);
  try {
    return T::from_json(json);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(file_path + ": " + e.what());
  }
}

// A JSON string that names one of a fixed set of values ("u16" -> RegisterType::u16), with one
// table serving both directions. An unknown name fails listing the choices:
//   "<path>: unknown type 'i24' (expected u8, u16, i16, u32, i32 or f32)".
template <typename E>
struct Choice {
  std::string_view name;
  E value;
};

template <typename E, std::size_t N>
E choice(const Reader& reader, const Json& value, const std::string& path, const char* what,
         const Choice<E> (&choices)[N]) {
  const std::string& text = reader.string(value, path);
  std::string expected;
  for (std::size_t i = 0; i < N; ++i) {
    if (text == choices[i].name) return choices[i].value;
    expected += (i == 0 ? "" : i + 1 == N ? " or " : ", ") + std::string(choices[i].name);
  }
  reader.fail(path, std::string("unknown ") + what + " '" + text + "' (expected " + expected + ")");
}

template <typename E, std::size_t N>
const char* choice_name(E value, const Choice<E> (&choices)[N]) {
  for (const auto& c : choices)
    if (c.value == value) return c.name.data();
  return "?";
}

}  // namespace sweepbench::drivers::config_json
