// Analysis of a run directory (`sweepbench analyze --run DIR`): reads config.json and the
// stream files (verifying every block's CRC; a damaged tail is reported and the intact part
// used), lays the streams on their clock-model grids and runs the same analysis as
// `sweepbench analyze` (daemon/analysis/offline_analysis.h: analyze_gridded).
//
// Clock models (DESIGN.md "Time"):
//   IMU  index = the device counter (unwrapped); times = t_strobe_ns when every sample has one
//        (symmetric model), else t_kernel_ns when every sample has one (one_sided), else the
//        host time read just before the read that delivered the sample (one_sided: arrival is
//        the true time plus a latency >= its minimum). After a counter reset only the longest
//        segment is used (reported in notes). The bench's imu.latency_s is subtracted.
//   ADC  index = AngleSample.index (scan slots incl. lost ones); times = the IIO timestamp
//        channel (symmetric), else host arrival (one_sided); adc.latency_s is subtracted.
// Reference: the ADC angle (deg). Response: the IMU's sensitive axis (deg/s).
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "daemon/analysis/offline_analysis.h"
#include "daemon/config/test_config.h"
#include "daemon/record/recorder.h"

namespace sweepbench::daemon {

struct RunStreams {
  GriddedStream reference;  // angle, deg
  GriddedStream response;   // rate, deg/s
  StreamFileReport reference_file;
  StreamFileReport response_file;
  std::string time_source_response;   // "strobe", "kernel" or "host_arrival"
  std::string time_source_reference;  // "iio_timestamp" or "host_arrival"
  std::vector<std::string> notes;
  // The step's mounting sign as recorded (+1 or -1; +1 when the run did not record one). Not
  // applied to `response`: the caller multiplies by it (the daemon does, with its own step).
  int response_sign = 1;
};

// Throws InputError naming the run directory or file on a missing/bad config.json, a missing
// stream, too few samples or an unusable clock. response_axis (0 x, 1 y, 2 z) picks the IMU
// channel for the response; -1 = the recorded stream's sensitive_axis. The response's grid (its
// clock model) is the same for every axis.
// imu_stream: which IMU's stream is the response ("imu", or "imu-<position>" on a bench with
// fixture positions; a name the run did not record is an InputError listing those it did).
RunStreams load_run_streams(const std::string& run_dir, int response_axis = -1,
                            const std::string& imu_stream = "imu");

// The run's reference (its ADC stream) read and laid on its grid once, for every IMU stream and
// axis of the run: load_run_streams is load_run_response(load_run_reference()). Every time is
// counted from origin_ns, the ADC's first sample (host time). Throws InputError as
// load_run_streams for config.json and the ADC stream.
struct RunReference {
  nlohmann::json config;  // the run's config.json
  GriddedStream reference;
  StreamFileReport file;
  std::string time_source;         // "iio_timestamp" or "host_arrival"
  std::vector<std::string> notes;  // the ADC stream's (a damaged tail)
  std::int64_t origin_ns = 0;
};
RunReference load_run_reference(const std::string& run_dir);
// One IMU stream of the run (and channel: response_axis as load_run_streams) against the
// reference already loaded from the same run directory.
RunStreams load_run_response(const std::string& run_dir, const RunReference& reference,
                             int response_axis = -1, const std::string& imu_stream = "imu");
// The IMU streams the run recorded, in name order: {"imu"} or {"imu-P1", "imu-P2", ...}.
std::vector<std::string> run_imu_streams(const std::string& run_dir);

// Sweep range stored by `capture --sweep`, if any (for --f-min/--f-max defaults).
std::optional<std::pair<double, double>> run_sweep_range(const std::string& run_dir);

// The analysis the daemon ran on this run (the test config it recorded in config.json), so that
// `sweepbench analyze --run` repeats it; nullopt for a run recorded by `capture`. Throws
// InputError when config.json cannot be read or its test config does not parse.
std::optional<AnalysisPlan> run_test_analysis(const std::string& run_dir);

// The analyser's options of a test's analysis plan (reference: the table's angle): what the
// daemon and `sweepbench plan` analyse a test's recordings with.
dsp::BodeOptions bode_options(const AnalysisPlan& plan);

}  // namespace sweepbench::daemon
