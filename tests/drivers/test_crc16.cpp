#include <gtest/gtest.h>

#include <random>
#include <string_view>
#include <vector>

#include "drivers/crc16.h"

namespace sweepbench::drivers {
namespace {

// Straight from the definition, bit by bit, to check the table-driven version against.
std::uint16_t bitwise_crc(const std::vector<std::uint8_t>& bytes) {
  std::uint16_t crc = 0xFFFF;
  for (std::uint8_t b : bytes) {
    for (int bit = 7; bit >= 0; --bit) {
      const bool in = ((b >> bit) & 1) != 0;
      const bool top = (crc & 0x8000) != 0;
      crc = static_cast<std::uint16_t>(crc << 1);
      if (in != top) crc ^= 0x1021;
    }
  }
  return crc;
}

TEST(Crc16CcittFalse, CheckValueOf123456789Is29B1) {
  constexpr std::string_view text = "123456789";
  const auto* bytes = reinterpret_cast<const std::uint8_t*>(text.data());
  EXPECT_EQ(crc16_ccitt_false(bytes, text.size()), 0x29B1);
}

TEST(Crc16CcittFalse, EmptyInputIsTheInitValue) {
  EXPECT_EQ(crc16_ccitt_false(nullptr, 0), 0xFFFF);
}

TEST(Crc16CcittFalse, MatchesBitwiseDefinitionOnRandomData) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<std::uint8_t> bytes(rng() % 64);
    for (auto& b : bytes) b = static_cast<std::uint8_t>(rng());
    EXPECT_EQ(crc16_ccitt_false(bytes), bitwise_crc(bytes)) << "trial " << trial;
  }
}

TEST(Crc16CcittFalse, ContinuesAcrossSplitBuffers) {
  const std::vector<std::uint8_t> bytes = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10};
  const std::uint16_t whole = crc16_ccitt_false(bytes);
  const std::uint16_t first = crc16_ccitt_false(bytes.data(), 4);
  EXPECT_EQ(crc16_ccitt_false(bytes.data() + 4, 6, first), whole);
}

}  // namespace
}  // namespace sweepbench::drivers
