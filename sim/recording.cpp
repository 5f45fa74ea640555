#include "sim/recording.h"

#include <cmath>
#include <fstream>
#include <numbers>
#include <stdexcept>

#include "drivers/stream_csv.h"

namespace sweepbench::sim {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;
constexpr double kRadToDeg = 180.0 / std::numbers::pi;

nlohmann::json points_json(const std::vector<TruthPoint>& pts) {
  nlohmann::json arr = nlohmann::json::array();
  for (const auto& p : pts)
    arr.push_back({{"f_hz", p.f_hz}, {"mag_db", p.mag_db}, {"phase_deg", p.phase_deg}});
  return arr;
}

}  // namespace

Truth::Truth(ImuChain imu, double response_latency_s, double reference_delay_s,
             ReferenceQuantity reference_quantity, double f_min_hz, double f_max_hz,
             std::size_t points)
    : imu_(std::move(imu)),
      response_latency_s_(response_latency_s),
      reference_delay_s_(reference_delay_s),
      reference_quantity_(reference_quantity),
      f_min_hz_(f_min_hz),
      f_max_hz_(f_max_hz) {
  if (!(f_min_hz_ > 0.0) || !(f_max_hz_ > f_min_hz_))
    throw std::invalid_argument("truth: need 0 < f_min_hz < f_max_hz");
  points_ = sample(points);
}

std::complex<double> Truth::response(double f_hz) const {
  return imu_.response(f_hz) *
         std::polar(1.0, -kTwoPi * f_hz * (response_latency_s_ - reference_delay_s_));
}

std::vector<TruthPoint> Truth::sample(std::size_t n, bool imu_only) const {
  if (n < 2) throw std::invalid_argument("truth: need at least 2 points");
  const double delay_s =
      imu_.linear_phase_delay_s() + (imu_only ? 0.0 : response_latency_s_ - reference_delay_s_);
  std::vector<TruthPoint> out;
  out.reserve(n);
  const double ratio = std::log(f_max_hz_ / f_min_hz_);
  double prev_rad = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double f =
        i + 1 == n
            ? f_max_hz_
            : f_min_hz_ * std::exp(ratio * static_cast<double>(i) / static_cast<double>(n - 1));
    const std::complex<double> rest = imu_.residual_response(f);
    double rad = std::arg(rest);
    if (i > 0) rad = prev_rad + std::remainder(rad - prev_rad, kTwoPi);
    prev_rad = rad;
    const double mag = std::abs(imu_only ? imu_response(f) : response(f));
    out.push_back({f, 20.0 * std::log10(mag), (rad - kTwoPi * f * delay_s) * kRadToDeg});
  }
  return out;
}

namespace {

// The stamped responses of one IMU over [0, t_end_s]: output stamp + latency + jitter.
std::vector<TimedValue> simulate_response(const ImuSpec& spec, const TableMotion& motion,
                                          double latency_s, double jitter_s,
                                          std::uint64_t noise_seed, std::uint64_t jitter_seed,
                                          ImuChain& chain) {
  ImuSimulator imu(spec, motion.rate_signal(), noise_seed, 0.0);
  RandomSource jitter(jitter_seed);
  chain = imu.chain();
  const double t_end_s = motion.end_s();
  std::vector<TimedValue> out;
  out.reserve(static_cast<std::size_t>(t_end_s * imu.output_rate_nominal_hz()) + 16);
  const int axis = spec.sensitive_axis;
  imu.advance_to(t_end_s, [&](const ImuOutputSample& s) {
    double t = s.host_time_s + latency_s;
    if (jitter_s > 0.0) t += jitter_s * (2.0 * jitter.uniform() - 1.0);
    out.push_back({t, s.rate_dps[axis]});
  });
  return out;
}

Truth scenario_truth(const Scenario& sc, const ImuChain& chain, double latency_s) {
  return Truth(chain, latency_s, sc.reference.delay_s, sc.reference.quantity, sc.sweep.f_min_hz(),
               sc.sweep.f_max_hz());
}

}  // namespace

Recording simulate_recording(const Scenario& sc) {
  const TableMotion motion = sc.table_motion();
  const double t_end_s = motion.end_s();
  std::vector<UnitRecording> units;
  for (const ImuPosition& p : sc.imus) {
    ImuChain chain;
    std::vector<TimedValue> response =
        simulate_response(p.imu, motion, p.latency_s, p.jitter_s, derive_seed(p.seed, 1),
                          derive_seed(p.seed, 3), chain);
    units.push_back(
        {p.position, p.serial_number, std::move(response), scenario_truth(sc, chain, p.latency_s)});
  }
  ImuChain chain;
  std::vector<TimedValue> response;
  if (units.empty())
    response = simulate_response(sc.imu, motion, sc.imu_latency_s, sc.imu_jitter_s,
                                 derive_seed(sc.seed, 1), derive_seed(sc.seed, 3), chain);
  Recording rec{sc.name,
                sc.reference.quantity,
                {},
                units.empty() ? std::move(response) : units.front().response,
                units.empty() ? scenario_truth(sc, chain, sc.imu_latency_s) : units.front().truth,
                std::move(units)};
  ReferenceSensor ref(sc.reference, motion, derive_seed(sc.seed, 2), 0.0);
  rec.reference.reserve(static_cast<std::size_t>(t_end_s * sc.reference.rate_hz) + 16);
  ref.advance_to(t_end_s, [&](const ReferenceSample& s) {
    rec.reference.push_back({s.host_time_s, s.value});
  });
  return rec;
}

nlohmann::json truth_to_json(const Truth& t) {
  const ImuChain& c = t.imu_chain();
  return {{"points", points_json(t.points())},
          {"imu_points", points_json(t.sample(t.points().size(), true))},
          {"model", c.model.describe()},
          {"reference_quantity", to_string(t.reference_quantity())},
          {"f_min_hz", t.f_min_hz()},
          {"f_max_hz", t.f_max_hz()},
          {"response_latency_s", t.response_latency_s()},
          {"reference_delay_s", t.reference_delay_s()},
          {"imu",
           {{"internal_period_host_s", c.internal_period_host_s},
            {"average", c.average},
            {"sensitivity", c.sensitivity},
            {"linear_phase_delay_s", c.linear_phase_delay_s()}}}};
}

void write_samples_csv(const std::vector<TimedValue>& samples, const std::filesystem::path& file) {
  drivers::StreamCsvWriter out(file);
  for (const auto& s : samples) out.append(s.t_s, s.value);
  out.close();
}

namespace {

void make_dir(const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec)
    throw std::runtime_error("recording: cannot create " + dir.string() + ": " + ec.message());
}

void write_json(const nlohmann::json& j, const std::filesystem::path& path) {
  std::ofstream out(path);
  out << j.dump(2) << '\n';
  out.close();
  if (!out) throw std::runtime_error("recording: cannot write " + path.string());
}

}  // namespace

void write_recording_csv(const Recording& rec, const std::filesystem::path& dir) {
  make_dir(dir);
  write_samples_csv(rec.reference, dir / "reference.csv");
  if (rec.units.empty()) {
    write_samples_csv(rec.response, dir / "response.csv");
    nlohmann::json truth = truth_to_json(rec.truth);
    truth["scenario"] = rec.scenario_name;
    write_json(truth, dir / "truth.json");
    return;
  }
  for (const UnitRecording& u : rec.units) {
    const std::filesystem::path unit_dir = dir / "units" / u.position;
    make_dir(unit_dir);
    write_samples_csv(u.response, unit_dir / "response.csv");
    nlohmann::json truth = truth_to_json(u.truth);
    truth["scenario"] = rec.scenario_name;
    truth["position"] = u.position;
    truth["serial_number"] = u.serial_number;
    write_json(truth, unit_dir / "truth.json");
  }
}

}  // namespace sweepbench::sim
