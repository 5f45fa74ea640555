#include "daemon/analysis/run_analysis.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include "dsp/clock_model.h"

namespace sweepbench::daemon {

namespace {

namespace fs = std::filesystem;

nlohmann::json read_config(const std::string& run_dir) {
  const fs::path path = fs::path(run_dir) / "config.json";
  std::ifstream in(path);
  if (!in) throw InputError(path.string() + ": cannot open (not a run directory?)");
  try {
    return nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw InputError(path.string() + ": invalid JSON: " + e.what());
  }
}

// Lays (index, value) on the clock fitted to (fit_index, fit_t): the samples whose time is
// known (all of them, or those with a strobe edge). index is increasing.
GriddedStream grid(const std::string& path, const std::vector<double>& index,
                   const std::vector<double>& value, const std::vector<double>& fit_index,
                   const std::vector<double>& t_s, dsp::DelayModel model,
                   std::vector<std::string>& notes) {
  if (fit_index.size() < 16)
    throw InputError(path + ": only " + std::to_string(fit_index.size()) + " timed samples");
  dsp::ClockFitOptions o;
  o.delay_model = model;
  // Indexed by the device's own counter (or slot from its timestamps), the device clock is
  // continuous within a segment: a counter reset still splits it, but a run of late arrivals
  // (a starved reader, a sender catching up in a burst) is one-sided delay, not a time jump.
  o.detect_steps = false;
  dsp::ClockFit fit;
  try {
    fit = dsp::fit_clock(fit_index, t_s, o);
  } catch (const std::invalid_argument& e) {
    throw InputError(path + ": clock fit: " + e.what());
  }
  // After a counter reset the index restarts: keep the primary (longest) segment only.
  std::size_t first = 0, count = fit_index.size();
  if (fit.segments.size() > 1) {
    const auto& seg = fit.segments[fit.primary_segment];
    first = seg.first;
    count = seg.count;
    notes.push_back(path + ": " + std::to_string(fit.segments.size()) +
                    " clock segments (counter reset or time jump); using the longest, " +
                    std::to_string(count) + " of " + std::to_string(fit_index.size()) + " samples");
  }
  const double i0 = fit_index[first];
  const double i1 = fit_index[first + count - 1];
  GriddedStream out;
  const dsp::ClockLine& line = fit.segments.size() > 1 ? fit.segments[fit.primary_segment].line
                                                       : static_cast<const dsp::ClockLine&>(fit);
  out.grid = {line.time_s(i0), line.period_s};
  out.values.assign(static_cast<std::size_t>(i1 - i0) + 1,
                    std::numeric_limits<double>::quiet_NaN());
  std::size_t placed = 0;
  for (std::size_t k = 0; k < index.size(); ++k) {
    if (index[k] < i0 || index[k] > i1) continue;
    out.values[static_cast<std::size_t>(index[k] - i0)] = value[k];
    ++placed;
  }
  StreamSummary& s = out.summary;
  s.path = path;
  s.samples = placed;
  s.lost = out.values.size() - placed;
  s.period_s = line.period_s;
  s.rate_hz = 1.0 / line.period_s;
  s.jitter_s = line.jitter_s;
  s.offset_uncertainty_s = line.offset_uncertainty_s;
  s.period_uncertainty_s = line.period_uncertainty_s;
  s.t_ref_s = line.time_s(line.index_ref);
  s.t_first_s = line.time_s(i0);
  s.t_last_s = line.time_s(i1);
  s.clock_steps = fit.steps.size();
  return out;
}

std::string stream_file(const nlohmann::json& config, const std::string& run_dir,
                        const std::string& name) {
  const auto& streams = config.at("streams");
  if (!streams.contains(name))
    throw InputError(run_dir + "/config.json: no \"" + name + "\" stream in this run");
  return (fs::path(run_dir) / streams[name].at("file").get<std::string>()).string();
}

// A host or device instant in s from origin_ns (one origin for both streams keeps the seconds
// small: CLOCK_MONOTONIC ns -> s), less the transport's latency.
double stream_s(std::int64_t ns, std::int64_t origin_ns, double latency_s) {
  return static_cast<double>(ns - origin_ns) * 1e-9 - latency_s;
}

// A stream file, block CRCs checked: a damaged tail is a note (the intact part is used), a
// stream without samples an error.
template <typename Stream>
Stream read_checked(Stream (*read)(const std::string&), const std::string& path,
                    std::vector<std::string>& notes) {
  Stream st;
  try {
    st = read(path);
  } catch (const std::runtime_error& e) {
    throw InputError(e.what());
  }
  const StreamFileReport& r = st.report;
  if (!r.complete)
    notes.push_back(r.path + ": damaged tail ignored after " + std::to_string(r.records) +
                    " intact records (" + r.problem + ")");
  if (st.samples.empty()) throw InputError(path + ": no samples");
  return st;
}

// The response: the IMU's channel `axis` on its clock model. The time basis, best first: strobe
// edges (the sample instants themselves; the few samples whose edge was missed are placed by
// the clock the others give), kernel receive times, host read times. Arrival times carry the
// transport latency (imu.latency_s).
void grid_response(const RateStream& imu, const nlohmann::json& imu_desc,
                   const std::string& imu_path, int axis, double imu_latency_s,
                   std::int64_t origin_ns, RunStreams& out) {
  const auto strobed = static_cast<std::size_t>(std::count_if(
      imu.samples.begin(), imu.samples.end(), [](const auto& s) { return s.t_strobe_ns >= 0; }));
  const bool use_strobe = strobed >= 16 && strobed * 100 >= imu.samples.size() * 99;
  const bool all_kernel = std::all_of(imu.samples.begin(), imu.samples.end(),
                                      [](const auto& s) { return s.t_kernel_ns >= 0; });
  out.time_source_response = use_strobe ? "strobe" : all_kernel ? "kernel" : "host_arrival";
  if (strobed > 0 && !use_strobe)
    out.notes.push_back(imu_path + ": only " + std::to_string(strobed) + " of " +
                        std::to_string(imu.samples.size()) +
                        " samples have a strobe edge; timed by their arrival instead");
  const double strobe_offset_s = imu_desc.value("strobe_offset_s", 0.0);
  std::vector<double> index, v, fit_index, t;
  index.reserve(imu.samples.size());
  for (const auto& s : imu.samples) {
    index.push_back(static_cast<double>(s.counter));
    v.push_back(s.rate_dps[axis]);
    if (use_strobe) {
      if (s.t_strobe_ns < 0) continue;
      fit_index.push_back(index.back());
      t.push_back(stream_s(s.t_strobe_ns, origin_ns, strobe_offset_s));
    } else {
      fit_index.push_back(index.back());
      t.push_back(
          stream_s(all_kernel ? s.t_kernel_ns : s.t_host_before_ns, origin_ns, imu_latency_s));
    }
  }
  out.response =
      grid(imu_path, index, v, fit_index, t,
           use_strobe ? dsp::DelayModel::symmetric : dsp::DelayModel::one_sided, out.notes);
  out.response.summary.time_basis = out.time_source_response;
  if (const auto nominal = imu_desc.value("nominal_rate_hz", nlohmann::json()); nominal.is_number())
    out.response.summary.drift_ppm =
        (out.response.summary.period_s * nominal.get<double>() - 1.0) * 1e6;
}

// The reference: the ADC angle on its clock model, timed by the IIO timestamp channel when
// every scan has one, else by host arrival less adc.latency_s.
void grid_reference(const AngleStream& adc, const nlohmann::json& adc_desc,
                    const std::string& adc_path, double adc_latency_s, std::int64_t origin_ns,
                    RunStreams& out) {
  const bool adc_ts = std::all_of(adc.samples.begin(), adc.samples.end(),
                                  [](const auto& s) { return s.t_device_ns >= 0; });
  out.time_source_reference = adc_ts ? "iio_timestamp" : "host_arrival";
  std::vector<double> index, v, t;
  for (const auto& s : adc.samples) {
    index.push_back(static_cast<double>(s.index));
    t.push_back(stream_s(adc_ts ? s.t_device_ns : s.t_host_before_ns, origin_ns, adc_latency_s));
    v.push_back(s.angle_deg);
  }
  out.reference = grid(adc_path, index, v, index, t,
                       adc_ts ? dsp::DelayModel::symmetric : dsp::DelayModel::one_sided, out.notes);
  out.reference.summary.time_basis = out.time_source_reference;
  if (const auto nominal = adc_desc.value("sampling_frequency_hz", nlohmann::json());
      nominal.is_number())
    out.reference.summary.drift_ppm =
        (out.reference.summary.period_s * nominal.get<double>() - 1.0) * 1e6;
}

}  // namespace

std::optional<std::pair<double, double>> run_sweep_range(const std::string& run_dir) {
  const nlohmann::json config = read_config(run_dir);
  const auto& sweep =
      config.value("capture", nlohmann::json::object()).value("sweep", nlohmann::json());
  if (!sweep.is_object()) return std::nullopt;
  const double a = sweep.at("f_start_hz").get<double>();
  const double b = sweep.at("f_end_hz").get<double>();
  return std::make_pair(std::min(a, b), std::max(a, b));
}

dsp::BodeOptions bode_options(const AnalysisPlan& a) {
  dsp::BodeOptions o;
  o.method = a.method;
  o.reference = dsp::ReferenceQuantity::angle;
  o.f_min_hz = a.f_min_hz;
  o.f_max_hz = a.f_max_hz;
  o.n_points = a.points;
  return o;
}

std::optional<AnalysisPlan> run_test_analysis(const std::string& run_dir) {
  const nlohmann::json config = read_config(run_dir);
  if (!config.contains("test") || !config["test"].is_object()) return std::nullopt;
  try {
    return parse_test_config(config["test"], (fs::path(run_dir) / "config.json").string()).analysis;
  } catch (const std::invalid_argument& e) {
    throw InputError(e.what());
  }
}

std::vector<std::string> run_imu_streams(const std::string& run_dir) {
  const nlohmann::json config = read_config(run_dir);
  std::vector<std::string> names;
  const auto streams = config.find("streams");
  if (streams == config.end() || !streams->is_object()) return names;
  for (auto it = streams->begin(); it != streams->end(); ++it)
    if (it.key() == "imu" || it.key().rfind("imu-", 0) == 0) names.push_back(it.key());
  return names;
}

RunStreams load_run_streams(const std::string& run_dir, int response_axis,
                            const std::string& imu_stream) {
  return load_run_response(run_dir, load_run_reference(run_dir), response_axis, imu_stream);
}

RunReference load_run_reference(const std::string& run_dir) {
  RunReference ref;
  ref.config = read_config(run_dir);
  try {
    const std::string adc_path = stream_file(ref.config, run_dir, "adc");
    const auto& adc_desc = ref.config["streams"]["adc"];
    const AngleStream adc = read_checked(&read_angle_stream, adc_path, ref.notes);
    ref.file = adc.report;
    ref.origin_ns = adc.samples.front().t_host_before_ns;
    RunStreams gridded;
    grid_reference(adc, adc_desc, adc_path, adc_desc.value("latency_s", 0.0), ref.origin_ns,
                   gridded);
    ref.reference = std::move(gridded.reference);
    ref.time_source = gridded.time_source_reference;
    ref.notes.insert(ref.notes.end(), gridded.notes.begin(), gridded.notes.end());
  } catch (const nlohmann::json::exception& e) {
    throw InputError(run_dir + "/config.json: " + e.what());
  }
  return ref;
}

RunStreams load_run_response(const std::string& run_dir, const RunReference& ref, int response_axis,
                             const std::string& imu_stream) {
  const nlohmann::json& config = ref.config;
  RunStreams out;
  out.reference = ref.reference;
  out.reference_file = ref.file;
  out.time_source_reference = ref.time_source;
  out.notes = ref.notes;
  try {
    if (!config.contains("streams") || !config["streams"].contains(imu_stream)) {
      std::string recorded;
      for (const auto& n : run_imu_streams(run_dir)) recorded += (recorded.empty() ? "" : ", ") + n;
      throw InputError(run_dir + ": no IMU stream \"" + imu_stream + "\" recorded (" +
                       (recorded.empty() ? std::string("none") : "recorded: " + recorded) + ")");
    }
    const std::string imu_path = stream_file(config, run_dir, imu_stream);
    const auto& imu_desc = config["streams"][imu_stream];
    const std::string axis_name = imu_desc.value("sensitive_axis", std::string("x"));
    const int axis = response_axis >= 0 && response_axis <= 2 ? response_axis
                     : axis_name == "y"                       ? 1
                     : axis_name == "z"                       ? 2
                                                              : 0;
    if (const auto it = imu_desc.find("sign"); it != imu_desc.end() && it->is_number_integer())
      out.response_sign = it->get<std::int64_t>() < 0 ? -1 : 1;
    const RateStream imu = read_checked(&read_rate_stream, imu_path, out.notes);
    out.response_file = imu.report;
    grid_response(imu, imu_desc, imu_path, axis, imu_desc.value("latency_s", 0.0), ref.origin_ns,
                  out);
  } catch (const nlohmann::json::exception& e) {
    throw InputError(run_dir + "/config.json: " + e.what());
  }
  return out;
}

}  // namespace sweepbench::daemon
