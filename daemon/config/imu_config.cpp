#include "daemon/config/imu_config.h"

#include <cstdio>
#include <filesystem>
#include <set>
#include <stdexcept>

#include "drivers/can_codec.h"

namespace sweepbench::daemon {

namespace config_detail {

namespace fs = std::filesystem;

std::string resolve(const std::string& name, const std::string& base_dir) {
  if (name.empty()) return name;
  const fs::path p(name);
  if (p.is_absolute()) return p.string();
  const fs::path local = fs::path(base_dir) / p;
  if (fs::exists(local)) return fs::absolute(local).lexically_normal().string();
  const fs::path source = fs::path(SWEEPBENCH_SOURCE_DIR) / p;
  if (fs::exists(source)) return source.lexically_normal().string();
  return fs::absolute(local).lexically_normal().string();  // the error will name this one
}

std::string string_or_endpoint(const Reader& r, const Json& obj, const std::string& path,
                               const char* key, const Json& endpoints, const char* endpoint_key) {
  using drivers::config_json::key_path;
  if (const Json* v = Reader::optional(obj, key)) return r.string(*v, key_path(path, key));
  if (const auto e = endpoints.find(endpoint_key); e != endpoints.end() && e->is_string())
    return e->get<std::string>();
  r.fail(key_path(path, key),
         std::string("missing (and no \"") + endpoint_key + "\" in the endpoints file)");
}

}  // namespace config_detail

namespace {

using config_detail::Json;
using config_detail::Reader;
using config_detail::resolve;
using config_detail::string_or_endpoint;
using drivers::config_json::index_path;
using drivers::config_json::key_path;

void parse_serial(const Reader& r, const Json& j, const std::string& path, const Json& ep,
                  ImuConfig& c) {
  static const Json kEmpty = Json::object();
  const Json* s = Reader::optional(j, "serial");
  const Json& sj = s ? *s : kEmpty;
  const std::string sp = key_path(path, "serial");
  r.expect_object(sj, sp, {"path", "baud", "parity", "stop_bits"});
  c.serial.path = string_or_endpoint(r, sj, sp, "path", ep, "imu_serial_pty");
  if (const Json* v = Reader::optional(sj, "baud"))
    c.serial.baud = static_cast<int>(r.unsigned_integer(*v, key_path(sp, "baud"), 4'000'000));
  if (const Json* v = Reader::optional(sj, "parity")) {
    const std::string& p = r.string(*v, key_path(sp, "parity"));
    if (p != "N" && p != "E" && p != "O")
      r.fail(key_path(sp, "parity"), "'" + p + "' is not N, E or O");
    c.serial.parity = p[0];
  }
  if (const Json* v = Reader::optional(sj, "stop_bits")) {
    c.serial.stop_bits = static_cast<int>(r.unsigned_integer(*v, key_path(sp, "stop_bits"), 2));
    if (c.serial.stop_bits < 1) r.fail(key_path(sp, "stop_bits"), "must be 1 or 2");
  }
}

void parse_can(const Reader& r, const Json& j, const std::string& path, const Json& ep,
               ImuConfig& c) {
  const std::string cp = key_path(path, "can");
  const Json& cj = r.required(j, path, "can");
  r.expect_object(cj, cp, {"kind", "interface", "socket_path", "id_offset"});
  const std::string& kind = r.string(r.required(cj, cp, "kind"), key_path(cp, "kind"));
  if (kind == "socketcan") {
    c.can.kind = drivers::CanTransportOptions::Kind::socketcan;
    c.can.interface = string_or_endpoint(r, cj, cp, "interface", ep, "imu_can_interface");
  } else if (kind == "seqpacket") {
    c.can.kind = drivers::CanTransportOptions::Kind::seqpacket;
    c.can.socket_path = string_or_endpoint(r, cj, cp, "socket_path", ep, "imu_can_socket");
  } else {
    r.fail(key_path(cp, "kind"), "'" + kind + "' is not socketcan or seqpacket");
  }
  if (const Json* v = Reader::optional(cj, "id_offset"))
    c.can_id_offset =
        static_cast<std::uint32_t>(r.unsigned_integer(*v, key_path(cp, "id_offset"), CAN_EFF_MASK));
}

void parse_imu_constants(const Reader& r, const Json& j, const std::string& path, ImuConfig& c) {
  if (const Json* v = Reader::optional(j, "sensitive_axis")) {
    const std::string& a = r.string(*v, key_path(path, "sensitive_axis"));
    if (a.size() != 1 || a[0] < 'x' || a[0] > 'z')
      r.fail(key_path(path, "sensitive_axis"), "'" + a + "' is not x, y or z");
    c.sensitive_axis = a[0] - 'x';
  }
  if (const Json* v = Reader::optional(j, "latency_s")) {
    c.latency_s = r.number(*v, key_path(path, "latency_s"));
    if (c.latency_s < 0 || c.latency_s > 1)
      r.fail(key_path(path, "latency_s"), "must be in [0, 1] s");
  }
  if (const Json* v = Reader::optional(j, "nominal_rate_hz"); v && !v->is_null()) {
    c.nominal_rate_hz = r.number(*v, key_path(path, "nominal_rate_hz"));
    if (!(*c.nominal_rate_hz > 0.0)) r.fail(key_path(path, "nominal_rate_hz"), "must be > 0");
  }
  if (const Json* v = Reader::optional(j, "stall_timeout_ms")) {
    c.stall_timeout_ms =
        static_cast<int>(r.unsigned_integer(*v, key_path(path, "stall_timeout_ms"), 60000));
    if (c.stall_timeout_ms < 10) r.fail(key_path(path, "stall_timeout_ms"), "must be >= 10");
  }
  if (const Json* v = Reader::optional(j, "read_wait_us"))
    c.read_wait_us =
        static_cast<int>(r.unsigned_integer(*v, key_path(path, "read_wait_us"), kMaxReadWaitUs));
}

// A position name: 1-16 characters of [A-Za-z0-9_-].
std::string position_name(const Reader& r, const Json& j, const std::string& path) {
  const std::string p = key_path(path, "position");
  const std::string& s = r.string(r.required(j, path, "position"), p);
  if (s.empty() || s.size() > kMaxPositionChars)
    r.fail(p, "must be 1-" + std::to_string(kMaxPositionChars) + " characters");
  for (const char ch : s)
    if (!std::isalnum(static_cast<unsigned char>(ch)) && ch != '_' && ch != '-')
      r.fail(p, "'" + drivers::config_json::escape_bytes(s) +
                    "' may hold only letters, digits, '_' and '-'");
  return s;
}

// The endpoints an `imus` entry reads: the shared bus from the top level, overlaid by the
// endpoints' "imus" entry of the same position.
Json position_endpoints(const Json& ep, const std::string& position) {
  Json out = Json::object();
  for (const char* k : {"imu_can_socket", "imu_can_interface"})
    if (ep.contains(k)) out[k] = ep[k];
  if (const auto list = ep.find("imus"); list != ep.end() && list->is_array())
    for (const Json& e : *list)
      if (e.is_object() && e.value("position", Json()) == position)
        for (auto it = e.begin(); it != e.end(); ++it) out[it.key()] = it.value();
  return out;
}

ImuConfig parse_imu(const Reader& r, const Json& j, const std::string& path, bool positioned,
                    const std::string& base, const Json& ep) {
  if (positioned)
    r.expect_object(j, path,
                    {"position", "transport", "layout", "serial", "can", "sensitive_axis",
                     "latency_s", "nominal_rate_hz", "stall_timeout_ms", "read_wait_us"});
  else
    r.expect_object(j, path,
                    {"transport", "layout", "serial", "can", "sensitive_axis", "latency_s",
                     "nominal_rate_hz", "stall_timeout_ms", "read_wait_us"});
  ImuConfig c;
  if (positioned) c.position = position_name(r, j, path);
  const Json own_ep = positioned ? position_endpoints(ep, c.position) : ep;
  const std::string tp = key_path(path, "transport");
  const std::string& transport = r.string(r.required(j, path, "transport"), tp);
  if (transport == "serial")
    c.transport = ImuConfig::Transport::serial;
  else if (transport == "can")
    c.transport = ImuConfig::Transport::can;
  else
    r.fail(tp, "'" + transport + "' is not serial or can");
  if (const Json* v = Reader::optional(j, "layout")) {
    c.layout_file = resolve(r.string(*v, key_path(path, "layout")), base);
    if (!std::filesystem::exists(c.layout_file))
      r.fail(key_path(path, "layout"), "no such file " + c.layout_file);
  }
  if (c.transport == ImuConfig::Transport::serial) {
    if (Reader::optional(j, "can")) r.fail(key_path(path, "can"), "only for transport can");
    parse_serial(r, j, path, own_ep, c);
  } else {
    if (Reader::optional(j, "serial"))
      r.fail(key_path(path, "serial"), "only for transport serial");
    parse_can(r, j, path, own_ep, c);
  }
  parse_imu_constants(r, j, path, c);
  return c;
}

// The ids a CAN entry puts on its bus (its layout shifted by its offset), or a failure naming
// the entry.
std::vector<canid_t> bus_ids(const Reader& r, const ImuConfig& c, const std::string& path) {
  try {
    const auto layout = c.layout_file.empty() ? drivers::CanImuLayout::default_can()
                                              : drivers::CanImuLayout::load(c.layout_file);
    std::vector<canid_t> ids;
    const auto shifted = layout.with_id_offset(c.can_id_offset);
    for (const auto& f : shifted.frames()) ids.push_back(f.can_id);
    return ids;
  } catch (const std::exception& e) {
    r.fail(key_path(path, "can.id_offset"), e.what());
  }
}

std::string hex_id(canid_t id) {
  char text[16];
  std::snprintf(text, sizeof text, "0x%X", static_cast<unsigned>(id & CAN_EFF_MASK));
  return text;
}

// CAN entries on one bus must not share a frame id.
void check_shared_buses(const Reader& r, const std::vector<ImuConfig>& imus,
                        const std::string& section) {
  struct Owner {
    std::string bus;
    canid_t id;
    std::size_t entry;
  };
  std::vector<Owner> seen;
  for (std::size_t i = 0; i < imus.size(); ++i) {
    const ImuConfig& c = imus[i];
    if (c.transport != ImuConfig::Transport::can) continue;
    const std::string path = section == "imu" ? section : index_path(section, i);
    const std::string bus = c.can.kind == drivers::CanTransportOptions::Kind::socketcan
                                ? "interface " + c.can.interface
                                : "socket " + c.can.socket_path;
    const std::vector<canid_t> ids = bus_ids(r, c, path);
    for (const canid_t id : ids)
      for (const Owner& o : seen)
        if (o.bus == bus && o.id == id)
          r.fail(key_path(path, "can.id_offset"),
                 "frame id " + hex_id(id) + " on " + bus + " is also " +
                     index_path(section, o.entry) + "'s (position " + imus[o.entry].position +
                     "): give each position on a bus its own id_offset");
    for (const canid_t id : ids) seen.push_back({bus, id, i});
  }
}

}  // namespace

std::vector<ImuConfig> parse_imu_section(const Reader& r, const Json* imu, const Json* imus,
                                         const std::string& base_dir, const Json& endpoints) {
  if (imu && imus)
    r.fail("imus", "give either imu (one unit) or imus (fixture positions), not both");
  if (!imu && !imus) r.fail("imu", "missing (or imus: one entry per fixture position)");
  std::vector<ImuConfig> out;
  if (imu) {
    out.push_back(parse_imu(r, *imu, "imu", false, base_dir, endpoints));
    check_shared_buses(r, out, "imu");
    return out;
  }
  const Json& arr = r.expect_array(*imus, "imus");
  if (arr.empty() || arr.size() > kMaxImuPositions)
    r.fail("imus", "must hold 1-" + std::to_string(kMaxImuPositions) + " positions (got " +
                       std::to_string(arr.size()) + ")");
  std::set<std::string> positions;
  for (std::size_t i = 0; i < arr.size(); ++i) {
    const std::string path = index_path("imus", i);
    out.push_back(parse_imu(r, arr[i], path, true, base_dir, endpoints));
    if (!positions.insert(out.back().position).second)
      r.fail(key_path(path, "position"), "'" + out.back().position + "' is given twice");
  }
  check_shared_buses(r, out, "imus");
  return out;
}

nlohmann::json imu_to_json(const ImuConfig& c) {
  Json imu = {{"transport", c.transport == ImuConfig::Transport::serial ? "serial" : "can"},
              {"sensitive_axis", std::string(1, "xyz"[c.sensitive_axis])},
              {"latency_s", c.latency_s},
              {"nominal_rate_hz", c.nominal_rate_hz ? Json(*c.nominal_rate_hz) : Json(nullptr)},
              {"stall_timeout_ms", c.stall_timeout_ms}};
  if (!c.position.empty()) imu["position"] = c.position;
  if (c.read_wait_us) imu["read_wait_us"] = *c.read_wait_us;
  if (!c.layout_file.empty()) imu["layout"] = c.layout_file;
  if (c.transport == ImuConfig::Transport::serial) {
    imu["serial"] = {{"path", c.serial.path},
                     {"baud", c.serial.baud},
                     {"parity", std::string(1, c.serial.parity)},
                     {"stop_bits", c.serial.stop_bits}};
  } else if (c.can.kind == drivers::CanTransportOptions::Kind::socketcan) {
    imu["can"] = {{"kind", "socketcan"}, {"interface", c.can.interface}};
  } else {
    imu["can"] = {{"kind", "seqpacket"}, {"socket_path", c.can.socket_path}};
  }
  // Written only when set, so a config without offsets hashes as it always did.
  if (c.transport == ImuConfig::Transport::can && c.can_id_offset != 0)
    imu["can"]["id_offset"] = c.can_id_offset;
  return imu;
}

}  // namespace sweepbench::daemon
