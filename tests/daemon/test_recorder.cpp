// The run-directory recorder: round trip, CRC verification, damaged tails, flush cadence.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <thread>

#include "daemon/record/recorder.h"
#include "tests/sim/benchsim_process.h"

namespace sweepbench::daemon {
namespace {

namespace fs = std::filesystem;
using sim::testing::ScratchDir;

std::vector<drivers::RateSample> rate_samples(std::size_t n) {
  std::vector<drivers::RateSample> v(n);
  for (std::size_t i = 0; i < n; ++i) {
    v[i].counter = static_cast<std::uint32_t>(i + 7);
    v[i].t_host_before_ns = 1'000'000 * static_cast<std::int64_t>(i);
    v[i].t_host_after_ns = v[i].t_host_before_ns + 1234;
    v[i].t_kernel_ns = i % 2 ? -1 : 99;
    v[i].rate_dps[0] = 0.5 * static_cast<double>(i);
    v[i].rate_dps[2] = -1e-6;
    v[i].status = static_cast<std::uint8_t>(i & 0xFF);
  }
  return v;
}

std::vector<Recorder::StreamInfo> streams() {
  return {{"imu", RecordKind::rate, {{"sensitive_axis", "x"}}}, {"adc", RecordKind::angle, {}}};
}

TEST(Recorder, RoundTripsEveryFieldThroughCheckedBlocks) {
  ScratchDir dir;
  const std::string run = (dir.path() / "run").string();
  const auto in = rate_samples(2500);
  std::vector<drivers::AngleSample> angles(10);
  for (std::size_t i = 0; i < angles.size(); ++i) {
    angles[i].index = i * 2;
    angles[i].t_device_ns = 5 + static_cast<std::int64_t>(i);
    angles[i].raw = -static_cast<std::int32_t>(i);
    angles[i].angle_deg = 0.25 * static_cast<double>(i);
  }
  {
    Recorder rec(run, {{"bench", "x"}}, streams(), {1000, std::chrono::milliseconds(500)});
    rec.stream("imu").append(in.data(), in.size());
    rec.stream("adc").append(angles.data(), angles.size());
    rec.event("hello", {{"n", 1}});
  }
  const RateStream r = read_rate_stream(run + "/streams/imu.sbs");
  EXPECT_TRUE(r.report.complete) << r.report.problem;
  EXPECT_EQ(r.report.blocks, 3u);  // 1000 + 1000 + 500 (the last closed by the final flush)
  ASSERT_EQ(r.samples.size(), in.size());
  for (std::size_t i = 0; i < in.size(); ++i) {
    EXPECT_EQ(r.samples[i].counter, in[i].counter);
    EXPECT_EQ(r.samples[i].t_host_before_ns, in[i].t_host_before_ns);
    EXPECT_EQ(r.samples[i].t_host_after_ns, in[i].t_host_after_ns);
    EXPECT_EQ(r.samples[i].t_kernel_ns, in[i].t_kernel_ns);
    EXPECT_EQ(r.samples[i].t_strobe_ns, -1);
    EXPECT_EQ(r.samples[i].rate_dps[0], in[i].rate_dps[0]);
    EXPECT_EQ(r.samples[i].rate_dps[2], in[i].rate_dps[2]);
    EXPECT_EQ(r.samples[i].status, in[i].status);
  }
  const AngleStream a = read_angle_stream(run + "/streams/adc.sbs");
  ASSERT_EQ(a.samples.size(), 10u);
  EXPECT_EQ(a.samples[9].index, 18u);
  EXPECT_EQ(a.samples[9].raw, -9);
  EXPECT_EQ(a.samples[9].angle_deg, 2.25);
  const auto config = nlohmann::json::parse(std::ifstream(run + "/config.json"));
  EXPECT_EQ(config["streams"]["imu"]["file"], "streams/imu.sbs");
  EXPECT_EQ(config["streams"]["imu"]["sensitive_axis"], "x");
  std::ifstream events(run + "/events.jsonl");
  std::string line;
  std::getline(events, line);
  EXPECT_EQ(nlohmann::json::parse(line)["event"], "hello");
  EXPECT_THROW(read_angle_stream(run + "/streams/imu.sbs"), std::runtime_error);
  EXPECT_THROW(Recorder(run, {}, streams()), std::runtime_error);  // not empty
}

// A crash mid-write: the file ends inside a block. Everything before it is kept.
TEST(Recorder, TruncatedFinalBlockIsReportedAndEarlierBlocksKept) {
  ScratchDir dir;
  const std::string run = (dir.path() / "run").string();
  {
    Recorder rec(run, {}, streams(), {100, std::chrono::milliseconds(500)});
    const auto in = rate_samples(350);
    rec.stream("imu").append(in.data(), in.size());
  }
  const std::string file = run + "/streams/imu.sbs";
  const auto size = fs::file_size(file);
  fs::resize_file(file, size - 10);
  const RateStream r = read_rate_stream(file);
  EXPECT_FALSE(r.report.complete);
  EXPECT_EQ(r.report.blocks, 3u);
  EXPECT_EQ(r.samples.size(), 300u);
  EXPECT_NE(r.report.problem.find("block 3"), std::string::npos) << r.report.problem;
  EXPECT_NE(r.report.problem.find("truncated"), std::string::npos) << r.report.problem;
  EXPECT_EQ(r.report.intact_bytes,
            kStreamHeaderBytes + 3 * (kBlockHeaderBytes + 100 * kRateRecordBytes + 4));
}

TEST(Recorder, CorruptedBlockFailsItsCrcAndStopsThere) {
  ScratchDir dir;
  const std::string run = (dir.path() / "run").string();
  {
    Recorder rec(run, {}, streams(), {100, std::chrono::milliseconds(500)});
    const auto in = rate_samples(400);
    rec.stream("imu").append(in.data(), in.size());
  }
  const std::string file = run + "/streams/imu.sbs";
  {
    std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
    const auto block = kBlockHeaderBytes + 100 * kRateRecordBytes + 4;
    f.seekp(static_cast<std::streamoff>(kStreamHeaderBytes + 2 * block + kBlockHeaderBytes + 17));
    f.put('\x5A');
  }
  const RateStream r = read_rate_stream(file);
  EXPECT_FALSE(r.report.complete);
  EXPECT_EQ(r.samples.size(), 200u);
  EXPECT_NE(r.report.problem.find("CRC mismatch"), std::string::npos) << r.report.problem;
  // A damaged file header is an error, not a partial read.
  {
    std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(30);
    f.put('\x01');
  }
  EXPECT_THROW(read_rate_stream(file), std::runtime_error);
}

// What a reader sees while the writer runs (as after a crash): exactly what was flushed.
TEST(Recorder, FlushCadenceMakesDataDurableAtLeastTwiceASecond) {
  ScratchDir dir;
  const std::string run = (dir.path() / "run").string();
  Recorder rec(run, {}, streams(), {1024, std::chrono::milliseconds(200)});
  const auto in = rate_samples(50);
  rec.stream("imu").append(in.data(), in.size());
  EXPECT_FALSE(rec.maybe_flush());  // too soon
  EXPECT_EQ(read_rate_stream(run + "/streams/imu.sbs").samples.size(), 0u);
  std::this_thread::sleep_for(std::chrono::milliseconds(250));
  EXPECT_TRUE(rec.maybe_flush());
  const RateStream r = read_rate_stream(run + "/streams/imu.sbs");
  EXPECT_TRUE(r.report.complete);
  EXPECT_EQ(r.samples.size(), 50u);
  rec.stream("imu").append(in.data(), 10);  // not yet flushed: not visible
  EXPECT_EQ(read_rate_stream(run + "/streams/imu.sbs").samples.size(), 50u);
  EXPECT_EQ(Recorder::Options{}.flush_interval, std::chrono::milliseconds(500));
}

}  // namespace
}  // namespace sweepbench::daemon
