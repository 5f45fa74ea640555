// CAN sample assembler on arbitrary frame sequences.
// Input: byte 0 picks the layout (bit 0: default three-frame / compact single-frame) and the
// frame form (bit 1: raw 16-byte struct can_frame as read from a socket; otherwise compact
// 10-byte records that hit the layout's ids, so the fuzzer reaches assembly quickly).
// Checks: every frame lands in exactly one counter; emitted counters strictly increase;
// emitted samples re-encode and re-assemble to the same values.
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>
#include <vector>

#include "drivers/can_codec.h"

namespace {

using namespace sweepbench::drivers;

const CanImuLayout& compact_layout() {
  static const CanImuLayout layout = CanImuLayout::from_json(nlohmann::json::parse(R"({
    "dlc": 7, "signals": [
      {"name": "counter", "can_id": "0x18FF0001", "extended_id": true, "start_byte": 0, "length": 1},
      {"name": "rate_x", "can_id": "0x18FF0001", "extended_id": true, "start_byte": 1, "length": 2,
       "byte_order": "big", "signed": true, "scale": 0.01},
      {"name": "rate_y", "can_id": "0x18FF0001", "extended_id": true, "start_byte": 3, "length": 2,
       "byte_order": "big", "signed": true, "scale": 0.01},
      {"name": "rate_z", "can_id": "0x18FF0001", "extended_id": true, "start_byte": 5, "length": 2,
       "signed": false, "scale": 0.5}]})"));
  return layout;
}

#define FUZZ_CHECK(cond)       \
  do {                         \
    if (!(cond)) std::abort(); \
  } while (0)

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  static const CanImuLayout default_layout = CanImuLayout::default_can();
  const CanImuLayout& layout = (data[0] & 1) ? compact_layout() : default_layout;
  const bool raw = (data[0] & 2) != 0;
  ++data;
  --size;

  std::vector<can_frame> frames;
  if (raw) {
    for (std::size_t pos = 0; pos + sizeof(can_frame) <= size; pos += sizeof(can_frame)) {
      can_frame f;
      std::memcpy(&f, data + pos, sizeof f);
      frames.push_back(f);
    }
  } else {
    for (std::size_t pos = 0; pos + 10 <= size; pos += 10) {
      can_frame f{};
      const std::uint8_t sel = data[pos];
      const std::size_t n = layout.frames().size();
      f.can_id = (sel & 0x0F) < 12 ? layout.frames()[(sel & 0x0F) % n].can_id : data[pos + 1];
      if (sel & 0x10) f.can_id |= CAN_RTR_FLAG;
      if (sel & 0x20) f.can_id |= CAN_ERR_FLAG;
      f.len = (sel & 0x40) ? static_cast<std::uint8_t>(data[pos + 1] & 0x0F) : layout.dlc();
      std::memcpy(f.data, data + pos + 2, 8);
      frames.push_back(f);
    }
  }

  CanSampleAssembler assembler(layout);
  std::vector<DecodedImuSample> out;
  assembler.push(frames.data(), frames.size(),
                 [&](const DecodedImuSample& s) { out.push_back(s); });
  const CanAssemblerStats& s = assembler.stats();
  FUZZ_CHECK(s.frames_in == frames.size());
  FUZZ_CHECK(s.frames_in == s.frames_ok + s.unknown_id + s.bad_dlc + s.non_data_frames +
                                s.duplicate_frames + s.late_frames);
  FUZZ_CHECK(s.samples_ok == out.size());
  FUZZ_CHECK(s.samples_ok * layout.frames().size() <= s.frames_ok);
  FUZZ_CHECK(assembler.pending_samples() <= CanSampleAssembler::kPendingSamples);
  for (std::size_t i = 1; i < out.size(); ++i) {
    FUZZ_CHECK(out[i].counter_unwrapped > out[i - 1].counter_unwrapped);
  }
  assembler.finish();
  FUZZ_CHECK(assembler.pending_samples() == 0);

  for (const DecodedImuSample& sample : out) {
    CanSampleAssembler again(layout);
    const std::vector<can_frame> encoded = encode(layout, sample.wire);
    bool got = false;
    again.push(encoded.data(), encoded.size(), [&](const DecodedImuSample& r) {
      got = true;
      FUZZ_CHECK(r.wire.counter == sample.wire.counter);
      FUZZ_CHECK(r.wire.status == sample.wire.status);
      for (int k = 0; k < 3; ++k) FUZZ_CHECK(r.wire.rate_dps[k] == sample.wire.rate_dps[k]);
    });
    FUZZ_CHECK(got);
  }
  return 0;
}
