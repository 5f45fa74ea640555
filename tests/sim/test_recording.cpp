#include "sim/recording.h"

#include <gtest/gtest.h>

#include <charconv>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>

namespace sweepbench::sim {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
constexpr double kTwoPi = 2.0 * std::numbers::pi;

const fs::path kScenarioDir = fs::path(SWEEPBENCH_SOURCE_DIR) / "sim" / "scenarios";

Scenario small_scenario() {
  return parse_scenario(json::parse(R"({
    "name": "small", "seed": 5,
    "sweep": {"f_start_hz": 2, "f_end_hz": 150, "duration_s": 4, "preroll_s": 1, "postroll_s": 0.5},
    "table": {"ramp_s": 0.5},
    "reference": {"noise_dps": 2e-4},
    "imu": {"noise": {"white_dps": 1e-4}, "quantisation_dps": 1e-6}
  })"));
}

TEST(Recording, CoversTheMotionWithBothStreams) {
  const Scenario sc = small_scenario();
  const Recording rec = simulate_recording(sc);
  const double end = sc.sweep.total_duration_s();
  ASSERT_FALSE(rec.reference.empty());
  ASSERT_FALSE(rec.response.empty());
  EXPECT_NEAR(static_cast<double>(rec.reference.size()), end * 2000.0, 2.0);
  EXPECT_NEAR(static_cast<double>(rec.response.size()), end * 400.0, 2.0);
  EXPECT_GE(rec.reference.front().t_s, 0.0);
  EXPECT_LE(rec.reference.back().t_s, end);
  for (std::size_t i = 1; i < rec.response.size(); ++i)
    ASSERT_GT(rec.response[i].t_s, rec.response[i - 1].t_s);
  // The reference is the table rate plus 2e-4 noise.
  const TableMotion m = sc.table_motion();
  double s2 = 0;
  for (const auto& s : rec.reference) s2 += std::pow(s.value - m.rate_dps(s.t_s), 2);
  EXPECT_NEAR(std::sqrt(s2 / static_cast<double>(rec.reference.size())), 2e-4, 2e-5);
  // Same scenario, same recording.
  const Recording again = simulate_recording(sc);
  ASSERT_EQ(again.response.size(), rec.response.size());
  for (std::size_t i = 0; i < rec.response.size(); ++i) {
    EXPECT_EQ(again.response[i].t_s, rec.response[i].t_s);
    EXPECT_EQ(again.response[i].value, rec.response[i].value);
  }
}

TEST(Recording, LatencyAndJitterMoveOnlyTheResponseStamps) {
  Scenario sc = small_scenario();
  const Recording plain = simulate_recording(sc);
  sc.imu_latency_s = 0.003;
  sc.imu_jitter_s = 1e-4;
  const Recording late = simulate_recording(sc);
  ASSERT_EQ(plain.response.size(), late.response.size());
  double max_dev = 0.0;
  double mean_dev = 0.0;
  for (std::size_t i = 0; i < plain.response.size(); ++i) {
    EXPECT_EQ(plain.response[i].value, late.response[i].value);
    const double d = late.response[i].t_s - plain.response[i].t_s - 0.003;
    max_dev = std::max(max_dev, std::abs(d));
    mean_dev += d;
  }
  EXPECT_LE(max_dev, 1e-4 + 1e-12);
  EXPECT_GT(max_dev, 0.9e-4);  // the jitter really is there
  EXPECT_LT(std::abs(mean_dev / static_cast<double>(plain.response.size())), 1e-5);
  // The truth follows the latency: -360 f latency more phase.
  const double f = 100.0;
  EXPECT_NEAR(std::arg(late.truth.response(f) / plain.truth.response(f)),
              std::remainder(-kTwoPi * f * 0.003, kTwoPi), 1e-12);
}

TEST(Recording, TruthTableIsUnwrappedOnALogGrid) {
  Scenario sc = small_scenario();
  // 0.5 s of latency: ~290 deg of phase between neighbouring grid points at the top, more than
  // any unwrapping of sampled phases could follow; the table must still be continuous.
  sc.imu_latency_s = 0.5;
  const Recording rec = simulate_recording(sc);
  const auto& pts = rec.truth.points();
  const double delay_s = 0.5 + rec.truth.imu_chain().linear_phase_delay_s();
  ASSERT_EQ(pts.size(), 400u);
  EXPECT_DOUBLE_EQ(pts.front().f_hz, 2.0);
  EXPECT_DOUBLE_EQ(pts.back().f_hz, 150.0);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const std::complex<double> g = rec.truth.response(pts[i].f_hz);
    EXPECT_NEAR(pts[i].mag_db, 20.0 * std::log10(std::abs(g)), 1e-12);
    // Same angle as the complex truth, modulo whole turns.
    EXPECT_NEAR(std::remainder(pts[i].phase_deg - std::arg(g) * 180.0 / std::numbers::pi, 360.0),
                0.0, 1e-9);
    // Without its pure delay the phase is small and smooth, starting near 0.
    const double rest_deg = pts[i].phase_deg + 360.0 * pts[i].f_hz * delay_s;
    if (i == 0) {
      EXPECT_NEAR(rest_deg, 0.0, 1.0);
    } else {
      EXPECT_NEAR(pts[i].f_hz / pts[i - 1].f_hz, std::pow(75.0, 1.0 / 399.0), 1e-12);
      EXPECT_LT(std::abs(rest_deg - (pts[i - 1].phase_deg + 360.0 * pts[i - 1].f_hz * delay_s)),
                2.0);
    }
  }
  EXPECT_NEAR(pts.front().phase_deg, -360.0 * 2.0 * 0.5, 2.0);
  // The IMU-only table has neither the latency nor the reference delay.
  const auto imu = rec.truth.sample(400, true);
  EXPECT_NEAR(imu.front().phase_deg, 0.0, 2.0);
  EXPECT_NEAR(imu.back().phase_deg - pts.back().phase_deg, 360.0 * 150.0 * 0.5, 1e-6);
}

TEST(Recording, CsvAndTruthJsonHaveTheAnalyzeFormat) {
  const Recording rec = simulate_recording(small_scenario());
  const fs::path dir = fs::temp_directory_path() / "sweepbench_recording_test";
  fs::remove_all(dir);
  write_recording_csv(rec, dir);
  // "<number>,<number>", each written with the characters of a C++ double only.
  auto is_number_pair = [](const std::string& line) {
    auto number_like = [](const std::string& t) {
      return !t.empty() && t.find_first_not_of("+-0123456789.eE") == std::string::npos;
    };
    const auto comma = line.find(',');
    return comma != std::string::npos && number_like(line.substr(0, comma)) &&
           number_like(line.substr(comma + 1));
  };
  for (const auto& [name, samples] :
       {std::pair{"reference.csv", &rec.reference}, std::pair{"response.csv", &rec.response}}) {
    std::ifstream in(dir / name);
    std::string line;
    ASSERT_TRUE(std::getline(in, line));
    EXPECT_EQ(line, "t_s,value");
    std::size_t n = 0;
    while (std::getline(in, line)) {
      ASSERT_TRUE(is_number_pair(line)) << name << ": " << line;
      const auto comma = line.find(',');
      const double t = std::stod(line.substr(0, comma));
      const double v = std::stod(line.substr(comma + 1));
      ASSERT_LT(n, samples->size());
      EXPECT_EQ(t, (*samples)[n].t_s);  // shortest round-trip form: exact
      EXPECT_EQ(v, (*samples)[n].value);
      ++n;
    }
    EXPECT_EQ(n, samples->size()) << name;
  }
  std::ifstream tj(dir / "truth.json");
  const json truth = json::parse(tj);
  ASSERT_EQ(truth["points"].size(), 400u);
  EXPECT_EQ(truth["imu_points"].size(), 400u);
  for (const char* key : {"f_hz", "mag_db", "phase_deg"})
    EXPECT_TRUE(truth["points"][0][key].is_number());
  EXPECT_EQ(truth["reference_quantity"], "rate");
  EXPECT_EQ(truth["f_min_hz"], 2.0);
  EXPECT_EQ(truth["f_max_hz"], 150.0);
  EXPECT_EQ(truth["scenario"], "small");
  EXPECT_NE(truth["model"].get<std::string>().find("paper"), std::string::npos);
  EXPECT_EQ(truth["points"][10]["mag_db"].get<double>(), rec.truth.points()[10].mag_db);
  fs::remove_all(dir);
}

TEST(Recording, CsvLinesReadBackToTheSameDoubles) {
  // Shortest round-trip form (drivers/stream_csv.h): every line parses back bit for bit.
  std::vector<TimedValue> samples = {{0.0, 0.0},
                                     {0.0005, -0.0},
                                     {1e-10, 1e-300},
                                     {247.9975, 1e21},
                                     {3.25, -12345.6789123},
                                     {1.5, 1.4e-5},
                                     {0.1234567895, 123456789.5},
                                     {12.0, 10.0}};
  RandomSource r(3);
  for (int i = 0; i < 20000; ++i)
    samples.push_back({r.uniform() * 300.0, (r.normal()) * std::pow(10.0, r.uniform() * 12 - 8)});
  const fs::path file = fs::temp_directory_path() / "sweepbench_csv_format_test.csv";
  write_samples_csv(samples, file);
  std::ifstream in(file);
  std::string line;
  ASSERT_TRUE(std::getline(in, line));
  EXPECT_EQ(line, "t_s,value");
  for (const auto& s : samples) {
    ASSERT_TRUE(std::getline(in, line));
    const std::size_t comma = line.find(',');
    ASSERT_NE(comma, std::string::npos) << line;
    double t_s = 0.0, value = 0.0;
    const auto rt = std::from_chars(line.data(), line.data() + comma, t_s);
    const auto rv = std::from_chars(line.data() + comma + 1, line.data() + line.size(), value);
    ASSERT_TRUE(rt.ec == std::errc{} && rt.ptr == line.data() + comma) << line;
    ASSERT_TRUE(rv.ec == std::errc{} && rv.ptr == line.data() + line.size()) << line;
    ASSERT_EQ(t_s, s.t_s) << line;
    ASSERT_EQ(value, s.value) << line;
    ASSERT_EQ(std::signbit(value), std::signbit(s.value)) << line;  // -0.0 stays -0.0
  }
  EXPECT_FALSE(std::getline(in, line));
  fs::remove(file);
}

TEST(Recording, WriteFailureNamesTheFile) {
  try {
    write_samples_csv({{0.0, 1.0}}, "/nonexistent-dir/x/reference.csv");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-dir/x/reference.csv"), std::string::npos);
  }
}

TEST(Recording, AngleReferenceIsInDegrees) {
  const Scenario sc = load_scenario(kScenarioDir / "accuracy-angle-adc16.json");
  Scenario shorter = sc;
  shorter.sweep = dsp::SweepLaw::logarithmic(1.0, 180.0, 5.0, 2.0, 1.0);
  const Recording rec = simulate_recording(shorter);
  EXPECT_EQ(rec.reference_quantity, ReferenceQuantity::angle);
  const TableMotion m = shorter.table_motion();
  const double tol = 0.5 * shorter.reference.adc->lsb_v() * 0.2 + 6 * 1e-4 * 0.2;
  for (const auto& s : rec.reference) ASSERT_NEAR(s.value, m.angle_deg(s.t_s), tol);
}

TEST(Recording, PaperScenarioGeneratesQuickly) {
  const Scenario sc = load_scenario(kScenarioDir / "paper.json");
  // CPU time, not wall time: other builds may share the machine.
  const std::clock_t c0 = std::clock();
  const auto t0 = std::chrono::steady_clock::now();
  const Recording rec = simulate_recording(sc);
  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu_s = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
  std::printf(
      "paper.json (%.0f s of motion): %zu reference + %zu response samples in %.3f s CPU (%.3f s "
      "wall)\n",
      sc.sweep.total_duration_s(), rec.reference.size(), rec.response.size(), cpu_s, wall_s);
  EXPECT_EQ(rec.response.size(), static_cast<std::size_t>(sc.sweep.total_duration_s() * 400.0) + 1);
#if defined(NDEBUG) && !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
  EXPECT_LT(cpu_s, 2.0);
#endif
}

}  // namespace
}  // namespace sweepbench::sim
