// Table-driven reading of JSON objects with strict validation, for scenario files.
//
// A section is read by listing its keys: each key names a reader that checks the value's type
// and range and stores it. read_object() rejects keys not in the list (naming them and the
// known ones) and missing required keys, so every section is as strict as the next one and a
// new section (benchsim's transports, faults, gpio) is one more table. Every error is a
// ScenarioError whose message names the JSON path:
//   "scenario: imu.average: must be an integer >= 1"
//   "scenario: imu.noise.whit_dps: unknown key (known: white_dps, ...)"
//   "scenario: sweep.f_start_hz: required"
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace sweepbench::sim {

class ScenarioError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// "imu" + "noise" -> "imu.noise"; "" + "seed" -> "seed".
std::string child_path(const std::string& parent, std::string_view key);
// "sweep.segments" + 2 -> "sweep.segments[2]".
std::string index_path(const std::string& parent, std::size_t index);
// Throws ScenarioError("scenario: <path>: <what>") ("scenario: <what>" for the top level).
[[noreturn]] void fail_at(const std::string& path, const std::string& what);

// An allowed interval of a number; describe() says it the way error messages do.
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
  bool contains(double v) const;
  std::string describe() const;  // e.g. "a number > 0", "a number in [0, 1)"
};

using FieldReader = std::function<void(const nlohmann::json& value, const std::string& path)>;

struct JsonField {
  std::string key;
  FieldReader read;
  bool required = false;
};

// Checks that `value` is an object, rejects unknown and missing required keys, then calls the
// reader of every key present, in table order.
void read_object(const nlohmann::json& value, const std::string& path,
                 const std::vector<JsonField>& fields);

// Value readers (throw ScenarioError naming `path`).
double read_number(const nlohmann::json& v, const std::string& path,
                   NumberRange range = NumberRange::any());
int read_integer(const nlohmann::json& v, const std::string& path, int min, int max);
std::uint64_t read_uint64(const nlohmann::json& v, const std::string& path);
std::string read_string(const nlohmann::json& v, const std::string& path, bool non_empty = false);
template <class T>
T read_choice(const nlohmann::json& v, const std::string& path,
              const std::vector<std::pair<std::string, T>>& options) {
  std::string known;
  for (const auto& o : options) known += (known.empty() ? "\"" : ", \"") + o.first + "\"";
  if (v.is_string()) {
    for (const auto& o : options)
      if (v.get_ref<const std::string&>() == o.first) return o.second;
  }
  fail_at(path, "must be one of " + known);
}

// Field factories: a key and where its value goes.
JsonField number_field(std::string key, double& out, NumberRange range = NumberRange::any());
JsonField integer_field(std::string key, int& out, int min, int max);
JsonField uint64_field(std::string key, std::uint64_t& out);
JsonField string_field(std::string key, std::string& out, bool non_empty = false);
template <class T>
JsonField choice_field(std::string key, T& out, std::vector<std::pair<std::string, T>> options) {
  return {std::move(key),
          [&out, options = std::move(options)](const nlohmann::json& v, const std::string& p) {
            out = read_choice(v, p, options);
          }};
}
JsonField object_field(std::string key, FieldReader read);
// Any JSON object, kept as is for a later stage to read (benchsim's sections).
JsonField opaque_object_field(std::string key, nlohmann::json& out);
inline JsonField required(JsonField f) {
  f.required = true;
  return f;
}

}  // namespace sweepbench::sim
