// A PNG encoder for the report's scalogram picture (report.html carries it in a data: URI):
// 8-bit RGB, no interlace, the image data in stored (uncompressed) deflate blocks, so that no
// compression library is needed. The CRC-32 of the chunks is drivers/crc32.h's.
#pragma once

#include <cstddef>
#include <string>

namespace sweepbench::daemon {

// The PNG file of an image of width x height pixels. rgb: height rows of width * 3 bytes
// (R, G, B), top row first.
std::string encode_png_rgb(std::size_t width, std::size_t height, const std::string& rgb);

}  // namespace sweepbench::daemon
