// Serial IMU frame decoder on arbitrary bytes, in arbitrary chunks.
// Input: byte 0 picks the layout (bit 0) and seeds the chunking; the rest is the byte stream.
// Checks, beyond "no crash, no UB": the same stream pushed whole and in random chunks gives
// identical samples and stats; the byte accounting identity holds; emitted counters strictly
// increase; and every emitted sample re-encodes to a frame the decoder reads back identically.
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>
#include <vector>

#include "drivers/imu_frame_codec.h"

namespace {

using namespace sweepbench::drivers;

const ImuFrameLayout& custom_layout() {
  static const ImuFrameLayout layout = ImuFrameLayout::from_json(nlohmann::json::parse(R"({
    "frame_bytes": 14, "byte_order": "big", "sync": ["0x7E"],
    "fields": [{"name": "counter", "type": "u8", "offset": 1},
               {"name": "rate_x", "type": "f32", "offset": 2, "scale": 1.0},
               {"name": "rate_y", "type": "i16", "offset": 6, "scale": 0.01},
               {"name": "rate_z", "type": "u32", "offset": 8, "scale": 0.001,
                "byte_order": "little"}],
    "crc": {"kind": "crc16_ccitt_false", "offset": 12, "covers": {"offset": 0, "bytes": 12}}})"));
  return layout;
}

bool same(const DecodedImuSample& a, const DecodedImuSample& b) {
  return std::memcmp(&a.wire.rate_dps, &b.wire.rate_dps, sizeof a.wire.rate_dps) == 0 &&
         a.wire.counter == b.wire.counter && a.wire.status == b.wire.status &&
         a.counter_unwrapped == b.counter_unwrapped && a.lost_before == b.lost_before &&
         a.counter_reset == b.counter_reset;
}

bool same(const ImuDecoderStats& a, const ImuDecoderStats& b) {
  return a.bytes_in == b.bytes_in && a.frames_ok == b.frames_ok && a.bad_crc == b.bad_crc &&
         a.bad_length == b.bad_length && a.garbage_bytes == b.garbage_bytes &&
         a.lost_samples == b.lost_samples && a.counter_resets == b.counter_resets &&
         a.repeated_counters == b.repeated_counters;
}

#define FUZZ_CHECK(cond)       \
  do {                         \
    if (!(cond)) std::abort(); \
  } while (0)

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  static const ImuFrameLayout default_layout = ImuFrameLayout::default_serial();
  const ImuFrameLayout& layout = (data[0] & 1) ? custom_layout() : default_layout;
  std::uint32_t chunk_seed = data[0];
  ++data;
  --size;

  ImuFrameDecoder whole(layout);
  std::vector<DecodedImuSample> a;
  whole.push(data, size, [&](const DecodedImuSample& s) { a.push_back(s); });

  ImuFrameDecoder chunked(layout);
  std::vector<DecodedImuSample> b;
  std::size_t pos = 0;
  while (pos < size) {
    chunk_seed = chunk_seed * 1103515245u + 12345u;
    std::size_t n = 1 + (chunk_seed >> 16) % 37;
    if (n > size - pos) n = size - pos;
    chunked.push(data + pos, n, [&](const DecodedImuSample& s) { b.push_back(s); });
    pos += n;
  }

  FUZZ_CHECK(a.size() == b.size());
  for (std::size_t i = 0; i < a.size(); ++i) FUZZ_CHECK(same(a[i], b[i]));
  FUZZ_CHECK(same(whole.stats(), chunked.stats()));
  FUZZ_CHECK(whole.pending_bytes() == chunked.pending_bytes());
  const ImuDecoderStats& s = whole.stats();
  FUZZ_CHECK(s.bytes_in == size);
  FUZZ_CHECK(s.bytes_in ==
             s.frames_ok * layout.frame_bytes() + s.garbage_bytes + whole.pending_bytes());
  FUZZ_CHECK(whole.pending_bytes() < layout.frame_bytes());
  for (std::size_t i = 1; i < a.size(); ++i) {
    FUZZ_CHECK(a[i].counter_unwrapped > a[i - 1].counter_unwrapped);
  }

  // Re-encoding what came out must give frames that decode to the same values (the f32 field
  // is exempt for NaN, whose payload need not survive a double round trip).
  ImuFrameDecoder again(layout);
  std::vector<std::uint8_t> frame(layout.frame_bytes());
  for (const DecodedImuSample& sample : a) {
    encode_into(layout, sample.wire, frame.data());
    bool got = false;
    again.push(frame.data(), frame.size(), [&](const DecodedImuSample& r) {
      got = true;
      FUZZ_CHECK(r.wire.counter == sample.wire.counter);
      FUZZ_CHECK(r.wire.status == sample.wire.status);
      for (int k = 0; k < 3; ++k) {
        const double x = sample.wire.rate_dps[k];
        FUZZ_CHECK(r.wire.rate_dps[k] == x || (x != x && r.wire.rate_dps[k] != r.wire.rate_dps[k]));
      }
    });
    again.reset();
    FUZZ_CHECK(got);
    if (&layout == &default_layout) {
      const auto ref = reference_decode(frame.data());
      FUZZ_CHECK(ref.has_value());
      FUZZ_CHECK(ref->counter == sample.wire.counter);
      for (int k = 0; k < 3; ++k) FUZZ_CHECK(ref->rate_dps[k] == sample.wire.rate_dps[k]);
    }
  }
  return 0;
}
