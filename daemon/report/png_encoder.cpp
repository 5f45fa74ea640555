#include "daemon/report/png_encoder.h"

#include <algorithm>
#include <cstdint>

#include "drivers/crc32.h"

namespace sweepbench::daemon {

namespace {

void put_u32_be(std::string& out, std::uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) out += static_cast<char>((v >> shift) & 0xFF);
}

void png_chunk(std::string& out, const char* type, const std::string& data) {
  put_u32_be(out, static_cast<std::uint32_t>(data.size()));
  std::string body = std::string(type, 4) + data;
  out += body;
  put_u32_be(out,
             drivers::crc32_ieee(reinterpret_cast<const std::uint8_t*>(body.data()), body.size()));
}

// The zlib stream of raw: deflate in stored blocks of at most 64 KiB - 1, then the Adler-32.
std::string zlib_stored(const std::string& raw) {
  std::string z = "\x78\x01";  // zlib: deflate, 32 KiB window, no dictionary
  constexpr std::size_t kStoredMax = 65535;
  for (std::size_t pos = 0; pos < raw.size(); pos += kStoredMax) {
    const std::size_t n = std::min(kStoredMax, raw.size() - pos);
    z += static_cast<char>(pos + n >= raw.size() ? 1 : 0);  // BFINAL, BTYPE = 00 (stored)
    z += static_cast<char>(n & 0xFF);
    z += static_cast<char>(n >> 8);
    z += static_cast<char>(~n & 0xFF);
    z += static_cast<char>((~n >> 8) & 0xFF);
    z.append(raw, pos, n);
  }
  std::uint32_t a = 1, b = 0;  // Adler-32 of the uncompressed data
  for (unsigned char c : raw) {
    a = (a + c) % 65521;
    b = (b + a) % 65521;
  }
  put_u32_be(z, (b << 16) | a);
  return z;
}

}  // namespace

std::string encode_png_rgb(std::size_t width, std::size_t height, const std::string& rgb) {
  std::string raw;  // each scanline: filter type 0, then the row
  raw.reserve(height * (1 + 3 * width));
  for (std::size_t y = 0; y < height; ++y) {
    raw += '\0';
    raw.append(rgb, y * 3 * width, 3 * width);
  }
  std::string ihdr;
  put_u32_be(ihdr, static_cast<std::uint32_t>(width));
  put_u32_be(ihdr, static_cast<std::uint32_t>(height));
  ihdr += std::string("\x08\x02\x00\x00\x00", 5);  // 8 bits, RGB, deflate, filter 0, no interlace
  std::string png = "\x89PNG\r\n\x1a\n";
  png_chunk(png, "IHDR", ihdr);
  png_chunk(png, "IDAT", zlib_stored(raw));
  png_chunk(png, "IEND", "");
  return png;
}

}  // namespace sweepbench::daemon
