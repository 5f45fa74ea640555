// Proves the hot paths do not allocate: the serial decoder, the CAN assembler, the IIO scan
// decoder and the ring, once constructed.
#include <gtest/gtest.h>

#include <cstdlib>
#include <new>
#include <vector>

#include "drivers/can_codec.h"
#include "drivers/crc16.h"
#include "drivers/iio_scan.h"
#include "drivers/imu_frame_codec.h"
#include "drivers/spsc_ring.h"
#include "tests/drivers/allocation_counter.h"

namespace sweepbench::drivers {
namespace {

using testing::AllocationProbe;

class NoAllocation : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!testing::kCountingAllocations) GTEST_SKIP() << "allocation counting off under sanitizers";
  }
};

TEST_F(NoAllocation, ProbeSeesAnAllocation) {
  // The test of the test: without this, a broken probe would make every check pass.
  std::size_t seen = 0;
  {
    AllocationProbe probe;
    // Through a volatile pointer: clang may drop a new/delete pair whose pointer goes nowhere.
    std::vector<int>* volatile p = new std::vector<int>(100);
    seen = probe.count();
    delete p;
  }
  EXPECT_GE(seen, 1u);
}

TEST_F(NoAllocation, SerialDecoderPush) {
  const ImuFrameLayout layout = ImuFrameLayout::default_serial();
  std::vector<std::uint8_t> stream;
  for (std::uint32_t i = 0; i < 200; ++i) {
    ImuFrameFields f;
    f.counter = i * 2;  // gaps too
    const auto frame = encode(layout, f);
    stream.insert(stream.end(), frame.begin(), frame.end());
    stream.push_back(0xAA);  // and garbage
  }
  ImuFrameDecoder decoder(layout);
  std::size_t frames = 0;
  AllocationProbe probe;
  decoder.push(stream.data(), stream.size(), [&](const DecodedImuSample&) { ++frames; });
  EXPECT_EQ(probe.count(), 0u);
  EXPECT_EQ(frames, 200u);
}

TEST_F(NoAllocation, CanAssemblerPush) {
  const CanImuLayout layout = CanImuLayout::default_can();
  std::vector<can_frame> frames;
  for (std::uint32_t i = 0; i < 200; ++i) {
    ImuFrameFields f;
    f.counter = i;
    const auto sample = encode(layout, f);
    frames.insert(frames.end(), sample.rbegin(), sample.rend());
  }
  CanSampleAssembler assembler(layout);
  std::size_t samples = 0;
  AllocationProbe probe;
  assembler.push(frames.data(), frames.size(), [&](const DecodedImuSample&) { ++samples; });
  EXPECT_EQ(probe.count(), 0u);
  EXPECT_EQ(samples, 200u);
}

TEST_F(NoAllocation, IioDecodeRingAndCrc) {
  const IioScanLayout layout({IioChannel{"voltage0", 0, parse_iio_scan_type("le:s16/16>>0")},
                              IioChannel{"timestamp", 1, parse_iio_scan_type("le:s64/64>>0")}});
  std::vector<std::uint8_t> scan(layout.scan_bytes(), 0x5A);
  std::int64_t values[2];
  SpscRing<RateSample> ring(64);
  RateSample batch[16];
  AllocationProbe probe;
  layout.decode(scan.data(), values);
  for (int i = 0; i < 100; ++i) {
    (void)ring.try_push(RateSample{});
    (void)ring.push_bulk(batch, 16);
    (void)ring.pop_bulk(batch, 16);
  }
  const std::uint16_t crc = crc16_ccitt_false(scan.data(), scan.size());
  EXPECT_EQ(probe.count(), 0u);
  (void)crc;
}

}  // namespace
}  // namespace sweepbench::drivers
