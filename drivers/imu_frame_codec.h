// Serial IMU frames: the layout as data (config/imus/*.json), an encoder for the simulator and
// a streaming decoder for the driver, both driven by the same validated layout.
//
// Layout JSON (all offsets are byte offsets from the first sync byte; see
// config/imus/default-serial.json for the DESIGN.md default):
//   {
//     "name": "default-serial",
//     "frame_bytes": 20,                     // fixed frame size, 2..256
//     "byte_order": "little",                // default for fields and CRC: little | big
//     "sync": ["0xAA", "0x55"],              // 1..8 bytes at offset 0
//     "length": {"offset": 2, "value": 15},  // optional u8 that must equal `value`
//     "fields": [                            // roles: counter, rate_x, rate_y, rate_z, status
//       {"name": "counter", "type": "u16", "offset": 3},
//       {"name": "rate_x", "type": "i32", "offset": 5, "scale": 1e-6, "unit": "deg/s"}, ...
//       {"name": "status", "type": "u8", "offset": 17}],
//     "crc": {"kind": "crc16_ccitt_false", "offset": 18, "covers": {"offset": 2, "bytes": 16}}
//   }
// Field types: u8 u16 i16 u32 i32 f32. Rates need rate_x, rate_y and rate_z with a `scale`
// (physical units per LSB; `unit` "deg/s" (default) or "rad/s"); counter is optional and
// unsigned (u8/u16/u32, its width is the wrap modulus); status is optional and u8. Every
// field may override "byte_order". No two elements may share a byte; uncovered bytes are
// reserved (encoded as 0, ignored on decode). crc.kind: "crc16_ccitt_false" | "none".
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <vector>

#include "drivers/sample_counter.h"
#include "drivers/samples.h"
#include "drivers/wire_bytes.h"

namespace sweepbench::drivers {

enum class ImuFieldType : std::uint8_t { u8, u16, i16, u32, i32, f32 };
enum class ImuFieldRole : std::uint8_t { counter, rate_x, rate_y, rate_z, status };
enum class ImuCrcKind : std::uint8_t { none, crc16_ccitt_false };

std::size_t size_bytes(ImuFieldType type) noexcept;

struct ImuFrameField {
  ImuFieldRole role;
  ImuFieldType type;
  std::size_t offset;
  ByteOrder byte_order;
  double scale_dps_per_lsb;  // rates only (rad/s layouts are converted at load); 1 otherwise
};

// A validated frame layout. Only the loaders construct one, so the codec can trust every
// offset to lie inside the frame.
class ImuFrameLayout {
 public:
  // Throws std::invalid_argument naming the JSON path, e.g.
  // "imu frame: fields[2].type: unknown type 'i24'".
  static ImuFrameLayout from_json(const nlohmann::json& layout);
  // As from_json, messages prefixed with the file: "<file>: imu frame: ...".
  static ImuFrameLayout load(const std::string& file_path);
  // The DESIGN.md default, identical to config/imus/default-serial.json.
  static ImuFrameLayout default_serial();

  const std::string& name() const { return name_; }
  std::size_t frame_bytes() const { return frame_bytes_; }
  const std::vector<std::uint8_t>& sync() const { return sync_; }
  bool has_length() const { return has_length_; }
  std::size_t length_offset() const { return length_offset_; }
  std::uint8_t length_value() const { return length_value_; }
  const std::vector<ImuFrameField>& fields() const { return fields_; }
  const ImuFrameField* field(ImuFieldRole role) const;
  ImuCrcKind crc_kind() const { return crc_kind_; }
  std::size_t crc_offset() const { return crc_offset_; }
  ByteOrder crc_byte_order() const { return crc_byte_order_; }
  std::size_t crc_cover_offset() const { return crc_cover_offset_; }
  std::size_t crc_cover_bytes() const { return crc_cover_bytes_; }

 private:
  ImuFrameLayout() = default;

  std::string name_;
  std::size_t frame_bytes_ = 0;
  std::vector<std::uint8_t> sync_;
  bool has_length_ = false;
  std::size_t length_offset_ = 0;
  std::uint8_t length_value_ = 0;
  std::vector<ImuFrameField> fields_;
  std::array<int, 5> field_by_role_{-1, -1, -1, -1, -1};
  ImuCrcKind crc_kind_ = ImuCrcKind::none;
  std::size_t crc_offset_ = 0;
  ByteOrder crc_byte_order_ = ByteOrder::little;
  std::size_t crc_cover_offset_ = 0;
  std::size_t crc_cover_bytes_ = 0;
};

// One frame of layout.frame_bytes() bytes. Rates are rounded to the nearest LSB and saturate
// at the field type's range (as the IMU's own output would clip); NaN encodes as 0. The counter
// is taken modulo its field width. Reserved bytes are 0. CRC and length are filled in.
std::vector<std::uint8_t> encode(const ImuFrameLayout& layout, const ImuFrameFields& fields);
// As above into `frame`, which must hold layout.frame_bytes() bytes. Does not allocate.
void encode_into(const ImuFrameLayout& layout, const ImuFrameFields& fields,
                 std::uint8_t* frame) noexcept;

// Counters of a decoder; all monotonic. Every byte pushed is, at any time, in exactly one of:
// a good frame, garbage_bytes, or pending_bytes():
//   bytes_in == frames_ok * frame_bytes + garbage_bytes + pending_bytes().
struct ImuDecoderStats {
  std::uint64_t bytes_in = 0;
  std::uint64_t frames_ok = 0;          // sync, length and CRC good (includes repeats)
  std::uint64_t bad_crc = 0;            // candidates with good sync (and length) but bad CRC
  std::uint64_t bad_length = 0;         // sync matched, length byte wrong
  std::uint64_t garbage_bytes = 0;      // bytes skipped while searching for a frame start
  std::uint64_t lost_samples = 0;       // counter gaps (modulo the counter width)
  std::uint64_t counter_resets = 0;     // counter jumped backwards
  std::uint64_t repeated_counters = 0;  // good frame with the previous counter: not emitted
};

// Streaming decoder: push bytes in chunks of any size; complete frames come out in order.
// After a sync, length or CRC failure it drops one byte and searches again from the next, so a
// frame starting inside a corrupted one is still found. Never throws; does not allocate after
// construction. Not thread-safe (one reader thread owns it).
class ImuFrameDecoder {
 public:
  explicit ImuFrameDecoder(ImuFrameLayout layout);

  // Feeds one byte; returns true when it completed a frame, then available as sample().
  bool push_byte(std::uint8_t byte) noexcept;
  const DecodedImuSample& sample() const noexcept { return sample_; }

  // Feeds `size` bytes, calling on_sample(const DecodedImuSample&) for every frame completed.
  template <typename OnSample>
  void push(const std::uint8_t* data, std::size_t size, OnSample&& on_sample) {
    for (std::size_t i = 0; i < size; ++i) {
      if (push_byte(data[i])) on_sample(sample_);
    }
  }

  const ImuDecoderStats& stats() const noexcept { return stats_; }
  std::size_t pending_bytes() const noexcept { return size_; }
  const ImuFrameLayout& layout() const noexcept { return layout_; }
  // Forgets buffered bytes and the counter history (e.g. after a reconnect); keeps the stats.
  void reset() noexcept;

 private:
  enum class Check : std::uint8_t { ok, bad_sync, bad_length, bad_crc };
  Check check_last_byte() const noexcept;
  void drop_first_and_rescan() noexcept;
  bool finish_frame() noexcept;

  ImuFrameLayout layout_;
  std::vector<std::uint8_t> buffer_;  // frame_bytes() long
  std::size_t size_ = 0;
  SampleCounter counter_;
  bool has_counter_ = false;
  std::uint32_t frames_without_counter_ = 0;
  DecodedImuSample sample_{};
  ImuDecoderStats stats_{};
};

// A deliberately plain decoder of the DESIGN.md default 20-byte frame, written without the
// layout machinery (own bit-by-bit CRC, fixed offsets) so tests can check the data-driven codec
// against an independent reading. Returns nullopt if sync, length or CRC is wrong.
std::optional<ImuFrameFields> reference_decode(const std::uint8_t* frame20);

}  // namespace sweepbench::drivers
