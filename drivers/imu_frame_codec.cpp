#include "drivers/imu_frame_codec.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "drivers/config_json.h"
#include "drivers/crc16.h"

namespace sweepbench::drivers {
namespace {

using config_json::index_path;
using config_json::Json;
using config_json::key_path;
using config_json::Reader;

constexpr const char* kContext = "imu frame";
constexpr std::size_t kMaxFrameBytes = 256;
constexpr std::size_t kMaxSyncBytes = 8;

// Kept byte-for-byte equal to config/imus/default-serial.json (a test checks it).
constexpr const char* kDefaultSerialJson = R"json({
  "name": "default-serial",
  "description": "DESIGN.md default serial IMU frame: 20 bytes, little-endian, AA 55 sync, u8 len = 15, u16 counter, 3 x i32 rate (1e-6 deg/s), u8 status, CRC-16/CCITT-FALSE over len and payload.",
  "frame_bytes": 20,
  "byte_order": "little",
  "sync": ["0xAA", "0x55"],
  "length": {"offset": 2, "value": 15},
  "fields": [
    {"name": "counter", "type": "u16", "offset": 3},
    {"name": "rate_x", "type": "i32", "offset": 5, "scale": 1e-6, "unit": "deg/s"},
    {"name": "rate_y", "type": "i32", "offset": 9, "scale": 1e-6, "unit": "deg/s"},
    {"name": "rate_z", "type": "i32", "offset": 13, "scale": 1e-6, "unit": "deg/s"},
    {"name": "status", "type": "u8", "offset": 17}
  ],
  "crc": {"kind": "crc16_ccitt_false", "offset": 18, "covers": {"offset": 2, "bytes": 16}}
}
)json";

constexpr config_json::Choice<ImuFieldType> kTypes[] = {
    {"u8", ImuFieldType::u8},   {"u16", ImuFieldType::u16}, {"i16", ImuFieldType::i16},
    {"u32", ImuFieldType::u32}, {"i32", ImuFieldType::i32}, {"f32", ImuFieldType::f32}};
constexpr config_json::Choice<ImuFieldRole> kRoles[] = {{"counter", ImuFieldRole::counter},
                                                        {"rate_x", ImuFieldRole::rate_x},
                                                        {"rate_y", ImuFieldRole::rate_y},
                                                        {"rate_z", ImuFieldRole::rate_z},
                                                        {"status", ImuFieldRole::status}};

ImuFieldType parse_type(const Reader& reader, const Json& value, const std::string& path) {
  return config_json::choice(reader, value, path, "type", kTypes);
}

ImuFieldRole parse_role(const Reader& reader, const Json& value, const std::string& path) {
  return config_json::choice(reader, value, path, "field", kRoles);
}

const char* role_name(ImuFieldRole role) { return config_json::choice_name(role, kRoles); }

bool is_rate(ImuFieldRole role) {
  return role == ImuFieldRole::rate_x || role == ImuFieldRole::rate_y ||
         role == ImuFieldRole::rate_z;
}

// Marks bytes [offset, offset + size) as owned by `owner`, failing on any overlap.
class ByteOwners {
 public:
  ByteOwners(const Reader& reader, std::size_t frame_bytes)
      : reader_(reader), owners_(frame_bytes) {}

  void claim(const std::string& path, const std::string& owner, std::size_t offset,
             std::size_t size) {
    if (offset + size > owners_.size()) {
      reader_.fail(path, owner + " (bytes " + std::to_string(offset) + ".." +
                             std::to_string(offset + size - 1) + ") ends past frame_bytes " +
                             std::to_string(owners_.size()));
    }
    for (std::size_t i = offset; i < offset + size; ++i) {
      if (!owners_[i].empty()) {
        reader_.fail(path, owner + " overlaps " + owners_[i] + " at byte " + std::to_string(i));
      }
      owners_[i] = owner;
    }
  }

 private:
  const Reader& reader_;
  std::vector<std::string> owners_;
};

double read_field(const std::uint8_t* frame, const ImuFrameField& field) noexcept {
  const std::uint8_t* p = frame + field.offset;
  switch (field.type) {
    case ImuFieldType::u8:
      return static_cast<double>(p[0]);
    case ImuFieldType::u16:
      return static_cast<double>(load_uint(p, 2, field.byte_order));
    case ImuFieldType::i16:
      return static_cast<double>(sign_extend(load_uint(p, 2, field.byte_order), 16));
    case ImuFieldType::u32:
      return static_cast<double>(load_uint(p, 4, field.byte_order));
    case ImuFieldType::i32:
      return static_cast<double>(sign_extend(load_uint(p, 4, field.byte_order), 32));
    case ImuFieldType::f32:
      return static_cast<double>(
          std::bit_cast<float>(static_cast<std::uint32_t>(load_uint(p, 4, field.byte_order))));
  }
  return 0.0;
}

std::uint64_t read_unsigned(const std::uint8_t* frame, const ImuFrameField& field) noexcept {
  return load_uint(frame + field.offset, size_bytes(field.type), field.byte_order);
}

// Rounds and saturates `lsb` to the integer range of `type`; NaN -> 0.
std::uint64_t to_wire_integer(double lsb, ImuFieldType type) noexcept {
  double lo = 0.0;
  double hi = 0.0;
  switch (type) {
    case ImuFieldType::u8:
      hi = 255.0;
      break;
    case ImuFieldType::u16:
      hi = 65535.0;
      break;
    case ImuFieldType::i16:
      lo = -32768.0;
      hi = 32767.0;
      break;
    case ImuFieldType::u32:
      hi = 4294967295.0;
      break;
    case ImuFieldType::i32:
      lo = -2147483648.0;
      hi = 2147483647.0;
      break;
    case ImuFieldType::f32:
      break;
  }
  if (std::isnan(lsb)) return 0;
  const double clamped = std::clamp(std::nearbyint(lsb), lo, hi);
  return static_cast<std::uint64_t>(static_cast<std::int64_t>(clamped));
}

void write_field(std::uint8_t* frame, const ImuFrameField& field, double lsb) noexcept {
  const std::size_t size = size_bytes(field.type);
  std::uint64_t bits = 0;
  if (field.type == ImuFieldType::f32) {
    bits = std::bit_cast<std::uint32_t>(static_cast<float>(lsb));
  } else {
    bits = to_wire_integer(lsb, field.type);
  }
  store_uint(frame + field.offset, size, bits, field.byte_order);
}

}  // namespace

std::size_t size_bytes(ImuFieldType type) noexcept {
  switch (type) {
    case ImuFieldType::u8:
      return 1;
    case ImuFieldType::u16:
    case ImuFieldType::i16:
      return 2;
    case ImuFieldType::u32:
    case ImuFieldType::i32:
    case ImuFieldType::f32:
      return 4;
  }
  return 0;
}

const ImuFrameField* ImuFrameLayout::field(ImuFieldRole role) const {
  const int index = field_by_role_[static_cast<std::size_t>(role)];
  return index < 0 ? nullptr : &fields_[static_cast<std::size_t>(index)];
}

ImuFrameLayout ImuFrameLayout::from_json(const nlohmann::json& json) {
  const Reader reader(kContext);
  reader.expect_object(json, "",
                       {"name", "frame_bytes", "byte_order", "sync", "length", "fields", "crc"});
  ImuFrameLayout layout;
  if (const Json* name = Reader::optional(json, "name")) {
    layout.name_ = reader.string(*name, "name");
  }
  layout.frame_bytes_ = static_cast<std::size_t>(reader.unsigned_integer(
      reader.required(json, "", "frame_bytes"), "frame_bytes", kMaxFrameBytes));
  if (layout.frame_bytes_ < 2) reader.fail("frame_bytes", "must be at least 2");
  ByteOrder default_order = ByteOrder::little;
  if (const Json* order = Reader::optional(json, "byte_order")) {
    default_order = reader.byte_order(*order, "byte_order");
  }
  ByteOwners owners(reader, layout.frame_bytes_);

  // Sync: the decoder needs at least one byte to find frame starts.
  const Json& sync = reader.expect_array(reader.required(json, "", "sync"), "sync");
  if (sync.empty() || sync.size() > kMaxSyncBytes) {
    reader.fail("sync", "must hold 1.." + std::to_string(kMaxSyncBytes) + " bytes");
  }
  for (std::size_t i = 0; i < sync.size(); ++i) {
    layout.sync_.push_back(
        static_cast<std::uint8_t>(reader.unsigned_integer(sync[i], index_path("sync", i), 0xFF)));
  }
  owners.claim("sync", "sync", 0, layout.sync_.size());

  if (const Json* length = Reader::optional(json, "length")) {
    reader.expect_object(*length, "length", {"offset", "value"});
    layout.has_length_ = true;
    layout.length_offset_ = static_cast<std::size_t>(reader.unsigned_integer(
        reader.required(*length, "length", "offset"), "length.offset", kMaxFrameBytes));
    layout.length_value_ = static_cast<std::uint8_t>(
        reader.unsigned_integer(reader.required(*length, "length", "value"), "length.value", 0xFF));
    owners.claim("length.offset", "length", layout.length_offset_, 1);
  }

  const Json& fields = reader.expect_array(reader.required(json, "", "fields"), "fields");
  for (std::size_t i = 0; i < fields.size(); ++i) {
    const std::string path = index_path("fields", i);
    const Json& f = fields[i];
    reader.expect_object(f, path, {"name", "type", "offset", "byte_order", "scale", "unit"});
    ImuFrameField field{};
    field.role = parse_role(reader, reader.required(f, path, "name"), key_path(path, "name"));
    field.type = parse_type(reader, reader.required(f, path, "type"), key_path(path, "type"));
    field.offset = static_cast<std::size_t>(reader.unsigned_integer(
        reader.required(f, path, "offset"), key_path(path, "offset"), kMaxFrameBytes));
    field.byte_order = default_order;
    if (const Json* order = Reader::optional(f, "byte_order")) {
      field.byte_order = reader.byte_order(*order, key_path(path, "byte_order"));
    }
    field.scale_dps_per_lsb = 1.0;
    const std::string label = path + " '" + role_name(field.role) + "'";
    const auto role_index = static_cast<std::size_t>(field.role);
    if (layout.field_by_role_[role_index] >= 0) {
      reader.fail(key_path(path, "name"),
                  std::string("duplicate field '") + role_name(field.role) + "' (also fields[" +
                      std::to_string(layout.field_by_role_[role_index]) + "])");
    }
    if (is_rate(field.role)) {
      field.scale_dps_per_lsb = reader.rate_scale_dps_per_lsb(f, path);
    } else {
      if (Reader::optional(f, "scale") || Reader::optional(f, "unit")) {
        reader.fail(key_path(path, Reader::optional(f, "scale") ? "scale" : "unit"),
                    std::string("only rate fields take a scale or unit, not '") +
                        role_name(field.role) + "'");
      }
      if (field.role == ImuFieldRole::counter && field.type != ImuFieldType::u8 &&
          field.type != ImuFieldType::u16 && field.type != ImuFieldType::u32) {
        reader.fail(key_path(path, "type"), "counter must be u8, u16 or u32");
      }
      if (field.role == ImuFieldRole::status && field.type != ImuFieldType::u8) {
        reader.fail(key_path(path, "type"), "status must be u8");
      }
    }
    owners.claim(key_path(path, "offset"), label, field.offset, size_bytes(field.type));
    layout.field_by_role_[role_index] = static_cast<int>(layout.fields_.size());
    layout.fields_.push_back(field);
  }
  for (ImuFieldRole role : {ImuFieldRole::rate_x, ImuFieldRole::rate_y, ImuFieldRole::rate_z}) {
    if (layout.field(role) == nullptr) {
      reader.fail("fields", std::string("missing required field '") + role_name(role) + "'");
    }
  }

  const Json& crc = reader.required(json, "", "crc");
  reader.expect_object(crc, "crc", {"kind", "offset", "byte_order", "covers"});
  const std::string& kind = reader.string(reader.required(crc, "crc", "kind"), "crc.kind");
  if (kind == "none") {
    layout.crc_kind_ = ImuCrcKind::none;
    for (const char* key : {"offset", "byte_order", "covers"}) {
      if (Reader::optional(crc, key)) {
        reader.fail(key_path("crc", key), "not allowed with crc.kind 'none'");
      }
    }
  } else if (kind == "crc16_ccitt_false") {
    layout.crc_kind_ = ImuCrcKind::crc16_ccitt_false;
    layout.crc_offset_ = static_cast<std::size_t>(reader.unsigned_integer(
        reader.required(crc, "crc", "offset"), "crc.offset", kMaxFrameBytes));
    layout.crc_byte_order_ = default_order;
    if (const Json* order = Reader::optional(crc, "byte_order")) {
      layout.crc_byte_order_ = reader.byte_order(*order, "crc.byte_order");
    }
    owners.claim("crc.offset", "crc", layout.crc_offset_, 2);
    const Json& covers = reader.required(crc, "crc", "covers");
    reader.expect_object(covers, "crc.covers", {"offset", "bytes"});
    layout.crc_cover_offset_ = static_cast<std::size_t>(reader.unsigned_integer(
        reader.required(covers, "crc.covers", "offset"), "crc.covers.offset", kMaxFrameBytes));
    layout.crc_cover_bytes_ = static_cast<std::size_t>(reader.unsigned_integer(
        reader.required(covers, "crc.covers", "bytes"), "crc.covers.bytes", kMaxFrameBytes));
    const std::size_t cover_end = layout.crc_cover_offset_ + layout.crc_cover_bytes_;
    if (layout.crc_cover_bytes_ == 0 || cover_end > layout.frame_bytes_) {
      reader.fail("crc.covers", "must cover 1 or more bytes inside the frame (frame_bytes " +
                                    std::to_string(layout.frame_bytes_) + ")");
    }
    if (layout.crc_cover_offset_ < layout.crc_offset_ + 2 && layout.crc_offset_ < cover_end) {
      reader.fail("crc.covers", "must not include the CRC's own bytes");
    }
  } else {
    reader.fail("crc.kind", "unknown CRC kind '" + kind + "' (expected crc16_ccitt_false or none)");
  }
  return layout;
}

ImuFrameLayout ImuFrameLayout::load(const std::string& file_path) {
  return config_json::load_as<ImuFrameLayout>(kContext, file_path);
}

ImuFrameLayout ImuFrameLayout::default_serial() {
  static const ImuFrameLayout layout = from_json(Json::parse(kDefaultSerialJson));
  return layout;
}

void encode_into(const ImuFrameLayout& layout, const ImuFrameFields& fields,
                 std::uint8_t* frame) noexcept {
  std::memset(frame, 0, layout.frame_bytes());
  std::copy(layout.sync().begin(), layout.sync().end(), frame);
  if (layout.has_length()) frame[layout.length_offset()] = layout.length_value();
  for (const ImuFrameField& field : layout.fields()) {
    switch (field.role) {
      case ImuFieldRole::counter:
        store_uint(frame + field.offset, size_bytes(field.type), fields.counter, field.byte_order);
        break;
      case ImuFieldRole::status:
        frame[field.offset] = fields.status;
        break;
      case ImuFieldRole::rate_x:
      case ImuFieldRole::rate_y:
      case ImuFieldRole::rate_z: {
        const auto axis =
            static_cast<std::size_t>(field.role) - static_cast<std::size_t>(ImuFieldRole::rate_x);
        write_field(frame, field, fields.rate_dps[axis] / field.scale_dps_per_lsb);
        break;
      }
    }
  }
  if (layout.crc_kind() == ImuCrcKind::crc16_ccitt_false) {
    const std::uint16_t crc =
        crc16_ccitt_false(frame + layout.crc_cover_offset(), layout.crc_cover_bytes());
    store_uint(frame + layout.crc_offset(), 2, crc, layout.crc_byte_order());
  }
}

std::vector<std::uint8_t> encode(const ImuFrameLayout& layout, const ImuFrameFields& fields) {
  std::vector<std::uint8_t> frame(layout.frame_bytes());
  encode_into(layout, fields, frame.data());
  return frame;
}

ImuFrameDecoder::ImuFrameDecoder(ImuFrameLayout layout)
    : layout_(std::move(layout)),
      buffer_(layout_.frame_bytes()),
      counter_(
          layout_.field(ImuFieldRole::counter) != nullptr
              ? static_cast<unsigned>(8 * size_bytes(layout_.field(ImuFieldRole::counter)->type))
              : 32),
      has_counter_(layout_.field(ImuFieldRole::counter) != nullptr) {}

void ImuFrameDecoder::reset() noexcept {
  stats_.garbage_bytes += size_;  // keeps the byte accounting identity
  size_ = 0;
  counter_.restart();
}

ImuFrameDecoder::Check ImuFrameDecoder::check_last_byte() const noexcept {
  const std::size_t i = size_ - 1;
  const std::uint8_t byte = buffer_[i];
  const auto& sync = layout_.sync();
  if (i < sync.size()) return byte == sync[i] ? Check::ok : Check::bad_sync;
  if (layout_.has_length() && i == layout_.length_offset() && byte != layout_.length_value()) {
    return Check::bad_length;
  }
  if (size_ == layout_.frame_bytes() && layout_.crc_kind() == ImuCrcKind::crc16_ccitt_false) {
    const std::uint16_t expected =
        crc16_ccitt_false(buffer_.data() + layout_.crc_cover_offset(), layout_.crc_cover_bytes());
    const auto got = static_cast<std::uint16_t>(
        load_uint(buffer_.data() + layout_.crc_offset(), 2, layout_.crc_byte_order()));
    if (got != expected) return Check::bad_crc;
  }
  return Check::ok;
}

void ImuFrameDecoder::drop_first_and_rescan() noexcept {
  // The candidate starting at buffer_[0] failed: that byte is garbage. The rest may hold the
  // start of a real frame (e.g. when the candidate lost a byte), so re-check them in place.
  // They are fewer than frame_bytes, so no CRC is involved here.
  std::size_t remaining = size_;
  for (;;) {
    ++stats_.garbage_bytes;
    --remaining;
    std::memmove(buffer_.data(), buffer_.data() + 1, remaining);
    size_ = 0;
    bool failed = false;
    while (size_ < remaining) {
      ++size_;
      const Check check = check_last_byte();
      if (check == Check::ok) continue;
      if (check == Check::bad_length) ++stats_.bad_length;
      failed = true;
      break;
    }
    if (!failed) return;
    // The candidate now at buffer_[0] failed as well: the loop drops it next.
  }
}

bool ImuFrameDecoder::push_byte(std::uint8_t byte) noexcept {
  ++stats_.bytes_in;
  buffer_[size_++] = byte;
  switch (check_last_byte()) {
    case Check::ok:
      break;
    case Check::bad_sync:
      drop_first_and_rescan();
      return false;
    case Check::bad_length:
      ++stats_.bad_length;
      drop_first_and_rescan();
      return false;
    case Check::bad_crc:
      ++stats_.bad_crc;
      drop_first_and_rescan();
      return false;
  }
  if (size_ < layout_.frame_bytes()) return false;
  return finish_frame();
}

bool ImuFrameDecoder::finish_frame() noexcept {
  const std::uint8_t* frame = buffer_.data();
  size_ = 0;
  ++stats_.frames_ok;
  DecodedImuSample sample{};
  if (const ImuFrameField* f = layout_.field(ImuFieldRole::counter)) {
    sample.wire.counter = static_cast<std::uint32_t>(read_unsigned(frame, *f));
  }
  if (const ImuFrameField* f = layout_.field(ImuFieldRole::status)) {
    sample.wire.status = frame[f->offset];
  }
  for (std::size_t axis = 0; axis < 3; ++axis) {
    const auto role =
        static_cast<ImuFieldRole>(static_cast<std::size_t>(ImuFieldRole::rate_x) + axis);
    const ImuFrameField* f = layout_.field(role);
    sample.wire.rate_dps[axis] = read_field(frame, *f) * f->scale_dps_per_lsb;
  }
  if (!has_counter_) {
    sample.counter_unwrapped = frames_without_counter_++;
    sample_ = sample;
    return true;
  }
  const SampleCounter::Step step = counter_.classify(sample.wire.counter);
  switch (step.kind) {
    case SampleCounter::Kind::repeat:
    case SampleCounter::Kind::late:  // no late window here; kept for completeness
      ++stats_.repeated_counters;
      return false;
    case SampleCounter::Kind::reset:
      ++stats_.counter_resets;
      sample.counter_reset = true;
      break;
    case SampleCounter::Kind::advance:
      stats_.lost_samples += step.lost;
      sample.lost_before = step.lost;
      break;
    case SampleCounter::Kind::first:
      break;
  }
  counter_.accept(sample.wire.counter, step);
  sample.counter_unwrapped = step.unwrapped;
  sample_ = sample;
  return true;
}

namespace {

std::uint16_t reference_crc(const std::uint8_t* data, std::size_t size) {
  std::uint16_t crc = 0xFFFF;
  for (std::size_t i = 0; i < size; ++i) {
    crc = static_cast<std::uint16_t>(crc ^ (data[i] << 8));
    for (int bit = 0; bit < 8; ++bit) {
      crc = static_cast<std::uint16_t>((crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1);
    }
  }
  return crc;
}

std::int32_t le_i32(const std::uint8_t* p) {
  const std::uint32_t u = static_cast<std::uint32_t>(p[0]) | static_cast<std::uint32_t>(p[1]) << 8 |
                          static_cast<std::uint32_t>(p[2]) << 16 |
                          static_cast<std::uint32_t>(p[3]) << 24;
  return static_cast<std::int32_t>(u);
}

}  // namespace

std::optional<ImuFrameFields> reference_decode(const std::uint8_t* f) {
  if (f[0] != 0xAA || f[1] != 0x55 || f[2] != 15) return std::nullopt;
  const std::uint16_t crc = static_cast<std::uint16_t>(f[18] | (f[19] << 8));
  if (crc != reference_crc(f + 2, 16)) return std::nullopt;
  ImuFrameFields out;
  out.counter = static_cast<std::uint32_t>(f[3] | (f[4] << 8));
  out.rate_dps[0] = le_i32(f + 5) * 1e-6;
  out.rate_dps[1] = le_i32(f + 9) * 1e-6;
  out.rate_dps[2] = le_i32(f + 13) * 1e-6;
  out.status = f[17];
  return out;
}

}  // namespace sweepbench::drivers
