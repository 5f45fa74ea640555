// Byte-order primitives shared by the wire codecs (serial frames, CAN signals, IIO scans).
// Explicit shifts rather than memcpy + bswap: the codecs read fields of 1..8 bytes at any
// offset, and this is both endian-independent of the host and free of alignment traps.
#pragma once

#include <cstddef>
#include <cstdint>

namespace sweepbench::drivers {

enum class ByteOrder : std::uint8_t { little, big };

// Reads `size` (1..8) bytes as an unsigned integer in the given byte order.
inline std::uint64_t load_uint(const std::uint8_t* bytes, std::size_t size,
                               ByteOrder order) noexcept {
  std::uint64_t value = 0;
  for (std::size_t i = 0; i < size; ++i) {
    const std::size_t k = order == ByteOrder::little ? size - 1 - i : i;
    value = (value << 8) | bytes[k];
  }
  return value;
}

// Writes the low `size` (1..8) bytes of `value` in the given byte order.
inline void store_uint(std::uint8_t* bytes, std::size_t size, std::uint64_t value,
                       ByteOrder order) noexcept {
  for (std::size_t i = 0; i < size; ++i) {
    const std::size_t k = order == ByteOrder::little ? i : size - 1 - i;
    bytes[k] = static_cast<std::uint8_t>(value & 0xFFu);
    value >>= 8;
  }
}

// Interprets the low `bits` (1..64) bits of `value` as two's complement.
inline std::int64_t sign_extend(std::uint64_t value, unsigned bits) noexcept {
  if (bits >= 64) return static_cast<std::int64_t>(value);
  const std::uint64_t mask = (std::uint64_t{1} << bits) - 1;
  const std::uint64_t sign = std::uint64_t{1} << (bits - 1);
  value &= mask;
  return static_cast<std::int64_t>((value ^ sign) - sign);
}

inline const char* to_string(ByteOrder order) noexcept {
  return order == ByteOrder::little ? "little" : "big";
}

}  // namespace sweepbench::drivers
