#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <nlohmann/json.hpp>
#include <random>
#include <vector>

#include "drivers/can_codec.h"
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

std::vector<DecodedImuSample> assemble(CanSampleAssembler& assembler,
                                       const std::vector<can_frame>& frames) {
  std::vector<DecodedImuSample> out;
  assembler.push(frames.data(), frames.size(),
                 [&](const DecodedImuSample& s) { out.push_back(s); });
  return out;
}

std::vector<can_frame> sample_frames(std::uint32_t counter) {
  return encode(CanImuLayout::default_can(), fields(counter, counter * 0.5, -1.0, 2.0));
}

TEST(CanImuLayout, ShippedDefaultFileEqualsBuiltInDefault) {
  const CanImuLayout file = CanImuLayout::load(source_path("config/imus/default-can.json"));
  const CanImuLayout builtin = CanImuLayout::default_can();
  EXPECT_EQ(file.dlc(), builtin.dlc());
  ASSERT_EQ(file.signals().size(), builtin.signals().size());
  for (std::size_t i = 0; i < file.signals().size(); ++i) {
    const CanSignal& a = file.signals()[i];
    const CanSignal& b = builtin.signals()[i];
    EXPECT_EQ(a.role, b.role);
    EXPECT_EQ(a.can_id, b.can_id);
    EXPECT_EQ(a.start_byte, b.start_byte);
    EXPECT_EQ(a.length, b.length);
    EXPECT_EQ(a.byte_order, b.byte_order);
    EXPECT_EQ(a.is_signed, b.is_signed);
    EXPECT_EQ(a.scale_dps_per_lsb, b.scale_dps_per_lsb);
  }
}

TEST(CanEncode, DefaultSampleIsThreeFramesWithTheDocumentedBytes) {
  const auto frames = encode(CanImuLayout::default_can(), fields(0xBEEF, 1.0, -2.5, 0.000001, 3));
  ASSERT_EQ(frames.size(), 3u);
  const canid_t ids[3] = {0x101, 0x102, 0x103};
  const std::uint8_t rates[3][4] = {
      {0x40, 0x42, 0x0F, 0x00}, {0x60, 0xDA, 0xD9, 0xFF}, {0x01, 0x00, 0x00, 0x00}};
  for (int f = 0; f < 3; ++f) {
    EXPECT_EQ(frames[f].can_id, ids[f]);
    EXPECT_EQ(frames[f].len, 8);
    const std::uint8_t expected[8] = {0xEF,        0xBE,        rates[f][0], rates[f][1],
                                      rates[f][2], rates[f][3], 0x03,        0x00};
    EXPECT_EQ(std::memcmp(frames[f].data, expected, 8), 0) << "frame " << f;
  }
}

TEST(CanEncode, RatesSaturateAtTheSignalRange) {
  CanSampleAssembler assembler(CanImuLayout::default_can());
  const auto out =
      assemble(assembler, encode(CanImuLayout::default_can(), fields(0, 1e9, -1e9, std::nan(""))));
  ASSERT_EQ(out.size(), 1u);
  EXPECT_DOUBLE_EQ(out[0].wire.rate_dps[0], 2147483647 * 1e-6);
  EXPECT_DOUBLE_EQ(out[0].wire.rate_dps[1], -2147483648.0 * 1e-6);
  EXPECT_EQ(out[0].wire.rate_dps[2], 0.0);
}

TEST(CanSampleAssembler, RoundTripsRandomSamples) {
  const CanImuLayout layout = CanImuLayout::default_can();
  CanSampleAssembler assembler(layout);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> rate(-2000.0, 2000.0);
  for (std::uint32_t i = 0; i < 1000; ++i) {
    const ImuFrameFields in =
        fields(i, rate(rng), rate(rng), rate(rng), static_cast<std::uint8_t>(rng() % 4));
    const auto out = assemble(assembler, encode(layout, in));
    ASSERT_EQ(out.size(), 1u);
    EXPECT_EQ(out[0].wire.counter, i);
    EXPECT_EQ(out[0].counter_unwrapped, i);
    EXPECT_EQ(out[0].wire.status, in.status);
    for (int a = 0; a < 3; ++a)
      EXPECT_NEAR(out[0].wire.rate_dps[a], in.rate_dps[a], 0.5e-6 + 1e-12);
  }
  EXPECT_EQ(assembler.stats().samples_ok, 1000u);
  EXPECT_EQ(assembler.stats().frames_ok, 3000u);
  EXPECT_EQ(assembler.pending_samples(), 0u);
}

TEST(CanSampleAssembler, AnyOrderWithinASampleCompletesOnTheLastFrame) {
  std::vector<int> order = {0, 1, 2};
  std::uint32_t counter = 10;
  CanSampleAssembler assembler(CanImuLayout::default_can());
  do {
    const auto frames = sample_frames(counter);
    for (int k = 0; k < 3; ++k) {
      const bool done = assembler.push(frames[static_cast<std::size_t>(order[k])]);
      EXPECT_EQ(done, k == 2);
    }
    EXPECT_EQ(assembler.sample().wire.counter, counter);
    EXPECT_DOUBLE_EQ(assembler.sample().wire.rate_dps[0], counter * 0.5);
    EXPECT_DOUBLE_EQ(assembler.sample().wire.rate_dps[1], -1.0);
    EXPECT_DOUBLE_EQ(assembler.sample().wire.rate_dps[2], 2.0);
    ++counter;
  } while (std::next_permutation(order.begin(), order.end()));
  EXPECT_EQ(assembler.stats().samples_ok, 6u);
  EXPECT_EQ(assembler.stats().lost_samples, 0u);
}

TEST(CanSampleAssembler, InterleavedSamplesComeOutInCounterOrder) {
  CanSampleAssembler assembler(CanImuLayout::default_can());
  const auto a = sample_frames(100);
  const auto b = sample_frames(101);
  const auto out = assemble(assembler, {a[0], b[1], a[1], b[0], b[2], a[2]});
  // b completes first; a, older, can no longer be emitted in order and is given up.
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].wire.counter, 101u);
  EXPECT_EQ(assembler.stats().incomplete_samples, 1u);
  EXPECT_EQ(assembler.stats().late_frames, 1u);  // a[2] arrived after a was given up

  CanSampleAssembler in_order(CanImuLayout::default_can());
  const auto c = sample_frames(7);
  const auto d = sample_frames(8);
  const auto out2 = assemble(in_order, {c[0], d[0], c[1], d[1], c[2], d[2]});
  ASSERT_EQ(out2.size(), 2u);
  EXPECT_EQ(out2[0].wire.counter, 7u);
  EXPECT_EQ(out2[1].wire.counter, 8u);
  EXPECT_EQ(in_order.stats().incomplete_samples, 0u);
}

TEST(CanSampleAssembler, UnknownIdsAreIgnoredAndCounted) {
  CanSampleAssembler assembler(CanImuLayout::default_can());
  auto frames = sample_frames(1);
  can_frame stranger{};
  stranger.can_id = 0x222;
  stranger.len = 8;
  can_frame extended = frames[0];
  extended.can_id = 0x101 | CAN_EFF_FLAG;  // same number, other id space
  can_frame rtr = frames[1];
  rtr.can_id |= CAN_RTR_FLAG;
  can_frame error{};
  error.can_id = CAN_ERR_FLAG | 0x4;
  const auto out =
      assemble(assembler, {stranger, frames[0], extended, rtr, frames[1], error, frames[2]});
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(assembler.stats().unknown_id, 2u);
  EXPECT_EQ(assembler.stats().non_data_frames, 2u);
  EXPECT_EQ(assembler.stats().frames_in, 7u);
  EXPECT_EQ(assembler.stats().frames_ok, 3u);
}

TEST(CanSampleAssembler, BadDlcIsCountedAndTheFrameIgnored) {
  CanSampleAssembler assembler(CanImuLayout::default_can());
  auto frames = sample_frames(1);
  can_frame short_frame = frames[2];
  short_frame.len = 7;
  can_frame long_frame = frames[2];
  long_frame.len = 15;  // impossible for classic CAN; must not be read past data[8]
  const auto out = assemble(assembler, {frames[0], frames[1], short_frame, long_frame});
  EXPECT_TRUE(out.empty());
  EXPECT_EQ(assembler.stats().bad_dlc, 2u);
  EXPECT_EQ(assembler.pending_samples(), 1u);
  EXPECT_TRUE(assembler.push(frames[2]));
}

TEST(CanSampleAssembler, IncompleteSampleIsCountedWhenANewerOneCompletes) {
  CanSampleAssembler assembler(CanImuLayout::default_can());
  const auto a = sample_frames(5);
  const auto b = sample_frames(6);
  const auto c = sample_frames(7);
  const auto out = assemble(assembler, {a[0], a[1], a[2], b[0], b[1], c[0], c[1], c[2]});
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[1].wire.counter, 7u);
  EXPECT_EQ(out[1].lost_before, 1u);  // 6 never came out
  EXPECT_EQ(assembler.stats().incomplete_samples, 1u);
  EXPECT_EQ(assembler.stats().lost_samples, 0u);  // 6 was seen, just not whole
}

TEST(CanSampleAssembler, CounterGapsAreLostSamplesAcrossTheWrap) {
  CanSampleAssembler assembler(CanImuLayout::default_can());
  std::vector<can_frame> frames;
  for (std::uint32_t c : {65533u, 65535u, 0u, 4u}) {
    const auto f = sample_frames(c);
    frames.insert(frames.end(), f.begin(), f.end());
  }
  const auto out = assemble(assembler, frames);
  ASSERT_EQ(out.size(), 4u);
  EXPECT_EQ(out[1].lost_before, 1u);
  EXPECT_EQ(out[2].lost_before, 0u);
  EXPECT_EQ(out[2].counter_unwrapped, 65536u);
  EXPECT_EQ(out[3].lost_before, 3u);
  EXPECT_EQ(out[3].counter_unwrapped, 65540u);
  EXPECT_EQ(assembler.stats().lost_samples, 4u);
  EXPECT_EQ(assembler.stats().counter_resets, 0u);
}

TEST(CanSampleAssembler, DuplicateAndLateFramesAreCounted) {
  CanSampleAssembler assembler(CanImuLayout::default_can());
  const auto a = sample_frames(20);
  const auto b = sample_frames(21);
  const auto out = assemble(assembler, {a[0], a[0], a[1], a[2], a[1], b[0], b[1], b[2]});
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(assembler.stats().duplicate_frames, 1u);  // a[0] twice while pending
  EXPECT_EQ(assembler.stats().late_frames, 1u);       // a[1] after a was emitted
}

TEST(CanSampleAssembler, BackwardJumpIsACounterReset) {
  CanSampleAssembler assembler(CanImuLayout::default_can());
  std::vector<can_frame> frames;
  const auto partial = sample_frames(1001);
  for (std::uint32_t c : {1000u}) {
    const auto f = sample_frames(c);
    frames.insert(frames.end(), f.begin(), f.end());
  }
  frames.push_back(partial[0]);
  for (std::uint32_t c : {3u, 4u}) {
    const auto f = sample_frames(c);
    frames.insert(frames.end(), f.begin(), f.end());
  }
  const auto out = assemble(assembler, frames);
  ASSERT_EQ(out.size(), 3u);
  EXPECT_EQ(assembler.stats().counter_resets, 1u);
  EXPECT_EQ(assembler.stats().incomplete_samples, 1u);  // 1001 was pending
  EXPECT_TRUE(out[1].counter_reset);
  EXPECT_EQ(out[1].lost_before, 0u);
  EXPECT_EQ(out[1].counter_unwrapped, 1002u);
  EXPECT_FALSE(out[2].counter_reset);
  EXPECT_EQ(out[2].counter_unwrapped, 1003u);
}

TEST(CanSampleAssembler, TooManyPendingSamplesGiveUpTheOldest) {
  CanSampleAssembler assembler(CanImuLayout::default_can());
  for (std::uint32_t c = 0; c < CanSampleAssembler::kPendingSamples + 2; ++c) {
    EXPECT_FALSE(assembler.push(sample_frames(c)[0]));
  }
  EXPECT_EQ(assembler.pending_samples(), CanSampleAssembler::kPendingSamples);
  EXPECT_EQ(assembler.stats().incomplete_samples, 2u);
  assembler.finish();
  EXPECT_EQ(assembler.pending_samples(), 0u);
  EXPECT_EQ(assembler.stats().incomplete_samples, 2u + CanSampleAssembler::kPendingSamples);
}

TEST(CanSampleAssembler, StatusIsTheOrOfTheFrames) {
  CanSampleAssembler assembler(CanImuLayout::default_can());
  auto frames = sample_frames(9);
  frames[0].data[6] = 0x01;
  frames[2].data[6] = 0x04;
  const auto out = assemble(assembler, frames);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].wire.status, 0x05);
}

Json single_frame_layout() {
  // One extended-id frame carrying all three axes as big-endian i16, u8 counter first.
  return Json::parse(R"({
    "name": "compact", "dlc": 7,
    "signals": [
      {"name": "counter", "can_id": "0x18FF0001", "extended_id": true, "start_byte": 0, "length": 1},
      {"name": "rate_x", "can_id": "0x18FF0001", "extended_id": true, "start_byte": 1, "length": 2,
       "byte_order": "big", "signed": true, "scale": 0.01},
      {"name": "rate_y", "can_id": "0x18FF0001", "extended_id": true, "start_byte": 3, "length": 2,
       "byte_order": "big", "signed": true, "scale": 0.01},
      {"name": "rate_z", "can_id": "0x18FF0001", "extended_id": true, "start_byte": 5, "length": 2,
       "byte_order": "big", "signed": false, "scale": 0.0001, "unit": "rad/s"}
    ]})");
}

TEST(CanSampleAssembler, SingleFrameExtendedLayoutRoundTrips) {
  const CanImuLayout layout = CanImuLayout::from_json(single_frame_layout());
  ASSERT_EQ(layout.frames().size(), 1u);
  EXPECT_EQ(layout.counter_bits(), 8u);
  const double kRadToDeg = 180.0 / 3.14159265358979323846;
  const auto frames = encode(layout, fields(300, -12.34, 56.78, 1.5 * kRadToDeg));
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].can_id, 0x18FF0001u | CAN_EFF_FLAG);
  EXPECT_EQ(frames[0].len, 7);
  EXPECT_EQ(frames[0].data[0], 300 % 256);
  EXPECT_EQ(frames[0].data[1], 0xFB);  // -1234 = 0xFB2E big-endian
  EXPECT_EQ(frames[0].data[2], 0x2E);
  CanSampleAssembler assembler(layout);
  const auto out = assemble(assembler, frames);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].wire.counter, 44u);
  EXPECT_NEAR(out[0].wire.rate_dps[0], -12.34, 1e-9);
  EXPECT_NEAR(out[0].wire.rate_dps[1], 56.78, 1e-9);
  EXPECT_NEAR(out[0].wire.rate_dps[2], 1.5 * kRadToDeg, 1e-9);
  // u8 counter: 255 -> 0 is a wrap, not a reset.
  CanSampleAssembler wrap(layout);
  (void)assemble(wrap, encode(layout, fields(255, 0, 0, 0)));
  const auto wrapped = assemble(wrap, encode(layout, fields(0, 0, 0, 0)));
  ASSERT_EQ(wrapped.size(), 1u);
  EXPECT_EQ(wrapped[0].counter_unwrapped, 256u);
  EXPECT_EQ(wrap.stats().counter_resets, 0u);
}

std::string layout_error(const Json& json) {
  return invalid_argument_message([&] { (void)CanImuLayout::from_json(json); });
}

TEST(CanImuLayout, ValidationErrorsNameWhatIsWrong) {
  const Json base = Json::parse(R"({"dlc": 8, "signals": [
      {"name": "counter", "can_id": "0x101", "start_byte": 0, "length": 2},
      {"name": "rate_x", "can_id": "0x101", "start_byte": 2, "length": 4, "signed": true, "scale": 1e-6},
      {"name": "rate_y", "can_id": "0x101", "start_byte": 6, "length": 2, "signed": true, "scale": 1e-3},
      {"name": "counter", "can_id": 259, "start_byte": 0, "length": 2},
      {"name": "rate_z", "can_id": 259, "start_byte": 2, "length": 4, "signed": true, "scale": 1e-6},
      {"name": "status", "can_id": 259, "start_byte": 6, "length": 1}]})");
  ASSERT_NO_THROW((void)CanImuLayout::from_json(base));
  struct Case {
    const char* why;
    std::function<void(Json&)> edit;
    const char* expected;
  };
  const std::vector<Case> cases = {
      {"id too big", [](Json& j) { j["signals"][1]["can_id"] = 4096; },
       "can layout: signals[1].can_id: value 4096 exceeds maximum 2047"},
      {"bad hex", [](Json& j) { j["signals"][1]["can_id"] = "0x1G1"; },
       "signals[1].can_id: expected an unsigned integer"},
      {"past dlc", [](Json& j) { j["dlc"] = 7; },
       "signals[2]: signal 'rate_y' (bytes 6..7) ends past dlc 7"},
      {"overlap", [](Json& j) { j["signals"][2]["start_byte"] = 5; },
       "signals[2]: signal 'rate_y' overlaps signals[1] in frame 0x101 at byte 5"},
      {"no counter", [](Json& j) { j["signals"].erase(3); },
       "signals: frame 0x103 has no 'counter'"},
      {"missing rate", [](Json& j) { j["signals"].erase(4); },
       "signals: missing required signal 'rate_z'"},
      {"duplicate rate", [](Json& j) { j["signals"][2]["name"] = "rate_x"; },
       "signals[2].name: duplicate signal 'rate_x' (also signals[1])"},
      {"second counter",
       [](Json& j) {
         j["signals"][2] = {
             {"name", "counter"}, {"can_id", "0x101"}, {"start_byte", 6}, {"length", 2}};
       },
       "signals[2].name: second 'counter' in frame 0x101"},
      {"counter widths",
       [](Json& j) {
         j["signals"][3]["length"] = 4;
         j["signals"][4]["start_byte"] = 4;
         j["signals"][4]["length"] = 2;
         j["signals"][5]["start_byte"] = 7;
       },
       "signals[3].length: all counters must have the same length"},
      {"counter length", [](Json& j) { j["signals"][0]["length"] = 3; },
       "signals[0].length: counter must be 1, 2 or 4 bytes"},
      {"signed status", [](Json& j) { j["signals"][5]["signed"] = true; },
       "signals[5].signed: 'status' must be unsigned"},
      {"status length", [](Json& j) { j["signals"][5]["length"] = 2; },
       "signals[5].length: status must be 1 byte"},
      {"unknown signal", [](Json& j) { j["signals"][5]["name"] = "temp"; },
       "signals[5].name: unknown signal 'temp'"},
      {"unknown key", [](Json& j) { j["signals"][5]["endian"] = "little"; },
       "signals[5].endian: unknown key"},
      {"scale on counter", [](Json& j) { j["signals"][0]["scale"] = 2; },
       "signals[0].scale: only rate signals take a scale"},
      {"zero length", [](Json& j) { j["signals"][1]["length"] = 0; },
       "signals[1].length: must be 1..8 bytes"},
      {"dlc zero", [](Json& j) { j["dlc"] = 0; }, "dlc: must be 1..8"},
      {"dlc nine", [](Json& j) { j["dlc"] = 9; }, "dlc: value 9 exceeds maximum 8"},
      {"byte order", [](Json& j) { j["signals"][1]["byte_order"] = "LE"; },
       "signals[1].byte_order: unknown byte order 'LE'"},
      {"signed text", [](Json& j) { j["signals"][1]["signed"] = "yes"; },
       "signals[1].signed: expected true or false"},
  };
  for (const Case& c : cases) {
    Json j = base;
    c.edit(j);
    EXPECT_THAT(layout_error(j), HasSubstr(c.expected)) << c.why;
  }
}

TEST(CanImuLayout, ExtendedIdsMayUse29Bits) {
  Json j = single_frame_layout();
  for (auto& s : j["signals"]) s["can_id"] = "0x1FFFFFFF";
  EXPECT_NO_THROW((void)CanImuLayout::from_json(j));
  for (auto& s : j["signals"]) s["can_id"] = "0x20000000";
  EXPECT_THAT(layout_error(j), HasSubstr("signals[0].can_id: value 536870912 exceeds maximum"));
}

}  // namespace
}  // namespace sweepbench::drivers
