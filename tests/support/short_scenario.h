// The short simulated bench the end-to-end tests share (benchsim live, tests/sim and tests/e2e):
// a 4 s log sweep 2 -> 40 Hz (1 s preroll, 0.5 s postroll) at 20 deg/s on a table limited to
// 5 deg, 300 deg/s, 1e5 deg/s^2 and 100 Hz; the angle reference through a 16-bit ADC at 2 kHz on
// the IIO FIFO; the paper IMU at 2 kHz internal, average 5, decimation 5 (400 Hz out) behind
// 1 ms +- 0.2 ms of transport latency. Seed 7. The schema: docs/scenario.md.
//
// A test changes what it needs with a JSON merge patch (RFC 7386: an object merges key by key,
// null removes a key), e.g. short_scenario("x", R"({"transports": {"imu_can": {}}})"), or on the
// returned JSON.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

namespace sweepbench::testing {

inline nlohmann::json short_scenario(const std::string& name, const std::string& patch = "{}") {
  nlohmann::json j = nlohmann::json::parse(R"({
    "seed": 7,
    "sweep": {"kind": "log", "f_start_hz": 2, "f_end_hz": 40, "duration_s": 4,
              "preroll_s": 1.0, "postroll_s": 0.5},
    "table": {"amplitude": 20, "amplitude_unit": "deg/s", "ramp_s": 0.2,
              "limits": {"max_angle_deg": 5, "max_rate_dps": 300, "max_accel_dps2": 100000,
                         "f_max_hz": 100}},
    "reference": {"quantity": "angle", "rate_hz": 2000,
                  "adc": {"bits": 16, "range_v": 10, "gain_deg_per_v": 1}},
    "imu": {"model": {"preset": "paper"}, "internal_rate_hz": 2000, "average": 5,
            "decimation": 5, "latency_s": 0.001, "jitter_s": 0.0002},
    "transports": {"iio": {}}
  })");
  j["name"] = name;
  j.merge_patch(nlohmann::json::parse(patch));
  return j;
}

}  // namespace sweepbench::testing
