// IIO scan type strings and scan decoding.
// Input: up to 8 newline-separated type strings, then a NUL, then scan bytes. Each string is
// parsed (errors are fine); parse(format(t)) must equal t. The parsed types, with scan indices
// taken from the scan bytes' first byte (so duplicates happen), form a layout; each whole scan
// is decoded, re-encoded and decoded again, which must give the same values.
#include <cstdint>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "drivers/iio_scan.h"

namespace {

using namespace sweepbench::drivers;

#define FUZZ_CHECK(cond)       \
  do {                         \
    if (!(cond)) std::abort(); \
  } while (0)

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view input(reinterpret_cast<const char*>(data), size);
  const std::size_t nul = input.find('\0');
  const std::string_view text = input.substr(0, nul);
  const std::string_view scans =
      nul == std::string_view::npos ? std::string_view{} : input.substr(nul + 1);
  std::vector<IioChannel> channels;
  std::size_t start = 0;
  while (start <= text.size() && channels.size() < 8) {
    std::size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    const std::string_view line = text.substr(start, end - start);
    try {
      const IioScanType type = parse_iio_scan_type(line);
      FUZZ_CHECK(parse_iio_scan_type(format_iio_scan_type(type)) == type);
      const std::uint32_t index =
          scans.empty() ? static_cast<std::uint32_t>(channels.size())
                        : static_cast<std::uint32_t>(static_cast<unsigned char>(scans[0]) >>
                                                     (channels.size() % 8)) %
                              8;
      channels.push_back(IioChannel{"ch" + std::to_string(channels.size()), index, type});
    } catch (const std::invalid_argument&) {
    }
    start = end + 1;
  }
  if (channels.empty()) return 0;
  try {
    const IioScanLayout layout(channels);
    FUZZ_CHECK(layout.scan_bytes() > 0);
    for (const IioChannelPlacement& p : layout.channels()) {
      FUZZ_CHECK(p.offset_bytes + p.channel.type.element_bytes() <= layout.scan_bytes());
      FUZZ_CHECK(p.offset_bytes % p.channel.type.storage_bytes() == 0);
    }
    std::vector<std::int64_t> values(layout.value_count());
    std::vector<std::int64_t> again(layout.value_count());
    std::vector<std::uint8_t> scan(layout.scan_bytes());
    const auto* bytes = reinterpret_cast<const std::uint8_t*>(scans.data());
    for (std::size_t pos = 0; pos + layout.scan_bytes() <= scans.size();
         pos += layout.scan_bytes()) {
      layout.decode(bytes + pos, values.data());
      layout.encode(values.data(), scan.data());  // decoded values always fit
      layout.decode(scan.data(), again.data());
      FUZZ_CHECK(values == again);
    }
  } catch (const std::invalid_argument&) {
    // duplicate scan index: expected for some inputs
  }
  return 0;
}
