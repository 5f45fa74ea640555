// End to end (benchsim live + sweepbenchd + its control socket): traceability.
// - a bench whose ADC calibration is past due refuses a run before anything moves: the reply
//   names the record ("calibration of adc s/n ADC-9 expired on 2020-01-01"), no run directory
//   exists, the table never started;
// - the same request with "override": {"expired_calibration": reason} runs to its verdict, and
//   report.json records the override (reason, the expired record);
// - report.json's traceability carries the station, the fixture, the operator (this test's own
//   uid and user name, and the stated name), a v4 run UUID beside the run id, the software
//   version and build id, the bench and test config hashes; report.html shows them.
// Every wait is bounded; no test asserts a wall-clock time.
#include <gtest/gtest.h>
#include <poll.h>
#include <pwd.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>

#include "tests/support/text_shapes.h"
#include "tests/support/daemon_fixture.h"

namespace {

using namespace sweepbench::testing::daemon_e2e;
namespace fs = std::filesystem;
using Json = nlohmann::json;

// This process' user name, as the daemon must resolve its uid.
std::string own_user_name() {
  const passwd* pw = ::getpwuid(::getuid());
  return pw != nullptr && pw->pw_name != nullptr ? pw->pw_name : "";
}

// One request line on a fresh connection to the daemon's socket, its reply line back (null
// after 10 s or when the daemon closes).
Json request(const std::string& socket_path, const Json& req) {
  const std::string reply = raw_request(socket_path, req.dump() + "\n", 10000);
  return reply.empty() ? Json() : Json::parse(reply);
}

// The serial sim bench with a station, a fixture and its reference chain's calibrations: the
// angle sensor's valid for ages, the ADC's ran out on 2020-01-01.
class TraceabilityTest : public DaemonTest {
 protected:
  void adjust_bench(Json& b) const override {
    b["station_id"] = "ST-E2E";
    b["fixture_id"] = "FX-7";
    b["calibrations"] = Json::parse(R"([
      {"item": "angle sensor", "serial_number": "AS-1", "certificate": "CERT-1",
       "calibrated_on": "2019-06-01", "due": "9999-12-31"},
      {"item": "adc", "serial_number": "ADC-9", "due": "2020-01-01"}
    ])");
  }
  Json run_request() const { return {{"cmd", "run"}, {"test", shipped_test()}, {"source", "e2e"}}; }
};

TEST_F(TraceabilityTest, ExpiredCalibrationIsRefusedBeforeAnythingMoves) {
  const Json r = request(socket_, run_request());
  ASSERT_TRUE(r.is_object()) << slurp(dir_.path() / "daemon.log");
  EXPECT_FALSE(r["ok"].get<bool>());
  const std::string e = r["error"];
  EXPECT_NE(e.find("calibration of adc s/n ADC-9 expired on 2020-01-01"), std::string::npos) << e;
  EXPECT_EQ(e.find("AS-1"), std::string::npos) << e;  // the valid record is not named
  // The CLI's run is refused the same way (exit 2).
  const Cmd c = cli("run " + write_test(shipped_test()) + " --wait");
  EXPECT_EQ(c.code, 2) << c.out << c.err;
  EXPECT_NE(c.err.find("calibration of adc s/n ADC-9 expired on 2020-01-01"), std::string::npos)
      << c.err;
  // An override without a reason is no override.
  Json blank = run_request();
  blank["override"] = {{"expired_calibration", " "}};
  const Json rb = request(socket_, blank);
  ASSERT_TRUE(rb.is_object());
  EXPECT_FALSE(rb["ok"].get<bool>());
  EXPECT_NE(rb["error"].get<std::string>().find("override.expired_calibration"), std::string::npos);
  // Nothing started: no run directory, the table idle with no sweep behind it.
  EXPECT_TRUE(!fs::exists(runs()) || fs::is_empty(runs()));
  EXPECT_EQ(table("state"), 0.0);
  EXPECT_EQ(table("elapsed_s"), 0.0);
  EXPECT_EQ(status()["state"], "idle");
}

TEST_F(TraceabilityTest, OverriddenRunGoesAheadAndReportRecordsTheTraceability) {
  Json req = run_request();
  req["operator"] = "QA night shift";
  req["override"] = {{"expired_calibration", "ADC recalibration booked, ticket 4711"}};
  const Json r = request(socket_, req);
  ASSERT_TRUE(r.is_object());
  ASSERT_TRUE(r["ok"].get<bool>()) << r.dump() << slurp(dir_.path() / "daemon.log");
  const std::string run_id = r["run_id"];
  ASSERT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 60000))
      << slurp(dir_.path() / "daemon.log");
  const fs::path run = runs() / run_id;
  const Json report = Json::parse(std::ifstream(run / "report.json"));
  EXPECT_EQ(report["state"], "done") << report["reason"];
  EXPECT_EQ(report["verdict"], "pass");

  const Json& t = report["traceability"];
  ASSERT_TRUE(t.is_object()) << report.dump(1).substr(0, 2000);
  EXPECT_EQ(t["station_id"], "ST-E2E");
  EXPECT_EQ(t["fixture_id"], "FX-7");
  EXPECT_EQ(t["operator"]["uid"], ::getuid());
  EXPECT_EQ(t["operator"]["user"], own_user_name());
  EXPECT_FALSE(own_user_name().empty());
  EXPECT_EQ(t["operator"]["stated"], "QA night shift");
  const std::string uuid = t["run_uuid"];
  EXPECT_TRUE(sweepbench::testing::is_uuid_v4(uuid)) << uuid;
  EXPECT_EQ(report["run_id"], run_id);  // the run id stays beside the UUID
  EXPECT_EQ(t["software"]["version"], report["software_version"]);
  EXPECT_FALSE(t["software"]["build_id"].get<std::string>().empty());
  EXPECT_TRUE(sweepbench::testing::is_lower_hex_of_length(
      t["config_hashes"]["bench"].get<std::string>(), 16));
  EXPECT_EQ(t["config_hashes"]["test"], report["config_hash"]);
  ASSERT_EQ(t["calibrations"].size(), 2u);
  EXPECT_EQ(t["calibrations"][0]["serial_number"], "AS-1");
  EXPECT_EQ(t["calibrations"][0]["expired"], false);
  EXPECT_EQ(t["calibrations"][1]["serial_number"], "ADC-9");
  EXPECT_EQ(t["calibrations"][1]["expired"], true);
  const Json& ov = t["override"]["expired_calibration"];
  EXPECT_EQ(ov["reason"], "ADC recalibration booked, ticket 4711");
  ASSERT_EQ(ov["expired"].size(), 1u);
  EXPECT_EQ(ov["expired"][0]["serial_number"], "ADC-9");
  EXPECT_EQ(ov["expired"][0]["due"], "2020-01-01");

  // The run directory's config.json names the same UUID; report.html shows the block.
  const Json config = Json::parse(std::ifstream(run / "config.json"));
  EXPECT_EQ(config["run_uuid"], uuid);
  const std::string html = slurp(run / "report.html");
  EXPECT_NE(html.find("<tr><th>Run UUID</th><td>" + uuid + "</td></tr>"), std::string::npos);
  EXPECT_NE(html.find("<tr><th>Station</th><td>ST-E2E</td></tr>"), std::string::npos);
  EXPECT_NE(html.find("ADC recalibration booked, ticket 4711"), std::string::npos);
  EXPECT_EQ(html.find("{&quot;"), std::string::npos);

  // A second run, through the CLI's options for the same two fields, gets a UUID of its own.
  const Cmd c = cli("run " + write_test(shipped_test()) +
                    " --wait --json --operator 'QA day shift'"
                    " --override-expired-calibration 'ticket 4712'");
  EXPECT_EQ(c.code, 0) << c.out << c.err;
  ASSERT_TRUE(wait_status([](const Json& s) { return !s["active"].get<bool>(); }, 60000));
  std::string second_id;
  for (const auto& e : fs::directory_iterator(runs()))
    if (e.path().filename() != run_id) second_id = e.path().filename().string();
  ASSERT_FALSE(second_id.empty());
  const Json second = Json::parse(std::ifstream(runs() / second_id / "report.json"));
  EXPECT_NE(second["traceability"]["run_uuid"], uuid);
  EXPECT_EQ(second["traceability"]["operator"]["stated"], "QA day shift");
  EXPECT_EQ(second["traceability"]["override"]["expired_calibration"]["reason"], "ticket 4712");
}

}  // namespace
