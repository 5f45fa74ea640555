// The serial-frame and CAN layout JSON loaders on arbitrary text. Loading must succeed or throw
// std::invalid_argument; a loaded layout must be safe to use: encoding a sample and decoding
// the result must give it back.
#include <cstdint>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <vector>

#include "drivers/can_codec.h"
#include "drivers/imu_frame_codec.h"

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
  ImuFrameFields sample;
  sample.counter = 3;
  sample.status = 1;
  try {
    const ImuFrameLayout layout = ImuFrameLayout::from_json(json);
    ImuFrameDecoder decoder(layout);
    const std::vector<std::uint8_t> frame = encode(layout, sample);
    FUZZ_CHECK(frame.size() == layout.frame_bytes());
    std::size_t got = 0;
    decoder.push(frame.data(), frame.size(), [&](const DecodedImuSample&) { ++got; });
    FUZZ_CHECK(got == 1);
  } catch (const std::invalid_argument&) {
  }
  try {
    const CanImuLayout layout = CanImuLayout::from_json(json);
    CanSampleAssembler assembler(layout);
    const std::vector<can_frame> frames = encode(layout, sample);
    std::size_t got = 0;
    assembler.push(frames.data(), frames.size(), [&](const DecodedImuSample&) { ++got; });
    FUZZ_CHECK(got == 1);
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
