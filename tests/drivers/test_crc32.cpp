#include <gtest/gtest.h>

#include <random>
#include <string_view>
#include <vector>

#include "drivers/crc32.h"

namespace sweepbench::drivers {
namespace {

// Straight from the definition, bit by bit (reflected), to check the table-driven version.
std::uint32_t bitwise_crc(const std::vector<std::uint8_t>& bytes) {
  std::uint32_t crc = 0xFFFFFFFFu;
  for (std::uint8_t b : bytes) {
    crc ^= b;
    for (int bit = 0; bit < 8; ++bit) crc = (crc & 1u) ? (crc >> 1) ^ 0xEDB88320u : crc >> 1;
  }
  return ~crc;
}

TEST(Crc32Ieee, CheckValueOf123456789IsCBF43926) {
  constexpr std::string_view text = "123456789";
  const auto* bytes = reinterpret_cast<const std::uint8_t*>(text.data());
  EXPECT_EQ(crc32_ieee(bytes, text.size()), 0xCBF43926u);
}

TEST(Crc32Ieee, EmptyInputIsZero) {
  EXPECT_EQ(crc32_ieee(nullptr, 0), 0u);
}

TEST(Crc32Ieee, MatchesBitwiseDefinitionOnRandomData) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<std::uint8_t> bytes(rng() % 64);
    for (auto& b : bytes) b = static_cast<std::uint8_t>(rng());
    EXPECT_EQ(crc32_ieee(bytes), bitwise_crc(bytes)) << "trial " << trial;
  }
}

TEST(Crc32Ieee, ContinuesAcrossSplitBuffers) {
  constexpr std::string_view text = "123456789";
  const auto* bytes = reinterpret_cast<const std::uint8_t*>(text.data());
  EXPECT_EQ(crc32_ieee(bytes + 5, 4, crc32_ieee(bytes, 5)), 0xCBF43926u);
}

}  // namespace
}  // namespace sweepbench::drivers
