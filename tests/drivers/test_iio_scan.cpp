#include <gtest/gtest.h>

#include <random>
#include <vector>

#include "drivers/iio_scan.h"
#include "tests/drivers/test_util.h"

namespace sweepbench::drivers {
namespace {

using ::testing::HasSubstr;
using testing::invalid_argument_message;

IioChannel channel(const char* name, std::uint32_t index, const char* type) {
  return IioChannel{name, index, parse_iio_scan_type(type)};
}

TEST(IioScanType, ParsesTheKernelForms) {
  const IioScanType s16 = parse_iio_scan_type("le:s16/16>>0");
  EXPECT_EQ(s16.byte_order, ByteOrder::little);
  EXPECT_TRUE(s16.is_signed);
  EXPECT_EQ(s16.real_bits, 16u);
  EXPECT_EQ(s16.storage_bits, 16u);
  EXPECT_EQ(s16.shift, 0u);
  EXPECT_EQ(s16.repeat, 1u);

  const IioScanType u12 = parse_iio_scan_type("be:u12/16>>4");
  EXPECT_EQ(u12.byte_order, ByteOrder::big);
  EXPECT_FALSE(u12.is_signed);
  EXPECT_EQ(u12.real_bits, 12u);
  EXPECT_EQ(u12.shift, 4u);

  const IioScanType ts = parse_iio_scan_type("le:s64/64>>0");
  EXPECT_EQ(ts.storage_bytes(), 8u);

  const IioScanType rep = parse_iio_scan_type("le:s16/16X2>>0");
  EXPECT_EQ(rep.repeat, 2u);
  EXPECT_EQ(rep.element_bytes(), 4u);

  // As read from sysfs, with the trailing newline.
  EXPECT_EQ(parse_iio_scan_type("le:s16/16>>0\n"), s16);
}

TEST(IioScanType, FormatRoundTrips) {
  for (const char* text : {"le:s16/16>>0", "be:u12/16>>4", "le:s64/64>>0", "le:s16/16X2>>0",
                           "be:s24/32>>8", "le:u1/8>>7", "be:u64/64X3>>0"}) {
    EXPECT_EQ(format_iio_scan_type(parse_iio_scan_type(text)), text);
  }
}

TEST(IioScanType, MalformedStringsAreRejectedQuotingTheString) {
  struct Case {
    const char* text;
    const char* expected;
  };
  const std::vector<Case> cases = {
      {"", "expected 'le:' or 'be:'"},
      {"xe:s16/16>>0", "expected 'le:' or 'be:'"},
      {"le:", "expected 's' or 'u'"},
      {"le:i16/16>>0", "expected 's' or 'u'"},
      {"le:s/16>>0", "expected a number for real bits"},
      {"le:s16-16>>0", "expected '/' after the real bits"},
      {"le:s16/16>0", "expected '>>' before the shift"},
      {"le:s16/16>>", "expected a number for shift"},
      {"le:s16/15>>0", "storage bits must be 8, 16, 32 or 64, got 15"},
      {"le:s17/16>>0", "real bits must be 1..16, got 17"},
      {"le:s0/16>>0", "real bits must be 1..16, got 0"},
      {"le:u12/16>>5", "shift 5 + real bits 12 exceed storage bits 16"},
      {"le:s16/16X0>>0", "repeat must be 1..1024, got 0"},
      {"le:s16/16X2000>>0", "repeat must be 1..1024, got 2000"},
      {"le:s16/16X>>0", "expected a number for repeat"},
      {"le:s16/16>>0 ", "unexpected characters after the shift"},
      {"le:s16/16>>0\n\n", "unexpected characters after the shift"},
      {"le:s+16/16>>0", "expected a number for real bits"},
      {"le:s99999/16>>0", "real bits is too large"},
      {"LE:s16/16>>0", "expected 'le:' or 'be:'"},
  };
  for (const Case& c : cases) {
    const std::string message =
        invalid_argument_message([&] { (void)parse_iio_scan_type(c.text); });
    EXPECT_THAT(message, HasSubstr(c.expected)) << "'" << c.text << "'";
    EXPECT_THAT(message, HasSubstr("iio scan type '")) << c.text;
  }
  // Control bytes are quoted escaped, not raw.
  EXPECT_THAT(invalid_argument_message([] { (void)parse_iio_scan_type(std::string("le\x01", 3)); }),
              HasSubstr("'le\\x01'"));
}

TEST(IioScanLayout, TimestampIsAlignedToEightBytes) {
  const IioScanLayout layout({channel("voltage0", 0, "le:s16/16>>0"),
                              channel("voltage1", 1, "le:s16/16>>0"),
                              channel("timestamp", 2, "le:s64/64>>0")});
  ASSERT_EQ(layout.channels().size(), 3u);
  EXPECT_EQ(layout.channels()[0].offset_bytes, 0u);
  EXPECT_EQ(layout.channels()[1].offset_bytes, 2u);
  EXPECT_EQ(layout.find("timestamp")->offset_bytes, 8u);
  EXPECT_EQ(layout.scan_bytes(), 16u);
  EXPECT_EQ(layout.value_count(), 3u);
}

TEST(IioScanLayout, SingleByteChannelAndTimestamp) {
  const IioScanLayout layout(
      {channel("timestamp", 1, "le:s64/64>>0"), channel("voltage0", 0, "le:u8/8>>0")});
  EXPECT_EQ(layout.channels()[0].channel.name, "voltage0");  // ordered by index
  EXPECT_EQ(layout.find("timestamp")->offset_bytes, 8u);
  EXPECT_EQ(layout.scan_bytes(), 16u);
}

TEST(IioScanLayout, ScanIsPaddedToTheLargestElement) {
  const IioScanLayout layout({channel("a", 0, "le:s32/32>>0"), channel("b", 1, "le:s16/16>>0")});
  EXPECT_EQ(layout.channels()[1].offset_bytes, 4u);
  EXPECT_EQ(layout.scan_bytes(), 8u);
  const IioScanLayout odd({channel("a", 0, "le:u8/8>>0"), channel("b", 3, "be:s16/16>>0"),
                           channel("c", 7, "le:u8/8>>0")});
  EXPECT_EQ(odd.channels()[1].offset_bytes, 2u);
  EXPECT_EQ(odd.channels()[2].offset_bytes, 4u);
  EXPECT_EQ(odd.scan_bytes(), 6u);
}

TEST(IioScanLayout, RepeatedElementsAlignToTheirWholeSize) {
  // As the kernel's iio_compute_scan_bytes: a s16X2 element is 4 bytes and 4-aligned.
  const IioScanLayout layout({channel("a", 0, "le:u8/8>>0"), channel("quat", 1, "le:s16/16X2>>0"),
                              channel("b", 2, "le:s16/16>>0")});
  EXPECT_EQ(layout.find("quat")->offset_bytes, 4u);
  EXPECT_EQ(layout.find("quat")->first_value, 1u);
  EXPECT_EQ(layout.find("b")->offset_bytes, 8u);
  EXPECT_EQ(layout.find("b")->first_value, 3u);
  EXPECT_EQ(layout.value_count(), 4u);
  EXPECT_EQ(layout.scan_bytes(), 12u);
}

TEST(IioScanLayout, RejectsEmptyAndDuplicateIndices) {
  EXPECT_THAT(invalid_argument_message([] { IioScanLayout layout({}); }),
              HasSubstr("no enabled channels"));
  EXPECT_THAT(invalid_argument_message([] {
                IioScanLayout layout({channel("voltage0", 4, "le:s16/16>>0"),
                                      channel("voltage1", 4, "le:s16/16>>0")});
              }),
              HasSubstr("channels 'voltage0' and 'voltage1' share scan index 4"));
  IioChannel bad{"x", 0, {}};
  bad.type.storage_bits = 12;
  EXPECT_THAT(invalid_argument_message([&] { IioScanLayout layout({bad}); }),
              HasSubstr("channel 'x': invalid type"));
}

TEST(IioScanDecode, ShiftsMasksAndSignExtends) {
  const IioScanLayout layout({channel("u12be", 0, "be:u12/16>>4"),
                              channel("s12le", 1, "le:s12/16>>4"),
                              channel("s16", 2, "le:s16/16>>0"), channel("s14", 3, "le:s14/16>>2"),
                              channel("ts", 4, "le:s64/64>>0")});
  ASSERT_EQ(layout.scan_bytes(), 16u);
  const std::uint8_t scan[16] = {
      0xAB, 0xC5,  // be 0xABC5 >> 4 = 0xABC
      0xF0, 0xFF,  // le 0xFFF0 >> 4 = 0xFFF -> s12 -1
      0xFF, 0xFF,  // -1
      0x03, 0x80,  // le 0x8003 >> 2 = 0x2000 -> s14 -8192 (low two bits ignored)
      0xCB, 0x04, 0xFB, 0x71, 0x1F, 0x01, 0x00, 0x00};  // 1234567890123
  std::int64_t values[5] = {};
  layout.decode(scan, values);
  EXPECT_EQ(values[0], 0xABC);
  EXPECT_EQ(values[1], -1);
  EXPECT_EQ(values[2], -1);
  EXPECT_EQ(values[3], -8192);
  EXPECT_EQ(values[4], 1234567890123);
}

TEST(IioScanDecode, UpperPaddingBitsAreMaskedForUnsigned) {
  const IioScanLayout layout({channel("u10", 0, "le:u10/16>>0")});
  const std::uint8_t scan[2] = {0xFF, 0xFF};
  std::int64_t value = 0;
  layout.decode(scan, &value);
  EXPECT_EQ(value, 1023);
}

TEST(IioScanEncode, RoundTripsRandomValuesThroughEveryForm) {
  const IioScanLayout layout({channel("a", 0, "be:u12/16>>4"), channel("b", 1, "le:s24/32>>8"),
                              channel("c", 2, "le:s16/16X3>>0"), channel("d", 3, "be:u8/8>>0"),
                              channel("e", 4, "be:s64/64>>0"), channel("f", 5, "le:s5/8>>3")});
  std::mt19937_64 rng(5);
  std::vector<std::uint8_t> scan(layout.scan_bytes());
  for (int trial = 0; trial < 1000; ++trial) {
    std::vector<std::int64_t> in(layout.value_count());
    for (const IioChannelPlacement& p : layout.channels()) {
      const IioScanType& t = p.channel.type;
      for (unsigned r = 0; r < t.repeat; ++r) {
        std::int64_t v = static_cast<std::int64_t>(rng());
        if (t.real_bits < 64) {
          const std::uint64_t mask = (std::uint64_t{1} << t.real_bits) - 1;
          v = static_cast<std::int64_t>(static_cast<std::uint64_t>(v) & mask);
          if (t.is_signed) v -= static_cast<std::int64_t>(std::uint64_t{1} << (t.real_bits - 1));
        }
        in[p.first_value + r] = v;
      }
    }
    layout.encode(in.data(), scan.data());
    std::vector<std::int64_t> out(layout.value_count());
    layout.decode(scan.data(), out.data());
    ASSERT_EQ(out, in) << "trial " << trial;
  }
}

TEST(IioScanEncode, ValuesThatDoNotFitAreRejectedNamingTheChannel) {
  const IioScanLayout layout({channel("voltage0", 0, "le:s12/16>>4")});
  std::uint8_t scan[2];
  const std::int64_t too_big = 2048;
  try {
    layout.encode(&too_big, scan);
    FAIL() << "no throw";
  } catch (const std::out_of_range& e) {
    EXPECT_THAT(e.what(),
                HasSubstr("iio channel 'voltage0': value 2048 does not fit le:s12/16>>4"));
  }
  const std::int64_t lowest = -2048;
  EXPECT_NO_THROW(layout.encode(&lowest, scan));
  EXPECT_EQ(scan[0], 0x00);
  EXPECT_EQ(scan[1], 0x80);
}

}  // namespace
}  // namespace sweepbench::drivers
