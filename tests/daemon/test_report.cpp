// Verdicts and margins per limit, and the report files rendered from report.json: the
// scalogram of a short simulated run in report.json (its ridge follows the sweep) and in
// report.html (a PNG in a data: URI, decoded here byte by byte).
//
// ReportFiles.ShortSimulatedRun writes its run directory to $SWEEPBENCH_REPORT_DIR when that is
// set (the browser check, tests/CMakeLists.txt, renders that report.html in Chromium).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/support/accuracy_check.h"

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <sstream>

#include "daemon/report/report.h"
#include "drivers/crc32.h"
#include "sim/recording.h"
#include "sim/scenario.h"

namespace {

using namespace sweepbench::daemon;
using ::testing::HasSubstr;
namespace fs = std::filesystem;

OfflineResult result_with(std::optional<double> bw, std::optional<double> phase) {
  OfflineResult r;
  r.summary.bandwidth_hz = bw;
  r.summary.phase_at_bandwidth_deg = phase;
  r.summary.valid_f_min_hz = 3;
  r.summary.valid_f_max_hz = 35;
  r.at = {{10.0, true, -0.2, -5.0}, {30.0, false, 0.0, 0.0}};
  return r;
}

TEST(Report, MarginsArePositiveInsideAndNegativeOutside) {
  AcceptanceLimits l;
  l.min_bandwidth_hz = 20;
  l.phase_at_bandwidth_min_deg = -100;
  l.phase_at_bandwidth_max_deg = -60;
  l.gains = {{10.0, 0.0, 0.5}, {30.0, 0.0, 0.5}};
  const auto v = judge(l, result_with(25.0, -95.0));
  ASSERT_EQ(v.size(), 4u);
  EXPECT_TRUE(v[0].pass);
  EXPECT_DOUBLE_EQ(v[0].margin, 5.0);
  EXPECT_TRUE(v[1].pass);
  EXPECT_DOUBLE_EQ(v[1].margin, 5.0);  // 5 deg above min, 35 below max
  EXPECT_TRUE(v[2].pass);
  EXPECT_NEAR(v[2].margin, 0.3, 1e-12);
  EXPECT_FALSE(v[3].pass);  // 30 Hz outside the valid band: not evaluated, fails
  EXPECT_FALSE(v[3].evaluated);

  const auto low = judge(l, result_with(15.0, -110.0));
  EXPECT_FALSE(low[0].pass);
  EXPECT_DOUBLE_EQ(low[0].margin, -5.0);
  EXPECT_FALSE(low[1].pass);
  EXPECT_DOUBLE_EQ(low[1].margin, -10.0);
}

TEST(Report, BandwidthNotReachedPassesMinimumButCannotGivePhase) {
  AcceptanceLimits l;
  l.min_bandwidth_hz = 30;
  l.phase_at_bandwidth_min_deg = -100;
  const auto v = judge(l, result_with(std::nullopt, std::nullopt));
  EXPECT_TRUE(v[0].pass);
  EXPECT_DOUBLE_EQ(v[0].margin, 5.0);
  EXPECT_FALSE(v[1].pass);
  EXPECT_FALSE(v[1].evaluated);
}

TEST(Report, NotDoneIsErrorAndHtmlIsSelfContained) {
  TestConfig t = parse_test_config(nlohmann::json::parse(R"({
    "name": "t<&>", "unit": {"serial_number": "S", "part_number": "P"},
    "steps": [{"axis": "x"}],
    "sweep": {"law": "log", "f_start_hz": 2, "f_end_hz": 40, "duration_s": 4},
    "amplitude": {"value": 20, "unit": "deg/s"},
    "limits": {"min_bandwidth_hz": 10}})"),
                                   "t");
  RunFacts f;
  f.run_id = "r1";
  f.state = "aborted";
  f.reason = "operator abort";
  const auto j = report_json(f, t, {});
  EXPECT_EQ(j["verdict"], "error");
  const std::string html = report_html(j);
  EXPECT_THAT(html, HasSubstr("<svg"));
  EXPECT_THAT(html, HasSubstr("t&lt;&amp;&gt;"));  // escaped
  EXPECT_THAT(html, HasSubstr("operator abort"));
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("http://"), html.find("http://www.w3.org/2000/svg"));  // no external refs
  f.state = "done";
  EXPECT_EQ(report_json(f, t, {})["verdict"], "error");  // done but nothing analysed
}

}  // namespace

namespace {

// The daemon e2e's bench (tests/e2e/test_daemon_run.cpp) simulated offline: the shipped
// sim-short-x test (2 -> 40 Hz log in 4 s at 20 deg/s, 1 s pre-roll, 0.5 s post-roll), an angle
// reference at 2 kHz through a 16-bit ADC, the paper's IMU at 400 Hz.
nlohmann::json ShortScenario() {
  return nlohmann::json::parse(R"({
    "name": "report-short", "seed": 7,
    "sweep": {"kind": "log", "f_start_hz": 2, "f_end_hz": 40, "duration_s": 4,
              "preroll_s": 1.0, "postroll_s": 0.5},
    "table": {"amplitude": 20, "amplitude_unit": "deg/s", "ramp_s": 0.2},
    "reference": {"quantity": "angle", "rate_hz": 2000,
                  "adc": {"bits": 16, "range_v": 10, "gain_deg_per_v": 1}},
    "imu": {"model": {"preset": "paper"}, "internal_rate_hz": 2000, "average": 5,
            "decimation": 5, "latency_s": 0.001, "jitter_s": 0.0002}
  })");
}

struct ShortRun {
  nlohmann::json report;
  std::string html;
  std::string json_text;
};

// Recording -> the daemon's final analysis and reports (run_controller.cpp's path after
// load_run_streams) -> report files in dir.
ShortRun RunShortSimulatedTest(const fs::path& dir) {
  const auto scenario = sweepbench::sim::parse_scenario(ShortScenario());
  const auto recording = sweepbench::sim::simulate_recording(scenario);
  const TestConfig test =
      load_test_config(std::string(SWEEPBENCH_SOURCE_DIR) + "/config/tests/sim-short-x.json");
  sweepbench::dsp::BodeOptions options;
  options.reference = sweepbench::dsp::ReferenceQuantity::angle;
  options.f_min_hz = test.analysis.f_min_hz;
  options.f_max_hz = test.analysis.f_max_hz;
  options.n_points = test.analysis.points;
  options.method = test.analysis.method;
  std::vector<double> at_hz;
  for (const auto& g : test.limits.gains) at_hz.push_back(g.f_hz);
  StepReport step;
  step.step = test.steps.at(0);
  step.dir = dir.string();
  step.result = analyze_recordings(sweepbench::accuracy::to_stream(recording.reference, "reference"),
                                   sweepbench::accuracy::to_stream(recording.response, "response"), options, at_hz);
  step.analysed = true;
  step.verdicts = judge(test.limits, step.result);
  step.time_source_reference = "simulated";
  step.time_source_response = "simulated";
  step.imu_samples = recording.response.size();
  step.adc_samples = recording.reference.size();
  RunFacts facts;
  facts.run_id = "20261212T000000Z-SIM-0001";
  facts.state = "done";
  facts.started_utc = "2026-12-12T00:00:00Z";
  facts.wall_s = 5.5;
  facts.bench_name = "offline simulation (tests/daemon/test_report.cpp)";
  facts.config_hash = "0";
  const nlohmann::json report = report_json(facts, test, {step});
  fs::create_directories(dir);
  write_report_files(dir.string(), report, {step});
  auto slurp = [](const fs::path& p) {
    std::stringstream s;
    s << std::ifstream(p).rdbuf();
    return s.str();
  };
  return {report, slurp(dir / "report.html"), slurp(dir / "report.json")};
}

// ---- a PNG reader for what report.html embeds: 8-bit RGB, stored deflate blocks (the encoder's
// choice), every chunk's CRC and the zlib stream's Adler-32 checked.
std::string Base64Decode(const std::string& in) {
  auto value = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    return c == '+' ? 62 : c == '/' ? 63 : -1;
  };
  std::string out;
  std::uint32_t acc = 0;
  int bits = 0;
  for (char c : in) {
    if (c == '=') break;
    const int v = value(c);
    if (v < 0) throw std::runtime_error("base64: bad character");
    acc = (acc << 6) | static_cast<std::uint32_t>(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out += static_cast<char>((acc >> bits) & 0xFF);
    }
  }
  return out;
}

std::uint32_t Crc32(const std::string& s) {
  return sweepbench::drivers::crc32_ieee(reinterpret_cast<const std::uint8_t*>(s.data()), s.size());
}

std::uint32_t BigEndian32(const std::string& s, std::size_t at) {
  std::uint32_t v = 0;
  for (std::size_t i = 0; i < 4; ++i) v = (v << 8) | static_cast<std::uint8_t>(s.at(at + i));
  return v;
}

struct Image {
  std::uint32_t width = 0, height = 0;
  std::string rgb;  // rows top first, 3 bytes a pixel
  std::array<int, 3> pixel(std::size_t x, std::size_t y) const {
    const std::size_t at = 3 * (y * width + x);
    return {static_cast<std::uint8_t>(rgb[at]), static_cast<std::uint8_t>(rgb[at + 1]),
            static_cast<std::uint8_t>(rgb[at + 2])};
  }
};

Image DecodeStoredPng(const std::string& png) {
  Image img;
  EXPECT_EQ(png.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  std::string idat;
  std::vector<std::string> types;
  for (std::size_t at = 8; at + 12 <= png.size();) {
    const std::uint32_t n = BigEndian32(png, at);
    const std::string type = png.substr(at + 4, 4);
    const std::string body = png.substr(at + 4, 4 + n);
    EXPECT_EQ(BigEndian32(png, at + 8 + n), Crc32(body)) << type << " chunk CRC";
    types.push_back(type);
    if (type == "IHDR") {
      img.width = BigEndian32(png, at + 8);
      img.height = BigEndian32(png, at + 12);
      EXPECT_EQ(png.substr(at + 16, 5), std::string("\x08\x02\x00\x00\x00", 5));  // 8-bit RGB
    } else if (type == "IDAT") {
      idat += png.substr(at + 8, n);
    }
    at += 12 + n;
  }
  EXPECT_EQ(types, (std::vector<std::string>{"IHDR", "IDAT", "IEND"}));
  EXPECT_EQ(
      (static_cast<std::uint8_t>(idat.at(0)) * 256 + static_cast<std::uint8_t>(idat.at(1))) % 31, 0)
      << "zlib header check";
  std::string raw;
  std::size_t at = 2;
  for (bool last = false; !last;) {
    const auto header = static_cast<std::uint8_t>(idat.at(at));
    last = header & 1;
    EXPECT_EQ(header >> 1, 0) << "a stored block";
    const std::size_t len = static_cast<std::uint8_t>(idat.at(at + 1)) |
                            static_cast<std::uint8_t>(idat.at(at + 2)) << 8;
    const std::size_t nlen = static_cast<std::uint8_t>(idat.at(at + 3)) |
                             static_cast<std::uint8_t>(idat.at(at + 4)) << 8;
    EXPECT_EQ(len ^ nlen, 0xFFFFu);
    raw += idat.substr(at + 5, len);
    at += 5 + len;
  }
  std::uint32_t a = 1, b = 0;
  for (unsigned char c : raw) {
    a = (a + c) % 65521;
    b = (b + a) % 65521;
  }
  EXPECT_EQ(BigEndian32(idat, at), (b << 16) | a) << "Adler-32";
  EXPECT_EQ(raw.size(), img.height * (1 + 3 * std::size_t{img.width}));
  for (std::size_t y = 0; y < img.height; ++y) {
    EXPECT_EQ(raw.at(y * (1 + 3 * img.width)), '\0') << "filter type of row " << y;
    img.rgb += raw.substr(y * (1 + 3 * img.width) + 1, 3 * img.width);
  }
  return img;
}

}  // namespace

TEST(ReportFiles, ShortSimulatedRunHasItsScalogramInJsonAndHtml) {
  const char* keep = std::getenv("SWEEPBENCH_REPORT_DIR");
  const fs::path dir =
      keep ? fs::path(keep)
           : fs::temp_directory_path() / ("sweepbench-report-test-" + std::to_string(::getpid()));
  const ShortRun run = RunShortSimulatedTest(dir);
  if (!keep) fs::remove_all(dir);
  ASSERT_EQ(run.report["verdict"], "pass");  // as the daemon's e2e run of the same bench

  // report.json: the scalogram beside the analysis' fields, 60 rows x 200 columns over the
  // analysed band and the recording, and small.
  const auto& step = run.report["steps"][0];
  for (const char* key : {"points", "bandwidth_hz", "at", "verdicts", "streams"})
    EXPECT_TRUE(step.contains(key)) << key;
  const auto& sc = step["scalogram"];
  ASSERT_TRUE(sc.is_object());
  EXPECT_EQ(sc["quantity"], "response rate");
  EXPECT_EQ(sc["unit"], "dB re 1 deg/s");
  const auto t = sc["t_s"].get<std::vector<double>>();
  const auto f = sc["f_hz"].get<std::vector<double>>();
  ASSERT_EQ(t.size(), 200u);
  ASSERT_EQ(f.size(), 60u);
  EXPECT_DOUBLE_EQ(f.front(), 3.0);
  EXPECT_DOUBLE_EQ(f.back(), 35.0);
  const double slice = (t.back() - t.front()) / 199.0;
  EXPECT_NEAR(t.front() - slice / 2, step["streams"]["response"]["t_first_s"].get<double>(), 0.01);
  EXPECT_NEAR(t.back() + slice / 2, step["streams"]["response"]["t_last_s"].get<double>(), 0.01);
  ASSERT_EQ(sc["mag_db"].size(), 60u);
  const double floor_db = sc["floor_db"];
  for (const auto& row : sc["mag_db"]) {
    ASSERT_EQ(row.size(), 200u);
    for (const auto& v : row) {
      EXPECT_GE(v.get<double>(), floor_db);
      EXPECT_NEAR(v.get<double>() * 10, std::round(v.get<double>() * 10), 1e-6);  // 0.1 dB
    }
  }
  EXPECT_LT(run.json_text.size(), 150'000u);
  // Arrays of plain values on one line, the rest as dump(1) lays it out.
  const auto band = run.json_text.find("\n   \"valid_band_hz\": [");
  ASSERT_NE(band, std::string::npos);
  EXPECT_NE(run.json_text[band + 22], '\n');
  EXPECT_NE(run.json_text.find("\n   \"points\": [\n    {\n     \"f_hz\": "), std::string::npos);
  EXPECT_EQ(nlohmann::json::parse(run.json_text), run.report);

  // The ridge follows the sweep: at each column whose window lies in the steady sweep, the
  // largest cell is within two rows of the swept frequency (a fast chirp: the ridge is broad),
  // and its level is 20 deg/s (26.0 dB) times the chirp's loss in the window,
  // (1 + (2 pi r sigma^2)^2)^(-1/4) (dsp/scalogram.h), within 1 dB (the IMU's gain in band).
  const double k = std::log(40.0 / 2.0) / 4.0;  // ln(f) per second
  const double t_start =
      run.report["steps"][0]["streams"]["reference"]["t_first_s"].get<double>() + 1.0;
  const double row_step = std::log(35.0 / 3.0) / 59.0;
  int checked = 0;
  for (std::size_t j = 0; j < t.size(); ++j) {
    const double u = t[j] - t_start;  // seconds into the sweep
    const double f_swept = 2.0 * std::exp(k * u);
    if (f_swept < 3.5 || f_swept > 30.0) continue;
    const double sigma = 8.0 / (2 * std::numbers::pi * f_swept);
    if (u - 4 * sigma < 0.2 || u + 4 * sigma > 3.8) continue;  // the table's 0.2 s ramps
    std::size_t ridge = 0;
    for (std::size_t i = 0; i < f.size(); ++i)
      if (sc["mag_db"][i][j].get<double>() > sc["mag_db"][ridge][j].get<double>()) ridge = i;
    EXPECT_LE(std::abs(std::log(f[ridge] / f_swept)), 2 * row_step) << "at " << u << " s";
    const double chirp = 2 * std::numbers::pi * k * f_swept * sigma * sigma;
    const double expected_db = 20 * std::log10(20.0) - 5 * std::log10(1 + chirp * chirp);
    EXPECT_NEAR(sc["mag_db"][ridge][j].get<double>(), expected_db, 1.0) << "at " << u << " s";
    ++checked;
  }
  EXPECT_GT(checked, 60);

  // report.html: the picture as a PNG of 200 x 60 pixels, the brightest where mag_db is largest
  // (viridis' top, #fde725, at 1 dB of it), the floor dark; and still nothing external.
  const std::string marker = "href=\"data:image/png;base64,";
  const auto at = run.html.find(marker);
  ASSERT_NE(at, std::string::npos);
  const auto end = run.html.find('"', at + marker.size());
  const Image img =
      DecodeStoredPng(Base64Decode(run.html.substr(at + marker.size(), end - at - marker.size())));
  ASSERT_EQ(img.width, 200u);
  ASSERT_EQ(img.height, 60u);
  std::size_t peak_i = 0, peak_j = 0, low_i = 0, low_j = 0;
  for (std::size_t i = 0; i < 60; ++i)
    for (std::size_t j = 0; j < 200; ++j) {
      const double v = sc["mag_db"][i][j];
      if (v > sc["mag_db"][peak_i][peak_j].get<double>()) peak_i = i, peak_j = j;
      if (v < sc["mag_db"][low_i][low_j].get<double>()) low_i = i, low_j = j;
    }
  const auto bright = img.pixel(peak_j, 59 - peak_i);  // image row 0 is the highest frequency
  EXPECT_NEAR(bright[0], 0xfd, 12);
  EXPECT_NEAR(bright[1], 0xe7, 4);
  EXPECT_NEAR(bright[2], 0x25, 4);
  EXPECT_EQ(img.pixel(low_j, 59 - low_i), (std::array<int, 3>{0x44, 0x01, 0x54}));
  EXPECT_THAT(run.html, HasSubstr("<h2>Scalogram, axis x</h2>"));
  EXPECT_THAT(run.html, HasSubstr("dB re 1 deg/s"));
  EXPECT_EQ(run.html.find("<script"), std::string::npos);
  EXPECT_EQ(run.html.find("http://"), run.html.find("http://www.w3.org/2000/svg"));
  EXPECT_EQ(run.html.find("https://"), std::string::npos);
}

TEST(ReportFiles, HtmlWithoutScalogramStillRenders) {
  // A report.json from before the scalogram (or a step with a malformed one) renders without it.
  const fs::path dir =
      fs::temp_directory_path() / ("sweepbench-report-old-" + std::to_string(::getpid()));
  ShortRun run = RunShortSimulatedTest(dir);
  fs::remove_all(dir);
  nlohmann::json old = run.report;
  old["steps"][0].erase("scalogram");
  std::string html = report_html(old);
  EXPECT_THAT(html, HasSubstr("<h2>Bode phase</h2>"));
  EXPECT_EQ(html.find("Scalogram"), std::string::npos);
  old["steps"][0]["scalogram"] = {{"t_s", {1, 2}}, {"f_hz", {1, 2}}, {"mag_db", {{1, 2}}}};
  html = report_html(old);  // one row short
  EXPECT_EQ(html.find("Scalogram"), std::string::npos);
}
