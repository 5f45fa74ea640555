// CRC-32/ISO-HDLC (the IEEE 802.3 / zlib / PNG CRC): poly 0x04C11DB7 reflected (0xEDB88320),
// init 0xFFFFFFFF, input and output reflected, xorout 0xFFFFFFFF. Check value:
// crc32_ieee("123456789") == 0xCBF43926. Used by the run directory's stream blocks
// (daemon/record/recorder.h) and the report's PNG chunks. Table driven; the table is built at compile
// time.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

namespace sweepbench::drivers {

// CRC over `size` bytes. Start with crc = 0; pass a previous result to continue over split
// buffers: crc(a+b) == crc32_ieee(b, nb, crc32_ieee(a, na)) (init and xorout are applied inside).
std::uint32_t crc32_ieee(const std::uint8_t* data, std::size_t size,
                         std::uint32_t crc = 0) noexcept;

inline std::uint32_t crc32_ieee(std::span<const std::uint8_t> bytes,
                                std::uint32_t crc = 0) noexcept {
  return crc32_ieee(bytes.data(), bytes.size(), crc);
}

}  // namespace sweepbench::drivers
