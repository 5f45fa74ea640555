// Verdicts and margins per limit, and the report files rendered from report.json.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "daemon/report.h"

namespace {

using namespace sweepbench::daemon;
using ::testing::HasSubstr;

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
