#include "drivers/config_json.h"

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace sweepbench::drivers::config_json {

std::string escape_bytes(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (const char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if (c == '\\') {
      out += "\\\\";
    } else if (c >= 0x20 && c < 0x7F) {
      out += ch;
    } else {
      char hex[5];
      std::snprintf(hex, sizeof hex, "\\x%02X", static_cast<unsigned>(c));
      out += hex;
    }
  }
  return out;
}

std::string index_path(const std::string& path, std::size_t index) {
  return path + "[" + std::to_string(index) + "]";
}

std::string key_path(const std::string& path, std::string_view key) {
  if (path.empty()) return std::string(key);
  return path + "." + std::string(key);
}

void Reader::fail(const std::string& path, const std::string& message) const {
  if (path.empty()) throw std::invalid_argument(context_ + ": " + message);
  throw std::invalid_argument(context_ + ": " + path + ": " + message);
}

namespace {

std::string type_name(const Json& value) {
  return value.type_name();
}

std::string format_number(double v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

// "in [2, 31]", ">= 1", "<= -1": an end at the type's limit is left open.
template <typename T>
std::string integer_range(T min_value, T max_value) {
  using Limits = std::numeric_limits<T>;
  const bool open_min = Limits::is_signed && min_value == Limits::min();
  const bool open_max = max_value == Limits::max();
  if (open_max && !open_min) return ">= " + std::to_string(min_value);
  if (open_min && !open_max) return "<= " + std::to_string(max_value);
  return "in [" + std::to_string(min_value) + ", " + std::to_string(max_value) + "]";
}

// What a wrong-typed number was: "2.5" for a number, "string" for anything else.
std::string got(const Json& value) {
  return value.is_number() ? value.dump() : type_name(value);
}

}  // namespace

bool NumberRange::contains(double v) const {
  if (!std::isfinite(v)) return false;
  if (nonzero && v == 0.0) return false;
  if (min_open ? !(v > min) : !(v >= min)) return false;
  if (max_open ? !(v < max) : !(v <= max)) return false;
  return true;
}

std::string NumberRange::describe() const {
  const bool has_min = std::isfinite(min);
  const bool has_max = std::isfinite(max);
  std::string s = "a number";
  if (has_min && has_max) {
    s += std::string(" in ") + (min_open ? "(" : "[") + format_number(min) + ", " +
         format_number(max) + (max_open ? ")" : "]");
  } else if (has_min) {
    s += (min_open ? " > " : " >= ") + format_number(min);
  } else if (has_max) {
    s += (max_open ? " < " : " <= ") + format_number(max);
  }
  if (nonzero) s += has_min || has_max ? ", non-zero" : " other than 0";
  return s;
}

void Reader::expect_object(const Json& value, const std::string& path,
                           std::initializer_list<std::string_view> allowed) const {
  check_keys(value, path, std::span<const std::string_view>(allowed.begin(), allowed.size()));
}

void Reader::check_keys(const Json& value, const std::string& path,
                        std::span<const std::string_view> allowed) const {
  expect_any_object(value, path);
  for (const auto& item : value.items()) {
    const std::string& key = item.key();
    if (key == "description" || key == "comment") continue;
    bool known = false;
    for (std::string_view a : allowed) known = known || (a == key);
    if (!known) {
      std::string list;
      for (std::string_view a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
      fail(key_path(path, key), "unknown key (expected one of: " + list + ")");
    }
  }
}

const Json& Reader::expect_array(const Json& value, const std::string& path) const {
  if (!value.is_array()) fail(path, "expected an array, got " + type_name(value));
  return value;
}

const Json& Reader::expect_any_object(const Json& value, const std::string& path) const {
  if (!value.is_object()) fail(path, "expected an object, got " + type_name(value));
  return value;
}

void Reader::read_object(const Json& value, const std::string& path,
                         const std::vector<Field>& fields) const {
  std::vector<std::string_view> keys;
  keys.reserve(fields.size());
  for (const Field& f : fields) keys.push_back(f.key);
  check_keys(value, path, keys);
  for (const Field& f : fields) {
    const auto it = value.find(f.key);
    if (it == value.end()) {
      if (f.required) fail(key_path(path, f.key), "missing");
      continue;
    }
    f.read(*this, *it, key_path(path, f.key));
  }
}

const Json& Reader::required(const Json& object, const std::string& path, const char* key) const {
  auto it = object.find(key);
  if (it == object.end()) fail(key_path(path, key), "missing");
  return *it;
}

const Json* Reader::optional(const Json& object, const char* key) {
  auto it = object.find(key);
  return it == object.end() ? nullptr : &*it;
}

std::uint64_t Reader::unsigned_integer(const Json& value, const std::string& path,
                                       std::uint64_t max_value) const {
  std::uint64_t result = 0;
  if (value.is_number_unsigned()) {
    result = value.get<std::uint64_t>();
  } else if (value.is_number_integer()) {  // a signed JSON integer (e.g. built in C++)
    const auto signed_value = value.get<std::int64_t>();
    if (signed_value < 0) fail(path, "must not be negative, got " + value.dump());
    result = static_cast<std::uint64_t>(signed_value);
  } else if (value.is_string()) {
    const std::string& text = value.get_ref<const std::string&>();
    std::string_view digits = text;
    int base = 10;
    if (digits.size() > 2 && digits[0] == '0' && (digits[1] == 'x' || digits[1] == 'X')) {
      digits.remove_prefix(2);
      base = 16;
    }
    const char* end = digits.data() + digits.size();
    auto [ptr, ec] = std::from_chars(digits.data(), end, result, base);
    if (digits.empty() || ec != std::errc() || ptr != end) {
      fail(path, "expected an unsigned integer (decimal or 0x hex), got '" + text + "'");
    }
  } else {
    fail(path, "expected an unsigned integer, got " + type_name(value));
  }
  if (result > max_value) {
    fail(path, "value " + std::to_string(result) + " exceeds maximum " + std::to_string(max_value));
  }
  return result;
}

std::int64_t Reader::integer(const Json& value, const std::string& path, std::int64_t min_value,
                             std::int64_t max_value) const {
  const std::string range = integer_range(min_value, max_value);
  if (!value.is_number_integer()) fail(path, "expected an integer " + range + ", got " + got(value));
  bool inside = false;
  std::int64_t result = 0;
  if (value.is_number_unsigned()) {
    const auto u = value.get<std::uint64_t>();
    inside = max_value >= 0 && u <= static_cast<std::uint64_t>(max_value) &&
             (min_value <= 0 || u >= static_cast<std::uint64_t>(min_value));
    result = static_cast<std::int64_t>(inside ? u : 0);
  } else {
    result = value.get<std::int64_t>();
    inside = result >= min_value && result <= max_value;
  }
  if (!inside) fail(path, "must be an integer " + range + " (got " + value.dump() + ")");
  return result;
}

std::uint64_t Reader::uint64(const Json& value, const std::string& path,
                             std::uint64_t max_value) const {
  const std::string range = integer_range(std::uint64_t{0}, max_value);
  if (!value.is_number_integer()) fail(path, "expected an integer " + range + ", got " + got(value));
  bool negative = false;
  std::uint64_t result = 0;
  if (value.is_number_unsigned()) {
    result = value.get<std::uint64_t>();
  } else {
    const auto signed_value = value.get<std::int64_t>();
    negative = signed_value < 0;
    result = negative ? 0 : static_cast<std::uint64_t>(signed_value);
  }
  if (negative || result > max_value)
    fail(path, "must be an integer " + range + " (got " + value.dump() + ")");
  return result;
}

double Reader::number(const Json& value, const std::string& path) const {
  if (!value.is_number()) fail(path, "expected a number, got " + type_name(value));
  const double result = value.get<double>();
  if (!std::isfinite(result)) fail(path, "must be finite");
  return result;
}

double Reader::number(const Json& value, const std::string& path,
                      const NumberRange& range) const {
  if (!value.is_number()) fail(path, "expected " + range.describe() + ", got " + type_name(value));
  const double result = value.get<double>();
  if (!range.contains(result))
    fail(path, "must be " + range.describe() + " (got " + value.dump() + ")");
  return result;
}

const std::string& Reader::string(const Json& value, const std::string& path) const {
  if (!value.is_string()) fail(path, "expected a string, got " + type_name(value));
  return value.get_ref<const std::string&>();
}

const std::string& Reader::non_empty_string(const Json& value, const std::string& path) const {
  if (!value.is_string()) fail(path, "expected a non-empty string, got " + type_name(value));
  const std::string& text = value.get_ref<const std::string&>();
  if (text.empty()) fail(path, "must be a non-empty string (got \"\")");
  return text;
}

bool Reader::boolean(const Json& value, const std::string& path) const {
  if (!value.is_boolean()) fail(path, "expected true or false, got " + type_name(value));
  return value.get<bool>();
}

ByteOrder Reader::byte_order(const Json& value, const std::string& path) const {
  const std::string& text = string(value, path);
  if (text == "little") return ByteOrder::little;
  if (text == "big") return ByteOrder::big;
  fail(path, "unknown byte order '" + text + "' (expected little or big)");
}

double Reader::rate_scale_dps_per_lsb(const Json& object, const std::string& path) const {
  constexpr double kDegPerRad = 57.295779513082320876798;
  const Json* scale = optional(object, "scale");
  if (scale == nullptr) fail(key_path(path, "scale"), "missing (rate units per LSB)");
  const double value = number(*scale, key_path(path, "scale"));
  if (value == 0.0) fail(key_path(path, "scale"), "must not be 0");
  if (const Json* unit = optional(object, "unit")) {
    const std::string& text = string(*unit, key_path(path, "unit"));
    if (text == "rad/s") return value * kDegPerRad;
    if (text != "deg/s") {
      fail(key_path(path, "unit"), "unknown rate unit '" + text + "' (expected deg/s or rad/s)");
    }
  }
  return value;
}

Field number_field(std::string key, double& out, NumberRange range) {
  return {std::move(key), [&out, range](const Reader& r, const Json& v, const std::string& p) {
            out = r.number(v, p, range);
          }};
}

Field integer_field(std::string key, int& out, int min_value, int max_value) {
  return {std::move(key),
          [&out, min_value, max_value](const Reader& r, const Json& v, const std::string& p) {
            out = static_cast<int>(r.integer(v, p, min_value, max_value));
          }};
}

Field uint64_field(std::string key, std::uint64_t& out) {
  return {std::move(key),
          [&out](const Reader& r, const Json& v, const std::string& p) { out = r.uint64(v, p); }};
}

Field string_field(std::string key, std::string& out, bool non_empty) {
  return {std::move(key), [&out, non_empty](const Reader& r, const Json& v, const std::string& p) {
            out = non_empty ? r.non_empty_string(v, p) : r.string(v, p);
          }};
}

Field boolean_field(std::string key, bool& out) {
  return {std::move(key),
          [&out](const Reader& r, const Json& v, const std::string& p) { out = r.boolean(v, p); }};
}

Field object_field(std::string key, FieldRead read) {
  return {std::move(key),
          [read = std::move(read)](const Reader& r, const Json& v, const std::string& p) {
            read(r, r.expect_any_object(v, p), p);
          }};
}

Field any_object_field(std::string key, Json& out) {
  return {std::move(key), [&out](const Reader& r, const Json& v, const std::string& p) {
            out = r.expect_any_object(v, p);
          }};
}

Json load_file(const std::string& context, const std::string& file_path) {
  std::ifstream in(file_path, std::ios::binary);
  if (!in) {
    throw std::invalid_argument(context + ": " + file_path + ": cannot open (" +
                                std::strerror(errno) + ")");
  }
  std::ostringstream text;
  text << in.rdbuf();
  try {
    return Json::parse(text.str());
  } catch (const Json::parse_error& e) {
    throw std::invalid_argument(context + ": " + file_path + ": invalid JSON: " + e.what());
  } catch (const Json::exception& e) {
    // out_of_range 406 (a number beyond the double range) is not a parse_error.
    throw std::invalid_argument(context + ": " + file_path + ": invalid JSON: " + e.what());
  }
}

}  // namespace sweepbench::drivers::config_json
