#include "sim/json_fields.h"

#include <cmath>
#include <sstream>

namespace sweepbench::sim {
namespace {

std::string format_number(double v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

}  // namespace

std::string child_path(const std::string& parent, std::string_view key) {
  return parent.empty() ? std::string(key) : parent + "." + std::string(key);
}

std::string index_path(const std::string& parent, std::size_t index) {
  return parent + "[" + std::to_string(index) + "]";
}

void fail_at(const std::string& path, const std::string& what) {
  throw ScenarioError(path.empty() ? "scenario: " + what : "scenario: " + path + ": " + what);
}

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

void read_object(const nlohmann::json& value, const std::string& path,
                 const std::vector<JsonField>& fields) {
  if (!value.is_object()) fail_at(path, "must be an object");
  for (const auto& item : value.items()) {
    bool known = false;
    for (const auto& f : fields) known = known || f.key == item.key();
    if (!known) {
      std::string list;
      for (const auto& f : fields) list += (list.empty() ? "" : ", ") + f.key;
      fail_at(child_path(path, item.key()), "unknown key (known: " + list + ")");
    }
  }
  for (const auto& f : fields) {
    const auto it = value.find(f.key);
    if (it == value.end()) {
      if (f.required) fail_at(child_path(path, f.key), "required");
      continue;
    }
    f.read(*it, child_path(path, f.key));
  }
}

double read_number(const nlohmann::json& v, const std::string& path, NumberRange range) {
  if (!v.is_number() || !range.contains(v.get<double>()))
    fail_at(path, "must be " + range.describe());
  return v.get<double>();
}

int read_integer(const nlohmann::json& v, const std::string& path, int min, int max) {
  std::string what = "must be an integer";
  if (min > std::numeric_limits<int>::min() && max < std::numeric_limits<int>::max())
    what += " in [" + std::to_string(min) + ", " + std::to_string(max) + "]";
  else if (min > std::numeric_limits<int>::min())
    what += " >= " + std::to_string(min);
  else if (max < std::numeric_limits<int>::max())
    what += " <= " + std::to_string(max);
  if (!v.is_number_integer()) fail_at(path, what);
  // nlohmann stores every non-negative literal as unsigned. Compare both bounds as signed
  // 64-bit values: casting a negative `max` to unsigned would let any literal >= 0 through.
  if (v.is_number_unsigned() &&
      v.get<std::uint64_t>() > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
    fail_at(path, what);
  const std::int64_t i = v.is_number_unsigned()
                             ? static_cast<std::int64_t>(v.get<std::uint64_t>())
                             : v.get<std::int64_t>();
  if (i < min || i > max) fail_at(path, what);
  return static_cast<int>(i);
}

std::uint64_t read_uint64(const nlohmann::json& v, const std::string& path) {
  if (v.is_number_unsigned()) return v.get<std::uint64_t>();
  if (v.is_number_integer() && v.get<std::int64_t>() >= 0)
    return static_cast<std::uint64_t>(v.get<std::int64_t>());
  fail_at(path, "must be an integer >= 0");
}

std::string read_string(const nlohmann::json& v, const std::string& path, bool non_empty) {
  if (!v.is_string() || (non_empty && v.get_ref<const std::string&>().empty()))
    fail_at(path, non_empty ? "must be a non-empty string" : "must be a string");
  return v.get<std::string>();
}

JsonField number_field(std::string key, double& out, NumberRange range) {
  return {std::move(key), [&out, range](const nlohmann::json& v, const std::string& p) {
            out = read_number(v, p, range);
          }};
}

JsonField integer_field(std::string key, int& out, int min, int max) {
  return {std::move(key), [&out, min, max](const nlohmann::json& v, const std::string& p) {
            out = read_integer(v, p, min, max);
          }};
}

JsonField uint64_field(std::string key, std::uint64_t& out) {
  return {std::move(key),
          [&out](const nlohmann::json& v, const std::string& p) { out = read_uint64(v, p); }};
}

JsonField string_field(std::string key, std::string& out, bool non_empty) {
  return {std::move(key), [&out, non_empty](const nlohmann::json& v, const std::string& p) {
            out = read_string(v, p, non_empty);
          }};
}

JsonField object_field(std::string key, FieldReader read) {
  return {std::move(key), [read = std::move(read)](const nlohmann::json& v, const std::string& p) {
            if (!v.is_object()) fail_at(p, "must be an object");
            read(v, p);
          }};
}

JsonField opaque_object_field(std::string key, nlohmann::json& out) {
  return {std::move(key), [&out](const nlohmann::json& v, const std::string& p) {
            if (!v.is_object()) fail_at(p, "must be an object");
            out = v;
          }};
}

}  // namespace sweepbench::sim
