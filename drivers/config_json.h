// Strict reading of JSON configs: the drivers' layout files (IMU frames, CAN signals, register
// maps), the daemon's bench and test configs, and benchsim's scenarios (sim/scenario.cpp).
//
// Why a helper: every loader must reject the same mistakes the same way (missing keys, unknown
// keys, wrong types, out-of-range numbers) and every message must name the offending path, e.g.
//   "imu frame: fields[2].type: unknown type 'i24'"
//   "scenario: imu.noise.white_dps: must be a number >= 0 (got -1)"
// All failures throw std::invalid_argument with "<context>: <path>: <message>". Unknown keys
// are errors because a misspelt optional key ("byte_ordr") would otherwise silently default.
//
// Two ways to read an object, with the same checks and messages: by hand (expect_object with
// the allowed keys, then required/optional per key), or by a table of its keys (read_object
// with Field entries, below), where the table is the list of allowed keys.
#pragma once

#include <cstdint>
#include <functional>
#include <initializer_list>
#include <limits>
#include <nlohmann/json.hpp>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "drivers/wire_bytes.h"

namespace sweepbench::drivers::config_json {

using Json = nlohmann::json;

// "fields" + 2 -> "fields[2]"; "fields[2]" + "type" -> "fields[2].type"; "" + "sync" -> "sync".
// text with every byte that is not printable ASCII written as \xNN and '\' as "\\": safe to
// put into a log line, an error message or a JSON reply whatever bytes it came from.
std::string escape_bytes(std::string_view text);
std::string index_path(const std::string& path, std::size_t index);
std::string key_path(const std::string& path, std::string_view key);

// An allowed interval of a number; describe() says it the way error messages do:
// "a number > 0", "a number in [0, 1)", "a number other than 0".
struct NumberRange {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  bool min_open = false;  // true: min itself is excluded
  bool max_open = false;
  bool nonzero = false;

  static NumberRange any() { return {}; }
  static NumberRange positive() { return {0.0, std::numeric_limits<double>::infinity(), true}; }
  static NumberRange non_negative() { return {0.0}; }
  static NumberRange non_zero() {
    NumberRange r;
    r.nonzero = true;
    return r;
  }
  bool contains(double v) const;  // false for NaN and infinities
  std::string describe() const;
};

class Reader;

// How the value of one key is read: check it with `reader` (whose errors name `path`, the key's
// full JSON path) and store it.
using FieldRead =
    std::function<void(const Reader& reader, const Json& value, const std::string& path)>;

// One entry of an object's table (Reader::read_object).
struct Field {
  std::string key;
  FieldRead read;
  bool required = false;
};

class Reader {
 public:
  explicit Reader(std::string context) : context_(std::move(context)) {}

  [[noreturn]] void fail(const std::string& path, const std::string& message) const;

  // Requires `value` to be an object whose keys are all in `allowed` ("description" and
  // "comment" are always allowed, for humans).
  void expect_object(const Json& value, const std::string& path,
                     std::initializer_list<std::string_view> allowed) const;
  const Json& expect_array(const Json& value, const std::string& path) const;
  // An object with any keys: a section kept as it is for a later stage to read.
  const Json& expect_any_object(const Json& value, const std::string& path) const;

  // Reads the object `value` by its table: rejects keys not in `fields` (as expect_object
  // does) and missing required keys, then calls the reader of every key present, in table
  // order (so a later key may depend on an earlier one).
  void read_object(const Json& value, const std::string& path,
                   const std::vector<Field>& fields) const;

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
  // A JSON integer (not a string, not 2.0) in [0, max_value], judged on the exact value.
  std::uint64_t uint64(const Json& value, const std::string& path,
                       std::uint64_t max_value = std::numeric_limits<std::uint64_t>::max()) const;
  // Any finite JSON number.
  double number(const Json& value, const std::string& path) const;
  // A finite JSON number inside `range` ("must be a number > 0 (got -1)").
  double number(const Json& value, const std::string& path, const NumberRange& range) const;
  const std::string& string(const Json& value, const std::string& path) const;
  const std::string& non_empty_string(const Json& value, const std::string& path) const;
  bool boolean(const Json& value, const std::string& path) const;
  // "little" | "big".
  ByteOrder byte_order(const Json& value, const std::string& path) const;
  // An angular-rate LSB of `object` (a field or signal): required non-zero "scale" in units
  // per LSB and optional "unit" "deg/s" (default) or "rad/s"; returns deg/s per LSB.
  double rate_scale_dps_per_lsb(const Json& object, const std::string& path) const;

  const std::string& context() const { return context_; }

 private:
  void check_keys(const Json& value, const std::string& path,
                  std::span<const std::string_view> allowed) const;

  std::string context_;
};

// Table entries: a key and where its value goes (checked by the Reader functions above).
Field number_field(std::string key, double& out, NumberRange range = NumberRange::any());
Field integer_field(std::string key, int& out, int min_value, int max_value);
Field uint64_field(std::string key, std::uint64_t& out);
Field string_field(std::string key, std::string& out, bool non_empty = false);
Field boolean_field(std::string key, bool& out);
// An object read by `read` (which gets it checked to be an object).
Field object_field(std::string key, FieldRead read);
// Any object, kept as is for a later stage to read.
Field any_object_field(std::string key, Json& out);
inline Field required(Field f) {
  f.required = true;
  return f;
}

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

// A table entry naming one of `choices`; `choices` must outlive the table (a constexpr array).
template <typename E, std::size_t N>
Field choice_field(std::string key, E& out, const char* what, const Choice<E> (&choices)[N]) {
  return {std::move(key), [&out, what, &choices](const Reader& r, const Json& v,
                                                 const std::string& p) {
            out = choice(r, v, p, what, choices);
          }};
}

template <typename E, std::size_t N>
const char* choice_name(E value, const Choice<E> (&choices)[N]) {
  for (const auto& c : choices)
    if (c.value == value) return c.name.data();
  return "?";
}

}  // namespace sweepbench::drivers::config_json
