// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no input/output reflection, xorout 0x0000.
// Check value: crc16_ccitt_false("123456789") == 0x29B1. Used by the default serial IMU frame
// (DESIGN.md). Table driven; the table is built at compile time.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

namespace sweepbench::drivers {

inline constexpr std::uint16_t kCrc16CcittFalseInit = 0xFFFF;

// CRC over `size` bytes. Pass a previous result as `crc` to continue over split buffers:
// crc(a+b) == crc16_ccitt_false(b, nb, crc16_ccitt_false(a, na)).
std::uint16_t crc16_ccitt_false(const std::uint8_t* data, std::size_t size,
                                std::uint16_t crc = kCrc16CcittFalseInit) noexcept;

inline std::uint16_t crc16_ccitt_false(std::span<const std::uint8_t> bytes,
                                       std::uint16_t crc = kCrc16CcittFalseInit) noexcept {
  return crc16_ccitt_false(bytes.data(), bytes.size(), crc);
}

}  // namespace sweepbench::drivers
