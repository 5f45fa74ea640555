// daemon/plan/: the unit model's format and errors, the noise density, the candidate scenario,
// and the assessment rule of a candidate (docs/plan.md). The predictions themselves are checked
// against Monte Carlo in tests/accuracy/test_plan_accuracy.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

#include "daemon/plan/planner.h"
#include "daemon/plan/unit_model.h"

namespace plan = sweepbench::daemon::plan;
using nlohmann::json;

namespace {

const std::string kSource = SWEEPBENCH_SOURCE_DIR;

json model_json() {
  return {{"imu", {{"model", "paper"}, {"noise", {{"white_dps", 2e-4}}}}},
          {"reference", {{"quantity", "angle"}, {"rate_hz", 2000.0}, {"noise_deg", 1e-5}}}};
}

sweepbench::daemon::TestConfig paper_test() {
  return sweepbench::daemon::load_test_config(kSource + "/config/tests/sim-paper.json");
}

std::string error_of(const json& j) {
  try {
    plan::parse_unit_model(j, "m.json");
  } catch (const plan::PlanError& e) {
    return e.what();
  }
  return "";
}

TEST(PlanUnitModel, AScenarioServesAsItIsAndItsSweepIsIgnored) {
  const plan::UnitModel m = plan::load_unit_model(kSource + "/sim/scenarios/paper-live.json");
  EXPECT_EQ(m.seed, 20240701u);
  EXPECT_EQ(m.imu["average"], 5);
  EXPECT_EQ(m.reference["quantity"], "angle");
  EXPECT_NE(std::find(m.ignored.begin(), m.ignored.end(), "sweep"), m.ignored.end());
}

TEST(PlanUnitModel, ErrorsNameTheFileAndTheJsonPath) {
  json j = model_json();
  j.erase("imu");
  EXPECT_NE(error_of(j).find("unit model: m.json: imu: missing"), std::string::npos) << error_of(j);
  j = model_json();
  j["reference"]["quantity"] = "rate";
  EXPECT_NE(error_of(j).find("m.json: reference.quantity: must be \"angle\""), std::string::npos)
      << error_of(j);
  j = model_json();
  j["imu"] = 3;
  EXPECT_NE(error_of(j).find("m.json: imu"), std::string::npos) << error_of(j);
  j = model_json();
  j["extra"] = 1;
  EXPECT_NE(error_of(j).find("extra"), std::string::npos) << error_of(j);
  EXPECT_NE(error_of(json::array()).find("m.json"), std::string::npos);
}

TEST(PlanUnitModel, TheModelsSectionsAreCheckedByTheScenarioReaderWithTheirPaths) {
  json j = model_json();
  j["imu"]["average"] = 0;
  const plan::UnitModel m = plan::parse_unit_model(j, "m.json");
  try {
    plan::candidate_scenario(paper_test(), m, 30.0, 1);
    FAIL() << "accepted imu.average 0";
  } catch (const plan::PlanError& e) {
    EXPECT_NE(std::string(e.what()).find("unit model: m.json: imu.average"), std::string::npos)
        << e.what();
  }
  // A 100 Hz IMU cannot see the test's 180 Hz sweep: the test's sweep is named.
  j = model_json();
  j["imu"]["internal_rate_hz"] = 500.0;
  try {
    plan::candidate_scenario(paper_test(), plan::parse_unit_model(j, "m.json"), 30.0, 1);
    FAIL() << "accepted a sweep above the IMU's Nyquist frequency";
  } catch (const plan::PlanError& e) {
    EXPECT_NE(std::string(e.what()).find("the test's sweep"), std::string::npos) << e.what();
  }
}

TEST(PlanUnitModel, TheCandidateScenarioIsTheTestsSweepWithTheCandidatesDuration) {
  const plan::UnitModel m = plan::parse_unit_model(model_json(), "m.json");
  const auto sc = plan::candidate_scenario(paper_test(), m, 30.0, 7);
  EXPECT_EQ(sc.seed, 7u);
  EXPECT_DOUBLE_EQ(sc.sweep.total_duration_s(), 6.0 + 30.0 + 2.0);
  EXPECT_EQ(sc.reference.quantity, sweepbench::sim::ReferenceQuantity::angle);
}

TEST(PlanUnitModel, NoiseDensityAtRestSetsTheWhiteNoise) {
  plan::UnitModel m = plan::parse_unit_model(model_json(), "m.json");
  plan::set_noise_density(m, 1e-5);
  // density = white * sqrt(2 / fs_internal), fs 2 kHz by default
  EXPECT_NEAR(m.imu["noise"]["white_dps"].get<double>(), 1e-5 * std::sqrt(1000.0), 1e-15);
  EXPECT_THROW(plan::set_noise_density(m, std::nan("")), plan::PlanError);
  EXPECT_THROW(plan::set_noise_density(m, -1.0), plan::PlanError);
  EXPECT_THROW(plan::set_noise_density(m, std::numeric_limits<double>::infinity()),
               plan::PlanError);
  m.imu["internal_rate_hz"] = "fast";
  EXPECT_THROW(plan::set_noise_density(m, 1e-5), plan::PlanError);
}

plan::LimitPrediction prediction(const std::string& limit, double sigma, double margin,
                                 const std::string& outcome = "pass") {
  plan::LimitPrediction p;
  p.limit = limit;
  p.sigma = sigma;
  p.margin = margin;
  p.outcome = outcome;
  return p;
}

TEST(PlanAssess, GainsUseTheirToleranceTheOthersTheNominalMargin) {
  const auto test = paper_test();  // gains[0] +-0.5 dB, min_bandwidth_hz 100
  const std::vector<plan::LimitPrediction> nominal = {prediction("min_bandwidth_hz", 0.004, 19.7),
                                                      prediction("gains[0]", 1e-5, 0.49)};
  plan::Candidate c;
  c.analysed = true;
  c.limits = {prediction("min_bandwidth_hz", 1.0, 19.0), prediction("gains[0]", 0.04, 0.45)};
  plan::assess(c, test, nominal, 0.1);
  EXPECT_DOUBLE_EQ(c.limits[0].tolerance, 19.7);
  EXPECT_EQ(c.limits[0].tolerance_basis, "nominal margin");
  EXPECT_DOUBLE_EQ(c.limits[1].tolerance, 0.5);
  EXPECT_EQ(c.limits[1].tolerance_basis, "tolerance_db");
  EXPECT_TRUE(c.meets);
  // One limit's sigma above the fraction, or a limit not passing, or a failed validity check.
  c.limits[1].sigma = 0.06;
  plan::assess(c, test, nominal, 0.1);
  EXPECT_FALSE(c.meets);
  ASSERT_EQ(c.why_not.size(), 1u);
  EXPECT_NE(c.why_not[0].find("gains[0]"), std::string::npos);
  c.limits[1].sigma = 0.01;
  c.limits[0].outcome = "not_evaluated";
  plan::assess(c, test, nominal, 0.1);
  EXPECT_FALSE(c.meets);
  c.limits[0].outcome = "pass";
  sweepbench::daemon::ValidityCheck v;
  v.check = "tracking_error_pct";
  v.ok = false;
  c.validity = {v};
  plan::assess(c, test, nominal, 0.1);
  EXPECT_FALSE(c.meets);
  c.validity.clear();
  plan::assess(c, test, nominal, 0.1);
  EXPECT_TRUE(c.meets);
}

TEST(PlanAssess, ALimitTheModelDoesNotMeetHasNoToleranceAndNeverMeets) {
  const auto test = paper_test();
  const std::vector<plan::LimitPrediction> nominal = {prediction("min_bandwidth_hz", 0.004, -3.0)};
  plan::Candidate c;
  c.analysed = true;
  c.limits = {prediction("min_bandwidth_hz", 0.004, -3.0)};
  plan::assess(c, test, nominal, 1.0);
  EXPECT_FALSE(c.meets);
  EXPECT_TRUE(std::isinf(c.limits[0].fraction));
  plan::Candidate none;
  none.problem = "no sweep";
  plan::assess(none, test, nominal, 0.1);
  EXPECT_FALSE(none.meets);
  EXPECT_NE(none.why_not.at(0).find("no sweep"), std::string::npos);
}

TEST(PlanOptionsCheck, BadOptionsAreRejectedBeforeAnythingIsSimulated) {
  plan::PlanInputs in;
  in.test = paper_test();
  in.model = plan::parse_unit_model(model_json(), "m.json");
  for (double f : {0.0, -0.1, 1.5, std::nan(""), std::numeric_limits<double>::infinity()}) {
    plan::PlanOptions o;
    o.max_sigma_fraction = f;
    EXPECT_THROW(plan::plan_sweep(in, o), plan::PlanError) << f;
  }
  plan::PlanOptions o;
  o.min_duration_s = std::nan("");
  EXPECT_THROW(plan::plan_sweep(in, o), plan::PlanError);
  o = {};
  o.recordings = 0;
  EXPECT_THROW(plan::plan_sweep(in, o), plan::PlanError);
}

}  // namespace
