// Linux IIO buffered-capture scan format: the `in_*_type` strings of scan_elements/, the byte
// layout of one scan (one sample of every enabled channel) as the kernel lays it out, and a
// decoder/encoder of scans. Pure: reading sysfs and /dev/iio:deviceN is the driver's job.
//
// Type strings (Documentation/ABI/testing/sysfs-bus-iio, "in_voltageY_type"):
//   [be|le]:[s|u]<realbits>/<storagebits>[X<repeat>]>><shift>
// e.g. "le:s16/16>>0", "be:u12/16>>4", "le:s64/64>>0" (timestamp), "le:s16/16X2>>0".
// A value is read as `storagebits` in the given byte order, shifted right by `shift`, masked to
// `realbits` and sign-extended if signed.
//
// Scan layout (kernel iio_compute_scan_bytes): enabled channels in ascending scan index; each
// element (storagebits/8 * repeat bytes) starts at the next multiple of its own size; the scan
// is padded to a multiple of its largest element. So an s16 followed by the s64 timestamp puts
// the timestamp at byte 8 of a 16-byte scan. (For non-power-of-two element sizes, i.e. a repeat
// of 3, we round up arithmetically as the kernel's demux does.)
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "drivers/wire_bytes.h"

namespace sweepbench::drivers {

struct IioScanType {
  ByteOrder byte_order = ByteOrder::little;
  bool is_signed = false;
  unsigned real_bits = 16;     // 1..storage_bits
  unsigned storage_bits = 16;  // 8, 16, 32 or 64
  unsigned shift = 0;          // shift + real_bits <= storage_bits
  unsigned repeat = 1;         // 1..kMaxRepeat values per element

  static constexpr unsigned kMaxRepeat = 1024;
  std::size_t storage_bytes() const noexcept { return storage_bits / 8; }
  std::size_t element_bytes() const noexcept { return storage_bytes() * repeat; }
  bool operator==(const IioScanType&) const = default;
};

// Parses a type string; one trailing '\n' (as read from sysfs) is accepted. Throws
// std::invalid_argument quoting the string and the problem, e.g.
// "iio scan type 'le:s16/15>>0': storage bits must be 8, 16, 32 or 64, got 15".
IioScanType parse_iio_scan_type(std::string_view text);
// The kernel's spelling, e.g. "le:s16/16>>0" or "le:s16/16X2>>0"; parse(format(t)) == t.
std::string format_iio_scan_type(const IioScanType& type);

// An enabled channel as found under scan_elements/: name (e.g. "voltage0", "timestamp"),
// in_<name>_index and in_<name>_type.
struct IioChannel {
  std::string name;
  std::uint32_t scan_index = 0;
  IioScanType type;
};

struct IioChannelPlacement {
  IioChannel channel;
  std::size_t offset_bytes = 0;  // of the element within a scan
  std::size_t first_value = 0;   // index of its first value in decode()'s output
};

class IioScanLayout {
 public:
  // Orders `enabled` by scan index and places them. Throws std::invalid_argument for an empty
  // list or two channels with the same scan index (naming both).
  explicit IioScanLayout(std::vector<IioChannel> enabled);

  std::size_t scan_bytes() const noexcept { return scan_bytes_; }
  // Values per scan: the sum of the channels' repeats.
  std::size_t value_count() const noexcept { return value_count_; }
  // In scan order.
  const std::vector<IioChannelPlacement>& channels() const noexcept { return channels_; }
  const IioChannelPlacement* find(std::string_view name) const noexcept;

  // Decodes one scan of scan_bytes() bytes into value_count() values. An unsigned 64-bit
  // channel with 64 real bits comes back modulo 2^64 in int64_t. Does not allocate.
  void decode(const std::uint8_t* scan, std::int64_t* values) const noexcept;
  // Encodes value_count() values into one scan of scan_bytes() bytes (padding zeroed).
  // Throws std::out_of_range naming the channel if a value does not fit its real bits.
  void encode(const std::int64_t* values, std::uint8_t* scan) const;

 private:
  std::vector<IioChannelPlacement> channels_;
  std::size_t scan_bytes_ = 0;
  std::size_t value_count_ = 0;
};

}  // namespace sweepbench::drivers
