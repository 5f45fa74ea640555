// Verdicts and margins per limit, and the report files rendered from report.json: the
// scalogram of a short simulated run in report.json (its ridge follows the sweep) and in
// report.html (a PNG in a data: URI, decoded here byte by byte).
//
// ReportFiles.ShortSimulatedRun writes its run directory to $SWEEPBENCH_REPORT_DIR when that is
// set (the browser check, tests/CMakeLists.txt, renders that report.html in Chromium).
// The traceability block (daemon/report/traceability.h): its JSON, the run UUID, the operator's
// user name; report.html states every fact as a labelled row in words and units (no JSON, no
// -inf), the traceability too.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <set>
#include <sstream>

#include "tests/support/text_shapes.h"
#include "daemon/report/report.h"
#include "drivers/crc32.h"
#include "sim/recording.h"
#include "sim/scenario.h"
#include "tests/support/accuracy_check.h"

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
  ASSERT_EQ(v.size(), 5u);  // four limits and the polarity check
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

// A bench with a station, a fixture and two calibrations, one of them past due on the run's
// date and overridden, as the daemon records it.
BenchConfig TracedBench() {
  BenchConfig bench;
  bench.name = "traced";
  bench.station_id = "ST-03";
  bench.fixture_id = "FX-12";
  bench.calibrations.push_back({"angle sensor", "AS-778", "DKD-2026-0456",
                                CalendarDate{2026, 1, 15}, CalendarDate{2027, 1, 15}});
  bench.calibrations.push_back({"adc", "ADC-9", "", std::nullopt, CalendarDate{2026, 12, 1}});
  return bench;
}

Traceability ShortRunTraceability(const TestConfig& test) {
  const BenchConfig bench = TracedBench();
  const CalendarDate run_date{2026, 12, 12};
  Traceability t = make_traceability(bench, test, run_date, random_uuid_v4());
  t.operator_identity = {1000, "alice", "A. Smith"};
  t.calibration_override = CalibrationOverride{"recalibration booked for 2026-12-20",
                                               expired_calibrations(bench, run_date)};
  return t;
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
  step.result = analyze_recordings(
      sweepbench::accuracy::to_stream(recording.reference, "reference"),
      sweepbench::accuracy::to_stream(recording.response, "response"), options, at_hz);
  step.analysed = true;
  step.verdicts = judge(test.limits, step.result);
  step.time_source_reference = "simulated";
  step.time_source_response = "simulated";
  step.imu_samples = recording.response.size();
  step.adc_samples = recording.reference.size();
  step.counters = {{"imu", {{"frames", step.imu_samples}, {"lost_samples", 0}, {"bad_crc", 1}}},
                   {"adc", {{"scans", step.adc_samples}, {"overruns", 0}}}};
  RunFacts facts;
  facts.run_id = "20261212T000000Z-SIM-0001";
  facts.state = "done";
  facts.started_utc = "2026-12-12T00:00:00Z";
  facts.wall_s = 5.5;
  facts.bench_name = "offline simulation (tests/daemon/test_report.cpp)";
  facts.config_hash = "0";
  facts.traceability = ShortRunTraceability(test);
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

TEST(ReportHtml, BodePlotsShadeTwoSigmaAndTheBandTheSweepDidNotCover) {
  const fs::path dir =
      fs::temp_directory_path() / ("sweepbench-report-bands-" + std::to_string(::getpid()));
  ShortRun run = RunShortSimulatedTest(dir);
  fs::remove_all(dir);
  nlohmann::json r = run.report;
  auto& step = r["steps"][0];
  for (auto& p : step["points"]) {
    p["mag_sigma_db"] = 0.25;
    p["phase_sigma_deg"] = 1.5;
  }
  step["covered_band_hz"] = {5.0, 30.0};  // inside the test's 3-35 Hz
  const std::string html = report_html(r);
  EXPECT_THAT(html, HasSubstr("covered 5-30 Hz"));
  // One band per panel, and grey at both ends of each.
  std::size_t bands = 0, shades = 0;
  for (auto at = html.find("class=\"sigma-band\""); at != std::string::npos;
       at = html.find("class=\"sigma-band\"", at + 1))
    ++bands;
  for (auto at = html.find("class=\"uncovered\""); at != std::string::npos;
       at = html.find("class=\"uncovered\"", at + 1))
    ++shades;
  EXPECT_EQ(bands, 2u);
  EXPECT_EQ(shades, 4u);
  // The band's upper edge at the first point lies as far above the curve as its lower edge (the
  // path's last vertex) lies below it.
  const std::string band_marker = "class=\"sigma-band\" d=\"M";
  const auto band_at = html.find(band_marker);
  ASSERT_NE(band_at, std::string::npos);
  const auto band_from = band_at + band_marker.size();
  const std::string band = html.substr(band_from, html.find('"', band_from) - band_from);
  const auto curve_at = html.find("<path d=\"M", band_at);
  ASSERT_NE(curve_at, std::string::npos);
  double x_up = 0, y_up = 0, x_curve = 0, y_curve = 0, x_low = 0, y_low = 0;
  ASSERT_EQ(std::sscanf(band.c_str(), "%lf,%lf", &x_up, &y_up), 2) << band.substr(0, 40);
  ASSERT_EQ(std::sscanf(html.c_str() + curve_at + 10, "%lf,%lf", &x_curve, &y_curve), 2);
  const auto last_l = band.rfind(" L");
  ASSERT_EQ(std::sscanf(band.c_str() + last_l + 2, "%lf,%lf", &x_low, &y_low), 2);
  EXPECT_DOUBLE_EQ(x_up, x_curve);
  EXPECT_DOUBLE_EQ(x_low, x_curve);
  EXPECT_GT(y_curve - y_up, 1.0);
  EXPECT_NEAR(y_curve - y_up, y_low - y_curve, 0.02);
  // A step whose points carry no sigma has no band (and nothing breaks).
  for (auto& p : step["points"]) p.erase("mag_sigma_db");
  const std::string without = report_html(r);
  const auto first = without.find("class=\"sigma-band\"");
  ASSERT_NE(first, std::string::npos);  // the phase band
  EXPECT_EQ(without.find("class=\"sigma-band\"", first + 1), std::string::npos);
  EXPECT_GT(first, without.find("<h2>Bode phase</h2>"));
}

namespace {

TEST(Traceability, BlockRecordsStationCalibrationsOperatorHashesAndOverride) {
  const TestConfig test =
      load_test_config(std::string(SWEEPBENCH_SOURCE_DIR) + "/config/tests/sim-short-x.json");
  const BenchConfig bench = TracedBench();
  const Traceability t = ShortRunTraceability(test);
  const nlohmann::json j = traceability_json(t);
  EXPECT_EQ(j["run_uuid"], t.run_uuid);
  EXPECT_EQ(j["run_date_utc"], "2026-12-12");
  EXPECT_EQ(j["station_id"], "ST-03");
  EXPECT_EQ(j["fixture_id"], "FX-12");
  EXPECT_EQ(j["operator"],
            nlohmann::json({{"uid", 1000}, {"user", "alice"}, {"stated", "A. Smith"}}));
  EXPECT_EQ(j["software"]["version"], SWEEPBENCH_VERSION);
  EXPECT_FALSE(j["software"]["build_id"].get<std::string>().empty());
  EXPECT_EQ(j["config_hashes"]["bench"], config_hash(to_json(bench)));
  EXPECT_EQ(j["config_hashes"]["test"], config_hash(test.source));
  EXPECT_EQ(j["config_hashes"]["bench"].get<std::string>().size(), 16u);
  ASSERT_EQ(j["calibrations"].size(), 2u);
  EXPECT_EQ(j["calibrations"][0]["item"], "angle sensor");
  EXPECT_EQ(j["calibrations"][0]["certificate"], "DKD-2026-0456");
  EXPECT_EQ(j["calibrations"][0]["calibrated_on"], "2026-01-15");
  EXPECT_EQ(j["calibrations"][0]["due"], "2027-01-15");
  EXPECT_EQ(j["calibrations"][0]["expired"], false);
  EXPECT_TRUE(j["calibrations"][1]["certificate"].is_null());
  EXPECT_TRUE(j["calibrations"][1]["calibrated_on"].is_null());
  EXPECT_EQ(j["calibrations"][1]["expired"], true);  // due 2026-12-01, run 2026-12-12
  const auto& ov = j["override"]["expired_calibration"];
  EXPECT_EQ(ov["reason"], "recalibration booked for 2026-12-20");
  ASSERT_EQ(ov["expired"].size(), 1u);
  EXPECT_EQ(ov["expired"][0],
            nlohmann::json({{"item", "adc"}, {"serial_number", "ADC-9"}, {"due", "2026-12-01"}}));

  // On its due day a record is still valid; without an override or a station: nulls.
  Traceability plain = make_traceability(BenchConfig{}, test, CalendarDate{2026, 12, 1}, "u");
  const nlohmann::json p = traceability_json(plain);
  EXPECT_TRUE(p["station_id"].is_null());
  EXPECT_TRUE(p["fixture_id"].is_null());
  EXPECT_TRUE(p["override"].is_null());
  EXPECT_TRUE(p["operator"]["uid"].is_null());
  EXPECT_TRUE(p["operator"]["stated"].is_null());
  EXPECT_EQ(p["calibrations"], nlohmann::json::array());
  plain.calibrations = bench.calibrations;
  EXPECT_EQ(traceability_json(plain)["calibrations"][1]["expired"], false);

  // report.json carries it beside the run id, and the unit's firmware and revision.
  RunFacts facts;
  facts.run_id = "r";
  facts.state = "done";
  facts.traceability = t;
  const nlohmann::json report = report_json(facts, test, {});
  EXPECT_EQ(report["traceability"], j);
  EXPECT_TRUE(report["unit"].contains("firmware"));
  EXPECT_TRUE(report["unit"].contains("revision"));
  facts.traceability.reset();
  EXPECT_TRUE(report_json(facts, test, {})["traceability"].is_null());
}

TEST(Traceability, RunUuidsAreRandomVersion4) {
  std::set<std::string> seen;
  for (int i = 0; i < 200; ++i) {
    const std::string u = random_uuid_v4();
    EXPECT_TRUE(sweepbench::testing::is_uuid_v4(u)) << u;
    seen.insert(u);
  }
  EXPECT_EQ(seen.size(), 200u);
}

TEST(Traceability, OperatorUidResolvesToTheUserName) {
  // This process' own user, as `id -un` names it.
  FILE* pipe = ::popen("id -un", "r");
  ASSERT_NE(pipe, nullptr);
  char buf[256] = {};
  const bool got = std::fgets(buf, sizeof buf, pipe) != nullptr;
  ::pclose(pipe);
  ASSERT_TRUE(got);
  std::string expected = buf;
  while (!expected.empty() && (expected.back() == '\n' || expected.back() == '\r'))
    expected.pop_back();
  const auto name = user_name(static_cast<std::uint32_t>(::getuid()));
  ASSERT_TRUE(name.has_value());
  EXPECT_EQ(*name, expected);
  EXPECT_EQ(user_name(0), std::optional<std::string>("root"));
}

// Nothing a person would have to parse: no JSON object (raw or HTML-escaped), no inf or nan.
void ExpectNoRawValues(const std::string& html) {
  EXPECT_EQ(html.find("{\""), std::string::npos);
  EXPECT_EQ(html.find("{&quot;"), std::string::npos);
  EXPECT_EQ(html.find("-inf"), std::string::npos);
  EXPECT_EQ(html.find(">inf"), std::string::npos);
  EXPECT_EQ(html.find("nan "), std::string::npos);
  EXPECT_EQ(html.find(">nan"), std::string::npos);
}

TEST(ReportHtml, EveryFactIsALabelledRowWithUnitsAndTheTraceability) {
  const fs::path dir =
      fs::temp_directory_path() / ("sweepbench-report-rows-" + std::to_string(::getpid()));
  const ShortRun run = RunShortSimulatedTest(dir);
  fs::remove_all(dir);
  const std::string& h = run.html;
  EXPECT_THAT(h, HasSubstr("<tr><th>Sweep</th><td>logarithmic, 2 - 40 Hz in 4 s, pre-roll 1 s, "
                           "post-roll 0.5 s</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><th>Amplitude</th><td>20 deg/s</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><th>Analysed band</th><td>3 - 35 Hz, 200 points</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><th>Wall time</th><td>5.5 s</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><th>Unit</th><td>IMU-PAPER-1 s/n SIM-0001"));
  // Counters as a table, a row each.
  EXPECT_THAT(h, HasSubstr("<tr><td>imu</td><td>lost samples</td><td>0</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><td>imu</td><td>bad crc</td><td>1</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><td>adc</td><td>overruns</td><td>0</td></tr>"));
  // Margins with their limit's unit.
  EXPECT_THAT(
      h, ::testing::ContainsRegex("<td>min_bandwidth_hz</td><td>pass</td><td>[0-9.]+ Hz</td>"));
  EXPECT_THAT(
      h, ::testing::ContainsRegex("<td>gains\\[0\\][^<]*</td><td>pass</td><td>[0-9.]+ dB</td>"));
  // The traceability block.
  const auto& t = run.report["traceability"];
  EXPECT_THAT(h, HasSubstr("<h2>Traceability</h2>"));
  EXPECT_THAT(
      h, HasSubstr("<tr><th>Run UUID</th><td>" + t["run_uuid"].get<std::string>() + "</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><th>Station</th><td>ST-03</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><th>Fixture</th><td>FX-12</td></tr>"));
  EXPECT_THAT(h,
              HasSubstr("<tr><th>Operator</th><td>alice (uid 1000); stated: A. Smith</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><th>Bench config hash</th><td>" +
                           t["config_hashes"]["bench"].get<std::string>() + "</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><th>Override</th><td>run with expired calibrations, reason: "
                           "recalibration booked for 2026-12-20; expired: adc s/n ADC-9 (due "
                           "2026-12-01)</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><td>angle sensor</td><td>AS-778</td><td>DKD-2026-0456</td>"
                           "<td>2026-01-15</td><td>2027-01-15</td><td>valid</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><td>adc</td><td>ADC-9</td><td>none</td><td>not given</td>"
                           "<td>2026-12-01</td><td>EXPIRED</td></tr>"));
  ExpectNoRawValues(h);

  // A sweep without its rolls says so in words; a report without traceability says it has none.
  nlohmann::json r = run.report;
  r["test"]["sweep"].erase("preroll_s");
  r["test"]["sweep"].erase("postroll_s");
  r["test"]["sweep"]["law"] = "linear";
  r.erase("traceability");
  const std::string h2 = report_html(r);
  EXPECT_THAT(h2, HasSubstr("<td>linear, 2 - 40 Hz in 4 s, pre-roll and post-roll as the test "
                            "config defaults them</td>"));
  EXPECT_THAT(h2, HasSubstr("Not recorded in this report."));
  ExpectNoRawValues(h2);
}

TEST(ReportHtml, CrossAxisWithoutSignalIsBelowTheNoiseFloorNotMinusInfinity) {
  const fs::path dir =
      fs::temp_directory_path() / ("sweepbench-report-noise-" + std::to_string(::getpid()));
  const ShortRun run = RunShortSimulatedTest(dir);
  fs::remove_all(dir);
  nlohmann::json r = run.report;
  const double inf = std::numeric_limits<double>::infinity();
  // y: nothing at all (a noiseless channel: ratio and floor exactly 0, "resolved", -inf dB);
  // z: below a real floor (no resolved point, the bound only).
  r["steps"][0]["coupling"] = {
      {"y",
       {{"axis", "y"},
        {"noise_floor_pct", 0.0},
        {"bound_pct", 0.0},
        {"max", {{"f_hz", 10.0}, {"ratio_pct", 0.0}, {"ratio_db", -inf}}},
        {"at",
         {{{"f_hz", 10.0},
           {"ratio_pct", 0.0},
           {"ratio_db", -inf},
           {"noise_floor_pct", 0.0},
           {"resolved", true},
           {"bound_pct", 0.0}}}},
        {"statement", "max 0 % (-inf dB) at 10 Hz over 3-35 Hz"}}},
      {"z",
       {{"axis", "z"},
        {"noise_floor_pct", 0.21},
        {"bound_pct", 0.84},
        {"max", nullptr},
        {"at",
         {{{"f_hz", 10.0},
           {"ratio_pct", 0.1},
           {"ratio_db", -60.0},
           {"noise_floor_pct", 0.2},
           {"resolved", false},
           {"bound_pct", 0.7}}}},
        {"statement", "below the noise floor (0.21 % median) over 3-35 Hz: coupling < 0.84 %"}}}};
  const std::string h = report_html(r);
  EXPECT_THAT(h, HasSubstr("<tr><td>y</td><td>no signal (0 %)</td><td>no signal (0 %)</td>"
                           "<td>0 %</td><td>no coupling resolved over the band</td></tr>"));
  EXPECT_THAT(h, HasSubstr("<tr><td>z</td><td>below the noise floor (&lt; 0.7 %)</td>"
                           "<td>below the noise floor (&lt; 0.84 %)</td><td>0.21 %</td>"));
  ExpectNoRawValues(h);
}

}  // namespace
