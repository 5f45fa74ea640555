#include "sim/sim_iio_device.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <climits>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "drivers/threads.h"

namespace sweepbench::sim {
namespace {
namespace fs = std::filesystem;

std::string format_g(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}
}  // namespace

SimIioDevice::SimIioDevice(BenchWorld& world, const Scenario& scenario,
                           const DeviceScenario& devices, std::string dir,
                           std::string device_path)
    : world_(world),
      scenario_(scenario),
      faults_(devices.faults.adc),
      dir_(std::move(dir)),
      device_path_(std::move(device_path)),
      // Same seed streams as ReferenceSensor (adc_model.cpp) for the same scenario.
      noise_(NoiseSpec{scenario.reference.noise_rms, 0.0, 0.0},
             derive_seed(derive_seed(scenario.seed, 2), 200)),
      adc_noise_(derive_seed(derive_seed(scenario.seed, 2), 201)) {
  if (scenario.reference.quantity != ReferenceQuantity::angle || !scenario.reference.adc)
    throw std::runtime_error("iio: the scenario's reference is not an angle through an ADC");
  const AdcSpec& adc = *scenario.reference.adc;
  const IioTransport& variant = devices.transports.iio;
  if (!variant.voltage_type.empty()) {
    voltage_type_ = drivers::parse_iio_scan_type(variant.voltage_type);  // checked by the parser
  } else {
    voltage_type_.is_signed = true;
    voltage_type_.real_bits = static_cast<unsigned>(adc.bits);
    voltage_type_.storage_bits = adc.bits <= 16 ? 16 : 32;
  }
  with_timestamp_channel_ = variant.timestamp;
  extra_channels_ = variant.extra_channels;
  std::error_code ec;
  fs::create_directories(fs::path(dir_) / "scan_elements", ec);
  fs::create_directories(fs::path(dir_) / "buffer", ec);
  fs::create_directories(fs::path(device_path_).parent_path(), ec);
  write_attr("name", "benchsim-adc");
  write_attr(variant.sampling_frequency_attr, format_g(scenario.reference.rate_hz));
  write_attr(variant.scale_attr, format_g(adc.scale_mv_per_lsb()));
  write_attr("in_voltage0_offset", "0");
  write_attr("current_timestamp_clock", "monotonic");
  write_attr("scan_elements/in_voltage0_en", "1");
  write_attr("scan_elements/in_voltage0_index", "0");
  write_attr("scan_elements/in_voltage0_type", drivers::format_iio_scan_type(voltage_type_));
  for (int k = 1; k <= extra_channels_; ++k) {
    const std::string ch = "scan_elements/in_voltage" + std::to_string(k);
    write_attr(ch + "_en", "1");  // as a previous user of the device left it
    write_attr(ch + "_index", std::to_string(k));
    write_attr(ch + "_type", "le:s16/16>>0");
  }
  if (with_timestamp_channel_) {
    write_attr("scan_elements/in_timestamp_en", "1");
    write_attr("scan_elements/in_timestamp_index", std::to_string(extra_channels_ + 1));
    write_attr("scan_elements/in_timestamp_type", "le:s64/64>>0");
  }
  write_attr("buffer/enable", "0");
  write_attr("buffer/length", std::to_string(devices.transports.iio.buffer_length));
  unlink(device_path_.c_str());
  if (mkfifo(device_path_.c_str(), 0660) != 0)
    throw std::runtime_error("iio: cannot create FIFO " + device_path_ + ": " +
                             std::strerror(errno));
}

SimIioDevice::~SimIioDevice() {
  stop();
  if (fifo_fd_ >= 0) close(fifo_fd_);
  unlink(device_path_.c_str());
}

void SimIioDevice::start() {
  thread_ = std::thread([this] {
    (void)drivers::apply_thread_spec(drivers::ThreadId::sim_iio);
    run();
  });
}

void SimIioDevice::stop() {
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
}

SimIioDevice::Stats SimIioDevice::stats() const {
  return Stats{sampled_.load(), written_.load(), overrun_.load()};
}

std::string SimIioDevice::read_attr(const std::string& rel) const {
  std::ifstream in(fs::path(dir_) / rel);
  std::string s;
  std::getline(in, s);
  return s;
}

void SimIioDevice::write_attr(const std::string& rel, const std::string& value) const {
  std::ofstream out(fs::path(dir_) / rel, std::ios::trunc);
  out << value << '\n';
  if (!out) throw std::runtime_error("iio: cannot write " + (fs::path(dir_) / rel).string());
}

// Re-reads buffer/enable; on a 0 -> 1 edge latches channels and length. Returns enabled.
bool SimIioDevice::enable_edge() {
  const bool now_enabled = read_attr("buffer/enable") == "1";
  if (now_enabled && !enabled_) {
    with_voltage_ = read_attr("scan_elements/in_voltage0_en") == "1";
    with_timestamp_ =
        with_timestamp_channel_ && read_attr("scan_elements/in_timestamp_en") == "1";
    std::vector<drivers::IioChannel> channels;
    if (with_voltage_) channels.push_back({"voltage0", 0, voltage_type_});
    extras_enabled_ = 0;
    for (int k = 1; k <= extra_channels_; ++k) {
      if (read_attr("scan_elements/in_voltage" + std::to_string(k) + "_en") != "1") continue;
      channels.push_back({"voltage" + std::to_string(k), static_cast<std::uint32_t>(k),
                          drivers::parse_iio_scan_type("le:s16/16>>0")});
      ++extras_enabled_;
    }
    if (with_timestamp_)
      channels.push_back({"timestamp", static_cast<std::uint32_t>(extra_channels_ + 1),
                          drivers::parse_iio_scan_type("le:s64/64>>0")});
    layout_.reset();
    if (!channels.empty()) layout_.emplace(channels);
    try {
      capacity_scans_ = std::max<std::size_t>(2, std::stoul(read_attr("buffer/length")));
    } catch (const std::exception&) {
      capacity_scans_ = 4096;
    }
    pending_.clear();
  }
  if (!now_enabled) pending_.clear();
  enabled_ = now_enabled;
  return enabled_;
}

void SimIioDevice::run() {
  const ReferenceSpec& ref = scenario_.reference;
  const AdcSpec& adc = *ref.adc;
  const double nominal_s = 1.0 / ref.rate_hz;
  SteadyTicker ticker(1'000'000);
  std::int64_t ticks = 0;
  std::vector<std::uint8_t> scan;
  while (!stopping_) {
    ticker.wait();
    lateness_ = ticker.lateness();
    if (ticks++ % 10 == 0) enable_edge();
    const double now = world_.now_s();
    for (;;) {
      const double t_k = ref.clock.host_time_s(next_k_, nominal_s);
      if (t_k > now) break;
      ++next_k_;
      if (t_k < 0.0) continue;
      // The reference channel of adc_model.h: the angle at t_k - delay_s, sensed noise, then
      // the analog input noise and the converter.
      const double sensed = world_.table_state(t_k - ref.delay_s).angle_deg + noise_.next(t_k);
      double volts = sensed / adc.gain_deg_per_v + adc.offset_v;
      if (adc.noise_v > 0.0) volts += adc.noise_v * adc_noise_.normal();
      const std::int32_t raw = adc.volts_to_raw(volts);
      ++sampled_;
      if (!enabled_ || !layout_) continue;
      if (t_k >= faults_.overrun_at_s && t_k < faults_.overrun_at_s + faults_.overrun_s) {
        ++overrun_;
        continue;
      }
      const std::size_t scan_bytes = layout_->scan_bytes();
      if (pending_.size() / scan_bytes >= capacity_scans_) {
        ++overrun_;
        continue;
      }
      std::int64_t values[kMaxExtraChannels + 2];
      std::size_t n = 0;
      if (with_voltage_) values[n++] = raw;
      for (int k = 0; k < extras_enabled_; ++k) values[n++] = -1 - k;  // a recognisable pattern
      if (with_timestamp_) values[n++] = world_.monotonic_ns(t_k);
      scan.resize(scan_bytes);
      layout_->encode(values, scan.data());
      pending_.insert(pending_.end(), scan.begin(), scan.end());
    }
    if (!enabled_ || pending_.empty()) continue;
    if (fifo_fd_ < 0) {
      fifo_fd_ = open(device_path_.c_str(), O_WRONLY | O_NONBLOCK | O_CLOEXEC);
      if (fifo_fd_ < 0) continue;  // ENXIO: no reader yet; scans wait in the buffer
    }
    // Whole scans only, so a reader never sees half a scan at a write boundary.
    const std::size_t scan_bytes = layout_->scan_bytes();
    const std::size_t want = std::min<std::size_t>(pending_.size(), (PIPE_BUF / scan_bytes) * scan_bytes);
    std::size_t done = 0;
    while (done < pending_.size()) {
      const std::size_t chunk = std::min(want, pending_.size() - done);
      const ssize_t w = write(fifo_fd_, pending_.data() + done, chunk);
      if (w <= 0) {
        if (w < 0 && errno == EPIPE) {  // reader gone: its buffered scans go with it
          close(fifo_fd_);
          fifo_fd_ = -1;
          pending_.clear();
          done = 0;
        }
        break;
      }
      done += static_cast<std::size_t>(w);
      written_ += static_cast<std::uint64_t>(w) / scan_bytes;
    }
    pending_.erase(pending_.begin(), pending_.begin() + static_cast<std::ptrdiff_t>(done));
  }
}

}  // namespace sweepbench::sim
