#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>
#include <nlohmann/json.hpp>
#include <random>
#include <vector>

#include "drivers/imu_frame_codec.h"
#include "tests/drivers/test_util.h"

namespace sweepbench::drivers {
namespace {

using ::testing::HasSubstr;
using testing::invalid_argument_message;
using testing::source_path;
using Json = nlohmann::json;

ImuFrameFields fields(std::uint32_t counter, double x, double y, double z,
                      std::uint8_t status = 0) {
  ImuFrameFields f;
  f.counter = counter;
  f.rate_dps[0] = x;
  f.rate_dps[1] = y;
  f.rate_dps[2] = z;
  f.status = status;
  return f;
}

// Decodes `bytes` in one push and returns what came out.
std::vector<DecodedImuSample> decode_all(ImuFrameDecoder& decoder,
                                         const std::vector<std::uint8_t>& bytes) {
  std::vector<DecodedImuSample> out;
  decoder.push(bytes.data(), bytes.size(), [&](const DecodedImuSample& s) { out.push_back(s); });
  return out;
}

void append(std::vector<std::uint8_t>& stream, const std::vector<std::uint8_t>& bytes) {
  stream.insert(stream.end(), bytes.begin(), bytes.end());
}

void expect_accounting_identity(const ImuFrameDecoder& d) {
  const ImuDecoderStats& s = d.stats();
  EXPECT_EQ(s.bytes_in,
            s.frames_ok * d.layout().frame_bytes() + s.garbage_bytes + d.pending_bytes());
}

std::uint16_t bitwise_crc(const std::uint8_t* data, std::size_t size) {
  std::uint16_t crc = 0xFFFF;
  for (std::size_t i = 0; i < size; ++i) {
    crc ^= static_cast<std::uint16_t>(data[i] << 8);
    for (int b = 0; b < 8; ++b) {
      crc = static_cast<std::uint16_t>(crc & 0x8000 ? (crc << 1) ^ 0x1021 : crc << 1);
    }
  }
  return crc;
}

TEST(ImuFrameLayout, ShippedDefaultFileEqualsBuiltInDefault) {
  const ImuFrameLayout file = ImuFrameLayout::load(source_path("config/imus/default-serial.json"));
  const ImuFrameLayout builtin = ImuFrameLayout::default_serial();
  EXPECT_EQ(file.name(), builtin.name());
  EXPECT_EQ(file.frame_bytes(), builtin.frame_bytes());
  EXPECT_EQ(file.sync(), builtin.sync());
  ASSERT_EQ(file.fields().size(), builtin.fields().size());
  for (std::size_t i = 0; i < file.fields().size(); ++i) {
    EXPECT_EQ(file.fields()[i].role, builtin.fields()[i].role);
    EXPECT_EQ(file.fields()[i].type, builtin.fields()[i].type);
    EXPECT_EQ(file.fields()[i].offset, builtin.fields()[i].offset);
    EXPECT_EQ(file.fields()[i].byte_order, builtin.fields()[i].byte_order);
    EXPECT_EQ(file.fields()[i].scale_dps_per_lsb, builtin.fields()[i].scale_dps_per_lsb);
  }
  EXPECT_EQ(file.crc_offset(), builtin.crc_offset());
  EXPECT_EQ(file.crc_cover_offset(), builtin.crc_cover_offset());
  EXPECT_EQ(file.crc_cover_bytes(), builtin.crc_cover_bytes());
}

TEST(ImuFrameLayout, DefaultIsTheDesignFrame) {
  const ImuFrameLayout l = ImuFrameLayout::default_serial();
  EXPECT_EQ(l.frame_bytes(), 20u);
  EXPECT_EQ(l.sync(), (std::vector<std::uint8_t>{0xAA, 0x55}));
  ASSERT_TRUE(l.has_length());
  EXPECT_EQ(l.length_offset(), 2u);
  EXPECT_EQ(l.length_value(), 15);
  ASSERT_NE(l.field(ImuFieldRole::counter), nullptr);
  EXPECT_EQ(l.field(ImuFieldRole::counter)->type, ImuFieldType::u16);
  EXPECT_EQ(l.field(ImuFieldRole::rate_z)->offset, 13u);
  EXPECT_EQ(l.field(ImuFieldRole::rate_y)->scale_dps_per_lsb, 1e-6);
  EXPECT_EQ(l.crc_kind(), ImuCrcKind::crc16_ccitt_false);
  EXPECT_EQ(l.crc_offset(), 18u);
}

TEST(ImuFrameEncode, DefaultFrameHasTheDocumentedBytes) {
  const auto frame =
      encode(ImuFrameLayout::default_serial(), fields(0x1234, 1.0, -2.5, 0.000001, 0x80));
  const std::vector<std::uint8_t> head = {0xAA, 0x55, 0x0F, 0x34, 0x12,
                                          0x40, 0x42, 0x0F, 0x00,  // 1000000
                                          0x60, 0xDA, 0xD9, 0xFF,  // -2500000
                                          0x01, 0x00, 0x00, 0x00,  // 1
                                          0x80};
  ASSERT_EQ(frame.size(), 20u);
  EXPECT_EQ(std::vector<std::uint8_t>(frame.begin(), frame.begin() + 18), head);
  const std::uint16_t crc = bitwise_crc(frame.data() + 2, 16);
  EXPECT_EQ(frame[18], crc & 0xFF);
  EXPECT_EQ(frame[19], crc >> 8);
}

TEST(ImuFrameEncode, RatesSaturateAtTheFieldRangeAndNanEncodesZero) {
  const auto frame =
      encode(ImuFrameLayout::default_serial(), fields(0, 1e9, -1e9, std::nan(""), 0));
  const auto decoded = reference_decode(frame.data());
  ASSERT_TRUE(decoded.has_value());
  EXPECT_DOUBLE_EQ(decoded->rate_dps[0], 2147483647 * 1e-6);
  EXPECT_DOUBLE_EQ(decoded->rate_dps[1], -2147483648.0 * 1e-6);
  EXPECT_EQ(decoded->rate_dps[2], 0.0);
}

TEST(ImuFrameEncode, CounterIsTakenModuloItsWidth) {
  const auto frame = encode(ImuFrameLayout::default_serial(), fields(0x12345, 0, 0, 0));
  EXPECT_EQ(reference_decode(frame.data())->counter, 0x2345u);
}

TEST(ImuFrameDecoder, RoundTripsRandomFramesAndAgreesWithReferenceDecode) {
  const ImuFrameLayout layout = ImuFrameLayout::default_serial();
  ImuFrameDecoder decoder(layout);
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> rate(-2000.0, 2000.0);
  for (std::uint32_t i = 0; i < 2000; ++i) {
    const ImuFrameFields in =
        fields(i, rate(rng), rate(rng), rate(rng), static_cast<std::uint8_t>(rng()));
    const auto frame = encode(layout, in);
    const auto ref = reference_decode(frame.data());
    ASSERT_TRUE(ref.has_value());
    const auto out = decode_all(decoder, frame);
    ASSERT_EQ(out.size(), 1u) << "frame " << i;
    const DecodedImuSample& s = out[0];
    EXPECT_EQ(s.wire.counter, i);
    EXPECT_EQ(s.counter_unwrapped, i);
    EXPECT_EQ(s.wire.status, in.status);
    for (int a = 0; a < 3; ++a) {
      EXPECT_NEAR(s.wire.rate_dps[a], in.rate_dps[a], 0.5e-6 + 1e-12);
      EXPECT_EQ(s.wire.rate_dps[a], ref->rate_dps[a]);
    }
    EXPECT_EQ(ref->counter, s.wire.counter);
    EXPECT_EQ(ref->status, s.wire.status);
  }
  EXPECT_EQ(decoder.stats().frames_ok, 2000u);
  EXPECT_EQ(decoder.stats().garbage_bytes, 0u);
  EXPECT_EQ(decoder.stats().lost_samples, 0u);
}

TEST(ImuFrameDecoder, AnyChunkingGivesTheSameFrames) {
  const ImuFrameLayout layout = ImuFrameLayout::default_serial();
  std::vector<std::uint8_t> stream;
  for (std::uint32_t i = 0; i < 500; ++i) append(stream, encode(layout, fields(i, i, -1.0 * i, 3)));
  std::mt19937 rng(2);
  for (int trial = 0; trial < 20; ++trial) {
    ImuFrameDecoder decoder(layout);
    std::vector<std::uint32_t> counters;
    std::size_t pos = 0;
    while (pos < stream.size()) {
      const std::size_t chunk = std::min<std::size_t>(1 + rng() % 47, stream.size() - pos);
      decoder.push(stream.data() + pos, chunk,
                   [&](const DecodedImuSample& s) { counters.push_back(s.wire.counter); });
      pos += chunk;
    }
    ASSERT_EQ(counters.size(), 500u);
    for (std::uint32_t i = 0; i < 500; ++i) EXPECT_EQ(counters[i], i);
    EXPECT_EQ(decoder.stats().garbage_bytes, 0u);
  }
}

TEST(ImuFrameDecoder, ResynchronisesAfterGarbageAndCountsEveryGarbageByte) {
  const ImuFrameLayout layout = ImuFrameLayout::default_serial();
  // Garbage that looks like frame starts: lone sync bytes, sync + wrong length, sync + length.
  const std::vector<std::vector<std::uint8_t>> junk = {
      {0x00, 0x13, 0x37},
      {0xAA},
      {0xAA, 0xAA, 0x55},
      {0xAA, 0x55, 0x07, 0x01},
      {0x55, 0xAA, 0x55, 0x0F, 0x01, 0x02},
      {0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF}};
  std::vector<std::uint8_t> stream;
  std::size_t junk_bytes = 0;
  for (std::uint32_t i = 0; i < 60; ++i) {
    const auto& j = junk[i % junk.size()];
    append(stream, j);
    junk_bytes += j.size();
    append(stream, encode(layout, fields(i, 0.5, 0.25, -0.125)));
  }
  ImuFrameDecoder decoder(layout);
  const auto out = decode_all(decoder, stream);
  ASSERT_EQ(out.size(), 60u);
  for (std::uint32_t i = 0; i < 60; ++i) EXPECT_EQ(out[i].wire.counter, i);
  EXPECT_EQ(decoder.stats().garbage_bytes, junk_bytes);
  EXPECT_EQ(decoder.stats().lost_samples, 0u);
  EXPECT_GT(decoder.stats().bad_length, 0u);  // "AA 55 07" was a candidate with a bad length
  expect_accounting_identity(decoder);
}

TEST(ImuFrameDecoder, CountsBadCrcAndTheSampleItLost) {
  const ImuFrameLayout layout = ImuFrameLayout::default_serial();
  std::vector<std::uint8_t> stream;
  for (std::uint32_t i = 0; i < 10; ++i) {
    auto frame = encode(layout, fields(i, 1, 2, 3));
    if (i == 4) frame[7] ^= 0x01;  // a flipped bit in rate_x
    append(stream, frame);
  }
  ImuFrameDecoder decoder(layout);
  const auto out = decode_all(decoder, stream);
  ASSERT_EQ(out.size(), 9u);
  EXPECT_EQ(decoder.stats().bad_crc, 1u);
  EXPECT_EQ(decoder.stats().lost_samples, 1u);
  EXPECT_EQ(decoder.stats().garbage_bytes, 20u);
  EXPECT_EQ(out[4].wire.counter, 5u);
  EXPECT_EQ(out[4].lost_before, 1u);
  expect_accounting_identity(decoder);
}

TEST(ImuFrameDecoder, CountsBadLength) {
  const ImuFrameLayout layout = ImuFrameLayout::default_serial();
  auto bad = encode(layout, fields(0, 1, 2, 3));
  bad[2] = 14;
  std::vector<std::uint8_t> stream = bad;
  append(stream, encode(layout, fields(1, 1, 2, 3)));
  ImuFrameDecoder decoder(layout);
  const auto out = decode_all(decoder, stream);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].wire.counter, 1u);
  EXPECT_EQ(decoder.stats().bad_length, 1u);
  EXPECT_EQ(decoder.stats().bad_crc, 0u);
  EXPECT_EQ(decoder.stats().garbage_bytes, 20u);
}

TEST(ImuFrameDecoder, FindsAFrameThatStartsInsideATruncatedOne) {
  // A frame cut short (bytes lost on the line) followed by a whole frame: the CRC check of the
  // 20-byte candidate fails, and the real frame is found inside it.
  const ImuFrameLayout layout = ImuFrameLayout::default_serial();
  auto cut = encode(layout, fields(7, 1, 2, 3));
  cut.resize(11);
  std::vector<std::uint8_t> stream = cut;
  append(stream, encode(layout, fields(8, 4, 5, 6)));
  ImuFrameDecoder decoder(layout);
  const auto out = decode_all(decoder, stream);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].wire.counter, 8u);
  EXPECT_DOUBLE_EQ(out[0].wire.rate_dps[2], 6.0);
  EXPECT_EQ(decoder.stats().bad_crc, 1u);
  EXPECT_EQ(decoder.stats().garbage_bytes, 11u);
  expect_accounting_identity(decoder);
}

std::vector<DecodedImuSample> decode_counters(const std::vector<std::uint32_t>& counters,
                                              ImuFrameDecoder& decoder) {
  std::vector<std::uint8_t> stream;
  for (std::uint32_t c : counters) append(stream, encode(decoder.layout(), fields(c, 0, 0, 0)));
  return decode_all(decoder, stream);
}

TEST(ImuFrameDecoder, CounterWrapIsNotALoss) {
  ImuFrameDecoder decoder(ImuFrameLayout::default_serial());
  const auto out = decode_counters({65534, 65535, 0, 1}, decoder);
  ASSERT_EQ(out.size(), 4u);
  EXPECT_EQ(decoder.stats().lost_samples, 0u);
  EXPECT_EQ(decoder.stats().counter_resets, 0u);
  EXPECT_EQ(out[2].counter_unwrapped, 65536u);
  EXPECT_EQ(out[3].counter_unwrapped, 65537u);
  EXPECT_EQ(out[3].wire.counter, 1u);
}

TEST(ImuFrameDecoder, GapsAcrossTheWrapAreCounted) {
  ImuFrameDecoder decoder(ImuFrameLayout::default_serial());
  const auto out = decode_counters({65533, 65535, 2, 3, 10}, decoder);
  ASSERT_EQ(out.size(), 5u);
  EXPECT_EQ(out[1].lost_before, 1u);
  EXPECT_EQ(out[2].lost_before, 2u);  // 0 and 1 missing
  EXPECT_EQ(out[4].lost_before, 6u);
  EXPECT_EQ(decoder.stats().lost_samples, 9u);
  EXPECT_EQ(out[4].counter_unwrapped, 65536u + 10u);
}

TEST(ImuFrameDecoder, BackwardJumpIsACounterResetAndUnwrappedStaysIncreasing) {
  ImuFrameDecoder decoder(ImuFrameLayout::default_serial());
  const auto out = decode_counters({1000, 1001, 5, 6}, decoder);
  ASSERT_EQ(out.size(), 4u);
  EXPECT_EQ(decoder.stats().counter_resets, 1u);
  EXPECT_EQ(decoder.stats().lost_samples, 0u);
  EXPECT_TRUE(out[2].counter_reset);
  EXPECT_FALSE(out[3].counter_reset);
  EXPECT_EQ(out[2].counter_unwrapped, 1002u);
  EXPECT_EQ(out[3].counter_unwrapped, 1003u);
}

TEST(ImuFrameDecoder, RepeatedCounterIsCountedAndNotEmitted) {
  ImuFrameDecoder decoder(ImuFrameLayout::default_serial());
  const auto out = decode_counters({3, 4, 4, 5}, decoder);
  ASSERT_EQ(out.size(), 3u);
  EXPECT_EQ(decoder.stats().repeated_counters, 1u);
  EXPECT_EQ(decoder.stats().frames_ok, 4u);
  EXPECT_EQ(out[2].wire.counter, 5u);
}

TEST(ImuFrameDecoder, ResetForgetsPendingBytesAndCounterHistory) {
  const ImuFrameLayout layout = ImuFrameLayout::default_serial();
  ImuFrameDecoder decoder(layout);
  auto frame = encode(layout, fields(100, 0, 0, 0));
  decoder.push(frame.data(), frame.size(), [](const DecodedImuSample&) {});
  decoder.push(frame.data(), 7, [](const DecodedImuSample&) {});
  EXPECT_EQ(decoder.pending_bytes(), 7u);
  decoder.reset();
  EXPECT_EQ(decoder.pending_bytes(), 0u);
  expect_accounting_identity(decoder);
  const auto out = decode_counters({5}, decoder);  // would be a reset without reset()
  ASSERT_EQ(out.size(), 1u);
  EXPECT_FALSE(out[0].counter_reset);
  EXPECT_EQ(decoder.stats().counter_resets, 0u);
}

Json custom_layout() {
  // Big-endian f32 rates in rad/s, no length byte, no counter, 1-byte sync.
  return Json::parse(R"({
    "name": "custom", "frame_bytes": 16, "byte_order": "big", "sync": [126],
    "fields": [
      {"name": "rate_x", "type": "f32", "offset": 1, "scale": 1.0, "unit": "rad/s"},
      {"name": "rate_y", "type": "i16", "offset": 5, "scale": 0.01, "byte_order": "little"},
      {"name": "rate_z", "type": "u32", "offset": 7, "scale": 0.001},
      {"name": "status", "type": "u8", "offset": 11}
    ],
    "crc": {"kind": "crc16_ccitt_false", "offset": 14, "byte_order": "big",
            "covers": {"offset": 1, "bytes": 13}}
  })");
}

TEST(ImuFrameDecoder, CustomLayoutRoundTripsEveryFieldType) {
  const ImuFrameLayout layout = ImuFrameLayout::from_json(custom_layout());
  ImuFrameDecoder decoder(layout);
  const double kRadToDeg = 180.0 / 3.14159265358979323846;
  const auto frame = encode(layout, fields(0, 2.0 * kRadToDeg, -123.45, 4000.5, 9));
  EXPECT_EQ(frame[0], 126);
  EXPECT_EQ(frame[5], 0xC7);  // -12345 = 0xCFC7 little-endian
  EXPECT_EQ(frame[6], 0xCF);
  EXPECT_EQ(frame[7], 0x00);  // 4000500 = 0x003D0AF4 big-endian
  EXPECT_EQ(frame[10], 0xF4);
  const std::uint16_t crc = bitwise_crc(frame.data() + 1, 13);
  EXPECT_EQ(frame[14], crc >> 8);
  EXPECT_EQ(frame[15], crc & 0xFF);
  auto out = decode_all(decoder, frame);
  const auto again = decode_all(decoder, frame);
  ASSERT_EQ(out.size(), 1u);
  ASSERT_EQ(again.size(), 1u);  // no counter field: nothing is a repeat
  EXPECT_NEAR(out[0].wire.rate_dps[0], 2.0 * kRadToDeg, 1e-4);
  EXPECT_NEAR(out[0].wire.rate_dps[1], -123.45, 1e-9);
  EXPECT_NEAR(out[0].wire.rate_dps[2], 4000.5, 1e-9);
  EXPECT_EQ(out[0].wire.status, 9);
  EXPECT_EQ(out[0].counter_unwrapped, 0u);
  EXPECT_EQ(again[0].counter_unwrapped, 1u);
}

std::string layout_error(const Json& json) {
  return invalid_argument_message([&] { (void)ImuFrameLayout::from_json(json); });
}

TEST(ImuFrameLayout, UnknownTypeNamesTheFieldPath) {
  Json j = Json::parse(R"({"frame_bytes": 20, "sync": [170], "crc": {"kind": "none"},
    "fields": [{"name": "rate_x", "type": "i32", "offset": 1, "scale": 1},
               {"name": "rate_y", "type": "i32", "offset": 5, "scale": 1},
               {"name": "rate_z", "type": "i24", "offset": 9, "scale": 1}]})");
  EXPECT_THAT(layout_error(j), HasSubstr("imu frame: fields[2].type: unknown type 'i24'"));
}

TEST(ImuFrameLayout, ValidationErrorsNameWhatIsWrong) {
  const Json base = custom_layout();
  struct Case {
    const char* why;
    std::function<void(Json&)> edit;
    const char* expected;
  };
  const std::vector<Case> cases = {
      {"missing rate", [](Json& j) { j["fields"].erase(2); },
       "imu frame: fields: missing required field 'rate_z'"},
      {"overlap", [](Json& j) { j["fields"][1]["offset"] = 4; },
       "fields[1].offset: fields[1] 'rate_y' overlaps fields[0] 'rate_x' at byte 4"},
      {"past end", [](Json& j) { j["fields"][3]["offset"] = 16; }, "ends past frame_bytes 16"},
      {"unknown key", [](Json& j) { j["fields"][0]["ofset"] = 1; }, "fields[0].ofset: unknown key"},
      {"unknown role", [](Json& j) { j["fields"][0]["name"] = "temperature"; },
       "fields[0].name: unknown field 'temperature'"},
      {"duplicate", [](Json& j) { j["fields"][1]["name"] = "rate_x"; },
       "fields[1].name: duplicate field 'rate_x' (also fields[0])"},
      {"no scale", [](Json& j) { j["fields"][0].erase("scale"); }, "fields[0].scale: missing"},
      {"zero scale", [](Json& j) { j["fields"][0]["scale"] = 0; },
       "fields[0].scale: must not be 0"},
      {"bad unit", [](Json& j) { j["fields"][0]["unit"] = "rpm"; },
       "fields[0].unit: unknown rate unit 'rpm'"},
      {"status scale", [](Json& j) { j["fields"][3]["scale"] = 2; },
       "fields[3].scale: only rate fields take a scale"},
      {"status type", [](Json& j) { j["fields"][3]["type"] = "u16"; },
       "fields[3].type: status must be u8"},
      {"signed counter",
       [](Json& j) {
         j["fields"].push_back({{"name", "counter"}, {"type", "i16"}, {"offset", 12}});
       },
       "fields[4].type: counter must be u8, u16 or u32"},
      {"byte order", [](Json& j) { j["byte_order"] = "middle"; },
       "byte_order: unknown byte order 'middle'"},
      {"sync value", [](Json& j) { j["sync"][0] = 300; }, "sync[0]: value 300 exceeds maximum 255"},
      {"sync text", [](Json& j) { j["sync"][0] = "0xZZ"; },
       "sync[0]: expected an unsigned integer"},
      {"no sync", [](Json& j) { j["sync"] = Json::array(); }, "sync: must hold 1..8 bytes"},
      {"crc covers crc",
       [](Json& j) {
         j["crc"]["covers"] = {{"offset", 1}, {"bytes", 14}};
       },
       "crc.covers: must not include the CRC's own bytes"},
      {"crc kind", [](Json& j) { j["crc"]["kind"] = "crc32"; },
       "crc.kind: unknown CRC kind 'crc32'"},
      {"crc none with offset",
       [](Json& j) {
         j["crc"] = {{"kind", "none"}, {"offset", 14}};
       },
       "crc.offset: not allowed with crc.kind 'none'"},
      {"length in sync",
       [](Json& j) {
         j["length"] = {{"offset", 0}, {"value", 3}};
       },
       "length.offset: length overlaps sync at byte 0"},
      {"negative offset", [](Json& j) { j["fields"][0]["offset"] = -1; },
       "fields[0].offset: must not be negative"},
      {"not an object", [](Json& j) { j = Json::array(); }, "imu frame: expected an object"},
      {"missing frame_bytes", [](Json& j) { j.erase("frame_bytes"); }, "frame_bytes: missing"},
  };
  for (const Case& c : cases) {
    Json j = base;
    c.edit(j);
    EXPECT_THAT(layout_error(j), HasSubstr(c.expected)) << c.why;
  }
}

TEST(ImuFrameLayout, CrcCoverageEndingPastTheFrameIsRejected) {
  Json j = custom_layout();
  j["crc"]["covers"] = {{"offset", 10}, {"bytes", 7}};
  EXPECT_THAT(layout_error(j), HasSubstr("crc.covers: must cover 1 or more bytes inside"));
}

TEST(ImuFrameLayout, LoadErrorsNameTheFile) {
  const std::string missing = "/nonexistent/imu.json";
  EXPECT_THAT(invalid_argument_message([&] { (void)ImuFrameLayout::load(missing); }),
              HasSubstr("imu frame: /nonexistent/imu.json: cannot open"));
  const std::string bad = ::testing::TempDir() + "/bad-imu.json";
  {
    std::FILE* f = std::fopen(bad.c_str(), "w");
    ASSERT_NE(f, nullptr);
    std::fputs("{\"frame_bytes\": 20,", f);
    std::fclose(f);
  }
  EXPECT_THAT(invalid_argument_message([&] { (void)ImuFrameLayout::load(bad); }),
              HasSubstr(bad + ": invalid JSON"));
  const std::string wrong = ::testing::TempDir() + "/wrong-imu.json";
  {
    std::FILE* f = std::fopen(wrong.c_str(), "w");
    ASSERT_NE(f, nullptr);
    std::fputs("{\"frame_bytes\": 20}", f);
    std::fclose(f);
  }
  EXPECT_THAT(invalid_argument_message([&] { (void)ImuFrameLayout::load(wrong); }),
              HasSubstr(wrong + ": imu frame: sync: missing"));
}

TEST(ImuReferenceDecode, RejectsBadSyncLengthAndCrc) {
  const auto good = encode(ImuFrameLayout::default_serial(), fields(1, 2, 3, 4));
  ASSERT_TRUE(reference_decode(good.data()).has_value());
  for (std::size_t byte : {0u, 1u, 2u, 10u, 19u}) {
    auto bad = good;
    bad[byte] ^= 0x10;
    EXPECT_FALSE(reference_decode(bad.data()).has_value()) << "byte " << byte;
  }
}

}  // namespace
}  // namespace sweepbench::drivers
