// Register map JSON loader on arbitrary text, then the value codec on arbitrary registers.
// Input: JSON text. Loading must either succeed or throw std::invalid_argument (nothing else);
// a loaded map's points must not overlap; decode -> encode must give the registers back for
// unscaled integer points and non-NaN f32 points.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <vector>

#include "drivers/register_map.h"

namespace {

using namespace sweepbench::drivers;

#define FUZZ_CHECK(cond)       \
  do {                         \
    if (!(cond)) std::abort(); \
  } while (0)

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const nlohmann::json json =
      nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (json.is_discarded()) return 0;
  try {
    const RegisterMap map = RegisterMap::from_json(json);
    FUZZ_CHECK(!map.points().empty());
    std::vector<std::uint8_t> used[2] = {std::vector<std::uint8_t>(65536),
                                         std::vector<std::uint8_t>(65536)};
    std::uint16_t regs[2];
    std::uint32_t mix = static_cast<std::uint32_t>(size) * 2654435761u;
    for (const RegisterPoint& p : map.points()) {
      FUZZ_CHECK(map.find(p.name) == &p);
      for (std::size_t w = 0; w < p.words(); ++w) {
        auto& slot = used[static_cast<int>(p.table)][p.address + w];
        FUZZ_CHECK(slot == 0);
        slot = 1;
      }
      for (int trial = 0; trial < 4; ++trial) {
        mix = mix * 1664525u + 1013904223u;
        regs[0] = static_cast<std::uint16_t>(mix >> 16);
        regs[1] = static_cast<std::uint16_t>(mix);
        const double value = decode(p, regs);
        const bool exact =
            p.type == RegisterType::f32 ? !std::isnan(value) && p.scale == 1.0 : p.scale == 1.0;
        if (!exact) {
          try {
            (void)encode(p, value);
          } catch (const std::out_of_range&) {
          }
          continue;
        }
        const std::vector<std::uint16_t> back = encode(p, value);
        FUZZ_CHECK(back.size() == p.words());
        FUZZ_CHECK(std::memcmp(back.data(), regs, back.size() * sizeof regs[0]) == 0);
      }
    }
    try {
      require_vibration_table_points(map);
    } catch (const std::invalid_argument&) {
    }
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
