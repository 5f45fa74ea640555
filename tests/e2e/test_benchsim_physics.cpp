// The physics check of benchsim (issue 3): the live simulator is consistent with its own truth.
//
// benchsim runs sim/scenarios/physics-short.json live; a plain libmodbus client commands the
// scenario's sweep; plain readers (not our drivers) capture benchsim's outputs:
//   - the IMU serial pty, framed with drivers::reference_decode; each frame is put at its
//     device sample instant, reconstructed from the wire counter and the IMU output grid
//     benchsim publishes in truth.json "live" (imu_counter0_monotonic_ns, imu_output_period_ns);
//   - the IIO FIFO, decoded with drivers/iio_scan.h; each scan at its timestamp channel, the
//     raw code turned into degrees by the sysfs scale and the bench's feedback gain.
// Both go to reference.csv / response.csv, `sweepbench analyze` (the real CLI) reads them, and
// its Bode points are compared with the exact whole-chain truth within the accuracy suite's
// bounds (0.01 dB, 0.1 deg) over 4-130 Hz: the range a 12 s 2->150 Hz sweep supports (below,
// the analyser rejects points whose window does not fit the pre-roll; above, the chirp is too
// fast for those bounds; offline the same scenario gives 0.002 dB / 0.016 deg there).
#include <fcntl.h>
#include <gtest/gtest.h>
#include <modbus/modbus.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "drivers/iio_scan.h"
#include "drivers/imu_frame_codec.h"
#include "drivers/monotonic_clock.h"
#include "drivers/register_map.h"
#include "dsp/bode_metrics.h"
#include "sim/imu_model.h"
#include "sim/recording.h"
#include "sim/scenario.h"
#include "tests/sim/benchsim_process.h"
#include "tests/support/modbus_test_client.h"

namespace sweepbench::sim::testing {
namespace {

using namespace std::chrono_literals;
namespace tp = drivers::table_points;

constexpr double kFLo_hz = 4.0;
constexpr double kFHi_hz = 130.0;
constexpr double kMagBound_db = 0.01;
constexpr double kPhaseBound_deg = 0.1;

const std::string kScenario =
    std::string(SWEEPBENCH_SOURCE_DIR) + "/sim/scenarios/physics-short.json";

std::string read_attr(const std::string& dir, const std::string& rel) {
  std::ifstream in(dir + "/" + rel);
  std::string s;
  std::getline(in, s);
  return s;
}

// A frame as the pty reader saw it: wire counter, sensitive-axis rate, arrival time.
struct PtyFrame {
  std::uint16_t counter;
  double rate_x_dps;
  std::int64_t arrival_ns;
};

// Reads the pty in its own thread until stopped; frames found with the reference decoder by
// sliding over the byte stream (it resynchronises on anything that is not a whole good frame).
class PtyReader {
 public:
  explicit PtyReader(const std::string& path) {
    fd_ = open(path.c_str(), O_RDONLY | O_NOCTTY | O_NONBLOCK);
    if (fd_ < 0) throw std::runtime_error("open " + path);
    tcflush(fd_, TCIFLUSH);  // frames queued before we opened are stale
    thread_ = std::thread([this] { run(); });
  }
  ~PtyReader() { stop(); }
  void stop() {
    stopping_ = true;
    if (thread_.joinable()) thread_.join();
    if (fd_ >= 0) close(fd_);
    fd_ = -1;
  }
  const std::vector<PtyFrame>& frames() const { return frames_; }
  std::size_t skipped_bytes() const { return skipped_bytes_; }
  // -1 while reading; errno (0 for EOF) once the pty ended the stream.
  int read_error() const { return read_error_; }

 private:
  void run() {
    std::vector<std::uint8_t> bytes;
    std::uint8_t buf[4096];
    while (!stopping_) {
      pollfd p{fd_, POLLIN, 0};
      if (poll(&p, 1, 50) <= 0) continue;
      const ssize_t r = read(fd_, buf, sizeof buf);
      if (r < 0 && (errno == EAGAIN || errno == EINTR)) continue;  // woken without data
      if (r <= 0) {
        read_error_ = r < 0 ? errno : 0;
        break;
      }
      const std::int64_t t = drivers::monotonic_ns();
      bytes.insert(bytes.end(), buf, buf + r);
      std::size_t i = 0;
      while (i + 20 <= bytes.size()) {
        const auto f = drivers::reference_decode(&bytes[i]);
        if (!f) {
          ++i;
          ++skipped_bytes_;
          continue;
        }
        frames_.push_back({static_cast<std::uint16_t>(f->counter), f->rate_dps[0], t});
        i += 20;
      }
      bytes.erase(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(i));
    }
  }

  int fd_ = -1;
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  std::vector<PtyFrame> frames_;
  std::size_t skipped_bytes_ = 0;
  std::atomic<int> read_error_{-1};
};

// Enables the IIO buffer (voltage + timestamp) and reads the FIFO in its own thread.
class IioReader {
 public:
  explicit IioReader(const nlohmann::json& ep) : dir_(ep.at("iio_dir")) {
    std::vector<drivers::IioChannel> ch;
    ch.push_back(
        {"voltage0",
         static_cast<std::uint32_t>(std::stoul(read_attr(dir_, "scan_elements/in_voltage0_index"))),
         drivers::parse_iio_scan_type(read_attr(dir_, "scan_elements/in_voltage0_type"))});
    ch.push_back(
        {"timestamp",
         static_cast<std::uint32_t>(
             std::stoul(read_attr(dir_, "scan_elements/in_timestamp_index"))),
         drivers::parse_iio_scan_type(read_attr(dir_, "scan_elements/in_timestamp_type"))});
    layout_.emplace(ch);
    voltage_at_ = layout_->find("voltage0") == &layout_->channels()[0] ? 0 : 1;
    scale_mv_per_lsb_ = std::stod(read_attr(dir_, "in_voltage0_scale"));
    offset_lsb_ = std::stod(read_attr(dir_, "in_voltage0_offset"));
    std::ofstream(dir_ + "/scan_elements/in_voltage0_en") << "1\n";
    std::ofstream(dir_ + "/scan_elements/in_timestamp_en") << "1\n";
    std::ofstream(dir_ + "/buffer/enable") << "1\n";
    fd_ = open(ep.at("iio_device").get<std::string>().c_str(), O_RDONLY | O_NONBLOCK);
    if (fd_ < 0) throw std::runtime_error("open iio device");
    thread_ = std::thread([this] { run(); });
  }
  ~IioReader() { stop(); }
  void stop() {
    stopping_ = true;
    if (thread_.joinable()) thread_.join();
    if (fd_ >= 0) close(fd_);
    fd_ = -1;
  }
  // (timestamp ns, volts)
  const std::vector<std::pair<std::int64_t, double>>& scans() const { return scans_; }

 private:
  void run() {
    std::vector<std::uint8_t> bytes;
    std::uint8_t buf[8192];
    const std::size_t n = layout_->scan_bytes();
    while (!stopping_) {
      pollfd p{fd_, POLLIN, 0};
      if (poll(&p, 1, 50) <= 0) continue;
      const ssize_t r = read(fd_, buf, sizeof buf);
      if (r <= 0) continue;  // EOF before the writer opened: poll again
      bytes.insert(bytes.end(), buf, buf + r);
      std::size_t i = 0;
      for (; i + n <= bytes.size(); i += n) {
        std::int64_t v[2];
        layout_->decode(&bytes[i], v);
        const double volts =
            (static_cast<double>(v[voltage_at_]) + offset_lsb_) * scale_mv_per_lsb_ * 1e-3;
        scans_.emplace_back(v[1 - voltage_at_], volts);
      }
      bytes.erase(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(i));
    }
  }

  std::string dir_;
  std::optional<drivers::IioScanLayout> layout_;
  int voltage_at_ = 0;
  double scale_mv_per_lsb_ = 0.0;
  double offset_lsb_ = 0.0;
  int fd_ = -1;
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  std::vector<std::pair<std::int64_t, double>> scans_;
};

using Table = sweepbench::sim::testing::ModbusClient;  // an independent libmodbus client

void write_csv(const std::filesystem::path& file, const std::vector<std::pair<double, double>>& v) {
  std::FILE* f = std::fopen(file.c_str(), "w");
  ASSERT_NE(f, nullptr) << file;
  std::fprintf(f, "t_s,value\n");
  for (const auto& [t, x] : v) std::fprintf(f, "%.9f,%.9g\n", t, x);
  std::fclose(f);
}

TEST(BenchsimPhysics, LiveOutputsAnalysedBySweepbenchReproduceTheTruth) {
  const Scenario sc = load_scenario(kScenario);
  ASSERT_TRUE(sc.reference.adc.has_value());
  ASSERT_EQ(sc.imu_latency_s, 0.0) << "the truth below assumes no transport latency";
  ScratchDir dir;
  auto json = nlohmann::json::parse(std::ifstream(kScenario));
  json["transports"]["run_dir"] = (dir.path() / "run").string();
  LiveBenchsim sim(json.dump(), dir);
  const auto& ep = sim.endpoints();
  const auto truth_json = nlohmann::json::parse(std::ifstream(ep.at("truth").get<std::string>()));
  const auto& live = truth_json.at("live");
  const std::int64_t epoch_ns = live.at("epoch_monotonic_ns");
  const std::int64_t counter0_ns = live.at("imu_counter0_monotonic_ns");
  const double period_ns = live.at("imu_output_period_ns");
  ASSERT_GT(period_ns, 0.0);

  IioReader iio(ep);
  PtyReader pty(ep.at("imu_serial_pty"));
  Table table(ep);
  const dsp::SweepLaw& law = sc.sweep;
  table.write(tp::sweep_mode, 0);
  table.write(tp::amplitude_unit, 1);
  table.write(tp::f_start_hz, law.f_min_hz());
  table.write(tp::f_end_hz, law.f_max_hz());
  table.write(tp::duration_s, law.sweep_end_s() - law.sweep_start_s());
  table.write(tp::amplitude, sc.table.motion.amplitude);
  table.write(tp::preroll_s, law.preroll_s());
  table.write(tp::postroll_s, law.postroll_s());
  table.write(tp::command, 1);
  // Bounded by the motion's length plus slack for a loaded machine; the state, not the clock,
  // decides when the run is over.
  const auto give_up = std::chrono::steady_clock::now() +
                       std::chrono::duration<double>(law.total_duration_s() + 20.0);
  int state = -1;
  while (std::chrono::steady_clock::now() < give_up) {
    state = static_cast<int>(table.input(tp::state));
    if (state == 2 || state == 3 || state == 4) break;
    std::this_thread::sleep_for(50ms);
  }
  ASSERT_EQ(state, 2) << "the sweep ran to done; fault_code " << table.input(tp::fault_code);
  std::this_thread::sleep_for(200ms);  // the last frames and scans in flight
  EXPECT_EQ(pty.read_error(), -1) << "the pty stream ended early: "
                                  << std::strerror(pty.read_error());
  pty.stop();
  iio.stop();
  EXPECT_EQ(sim.terminate(), 0);
  std::printf("%s", sim.stderr_text().c_str());

  // Reference: each scan at its timestamp; angle from volts by the bench's feedback gain.
  const AdcSpec& adc = *sc.reference.adc;
  std::vector<std::pair<double, double>> ref;
  std::int64_t max_gap_ns = 0;
  for (std::size_t i = 0; i < iio.scans().size(); ++i) {
    const auto& [t_ns, volts] = iio.scans()[i];
    if (i > 0) max_gap_ns = std::max(max_gap_ns, t_ns - iio.scans()[i - 1].first);
    ref.emplace_back(static_cast<double>(t_ns - epoch_ns) * 1e-9,
                     (volts - adc.offset_v) * adc.gain_deg_per_v);
  }
  ASSERT_GT(ref.size(), static_cast<std::size_t>(law.total_duration_s() * sc.reference.rate_hz));
  EXPECT_LE(max_gap_ns, static_cast<std::int64_t>(1e9 / sc.reference.rate_hz) + 1)
      << "the plain reader lost scans (an overrun)";

  // Response: the wire counter unwrapped; the first frame's wraps chosen so its sample instant
  // is the one just before its arrival (the frame cannot arrive before it is sampled).
  const auto& frames = pty.frames();
  ASSERT_GT(frames.size(), static_cast<std::size_t>(law.total_duration_s() * 390));
  std::vector<std::pair<double, double>> resp;
  std::int64_t index = 0;
  std::int64_t lost = 0;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (i == 0) {
      const double since0 = static_cast<double>(frames[0].arrival_ns - counter0_ns) / period_ns;
      const auto wraps =
          static_cast<std::int64_t>(std::floor((since0 - frames[0].counter) / 65536.0));
      index = frames[0].counter + wraps * 65536;
    } else {
      const auto step = static_cast<std::uint16_t>(frames[i].counter - frames[i - 1].counter);
      lost += step - 1;
      index += step;
    }
    const double t_ns =
        static_cast<double>(counter0_ns - epoch_ns) + static_cast<double>(index) * period_ns;
    const std::int64_t delay_ns = frames[i].arrival_ns - epoch_ns - static_cast<std::int64_t>(t_ns);
    ASSERT_GE(delay_ns, 0) << "frame " << i << " reconstructed after its arrival";
    // Not a deadline: a loaded machine delays the reader by seconds; a wrong epoch or period
    // puts frames minutes away.
    ASSERT_LT(delay_ns, 60'000'000'000) << "frame " << i << " reconstructed > 60 s before arrival";
    resp.emplace_back(t_ns * 1e-9, frames[i].rate_x_dps);
  }
  EXPECT_EQ(lost, 0) << "counter gaps on the pty";
  EXPECT_EQ(pty.skipped_bytes(), 0u) << "bytes that were not whole good frames";

  write_csv(dir.path() / "reference.csv", ref);
  write_csv(dir.path() / "response.csv", resp);
  char cmd[2048];
  std::snprintf(cmd, sizeof cmd,
                "'%s/daemon/sweepbench' analyze --reference '%s' --response '%s' "
                "--reference-quantity angle --f-min %g --f-max %g --json '%s'",
                SWEEPBENCH_BINARY_DIR, (dir.path() / "reference.csv").c_str(),
                (dir.path() / "response.csv").c_str(), law.f_min_hz(), law.f_max_hz(),
                (dir.path() / "out.json").c_str());
  ASSERT_EQ(std::system(cmd), 0) << cmd;
  const auto out = nlohmann::json::parse(std::ifstream(dir.path() / "out.json"));

  // The truth: the scenario's chain evaluated exactly; benchsim's published points must be it.
  const ImuSimulator imu(sc.imu, sc.table_motion().rate_signal(), 0, 0.0);
  const Truth truth(imu.chain(), sc.imu_latency_s, sc.reference.delay_s, sc.reference.quantity,
                    law.f_min_hz(), law.f_max_hz());
  const auto& published = truth_json.at("points");
  ASSERT_EQ(published.size(), truth.points().size());
  for (std::size_t i = 0; i < published.size(); i += 37) {
    EXPECT_NEAR(published[i].at("mag_db").get<double>(), truth.points()[i].mag_db, 1e-9);
    EXPECT_NEAR(published[i].at("phase_deg").get<double>(), truth.points()[i].phase_deg, 1e-9);
  }

  // Why points in the checked range were rejected, for a failure to name its cause.
  for (const auto& r : out.at("rejected_points")) {
    const double fr = r.at("f_hz");
    if (fr >= kFLo_hz && fr <= kFHi_hz)
      std::printf("rejected %.3f Hz (t %.3f s): %s\n", fr, r.at("t_s").get<double>(),
                  r.at("reason").get<std::string>().c_str());
  }
  std::vector<double> f;
  for (const auto& p : out.at("points")) f.push_back(p.at("f_hz"));
  ASSERT_FALSE(f.empty());
  const dsp::FrequencyResponse h = [&truth](double fx) { return truth.response(fx); };
  const std::vector<double> true_phase = dsp::exact_unwrapped_phase_deg(h, f.front(), f);
  double max_mag = 0.0, max_phase = 0.0, f_lo = 1e9, f_hi = 0.0;
  int n = 0;
  for (std::size_t i = 0; i < f.size(); ++i) {
    if (f[i] < kFLo_hz || f[i] > kFHi_hz) continue;
    const auto& p = out.at("points")[i];
    const double em = p.at("mag_db").get<double>() - 20.0 * std::log10(std::abs(h(f[i])));
    const double eph = p.at("phase_deg").get<double>() - true_phase[i];
    max_mag = std::max(max_mag, std::abs(em));
    max_phase = std::max(max_phase, std::abs(eph));
    f_lo = std::min(f_lo, f[i]);
    f_hi = std::max(f_hi, f[i]);
    ++n;
  }
  std::printf(
      "physics check: %zu reference scans, %zu IMU frames; %d points over %.3f-%.3f Hz: "
      "max |mag error| %.5f dB, max |phase error| %.4f deg\n",
      ref.size(), resp.size(), n, f_lo, f_hi, max_mag, max_phase);
  // The analysis must cover the stated range densely (400 log points over 2-150 Hz: ~1 per %).
  EXPECT_GT(n, 280);
  EXPECT_LT(f_lo, kFLo_hz * 1.05);
  EXPECT_GT(f_hi, kFHi_hz * 0.95);
  EXPECT_LE(max_mag, kMagBound_db);
  EXPECT_LE(max_phase, kPhaseBound_deg);
  // The -3 dB bandwidth and the phase there, both sides by the same definition
  // (dsp/bode_metrics.h), with the accuracy suite's bounds.
  ASSERT_FALSE(out.at("bandwidth_hz").is_null()) << "the truth's bandwidth is inside the range";
  const std::vector<double> lf_hz = out.at("low_frequency_hz").get<std::vector<double>>();
  const double true_lf_db = dsp::exact_low_frequency_gain_db(h, lf_hz);
  const auto true_bw = dsp::exact_bandwidth_hz(h, true_lf_db, f.front(), law.f_max_hz());
  ASSERT_TRUE(true_bw.has_value());
  const double bw = out.at("bandwidth_hz");
  const double true_phase_bw =
      dsp::exact_unwrapped_phase_deg(h, f.front(), std::vector<double>{*true_bw})[0];
  const double phase_bw = out.at("phase_at_bandwidth_deg");
  std::printf(
      "physics check: bandwidth %.4f Hz, truth %.4f Hz (%+.4f %%); phase there %.4f deg, "
      "truth %.4f deg\n",
      bw, *true_bw, 100.0 * (bw / *true_bw - 1.0), phase_bw, true_phase_bw);
  EXPECT_LE(std::abs(100.0 * (bw / *true_bw - 1.0)), 0.05);
  EXPECT_LE(std::abs(phase_bw - true_phase_bw), 0.1);
}

}  // namespace
}  // namespace sweepbench::sim::testing
