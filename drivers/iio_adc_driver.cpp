#include "drivers/iio_adc_driver.h"

#include <fcntl.h>
#include <poll.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <vector>

#include "drivers/monotonic_clock.h"

namespace sweepbench::drivers {

namespace {

namespace fs = std::filesystem;

// Reads a sysfs attribute (first line, trailing newline stripped); nullopt if it is absent.
std::optional<std::string> read_attr(const std::string& path) {
  std::ifstream in(path);
  if (!in) return std::nullopt;
  std::string line;
  std::getline(in, line);
  return line;
}

std::string require_attr(const std::string& path) {
  auto v = read_attr(path);
  if (!v) throw std::runtime_error(path + ": cannot read");
  return *v;
}

void write_attr(const std::string& path, const std::string& value) {
  std::ofstream out(path, std::ios::trunc);
  out << value << '\n';
  out.flush();
  if (!out) throw std::runtime_error(path + ": cannot write '" + value + "'");
}

double parse_number(const std::string& path, const std::string& text) {
  try {
    std::size_t used = 0;
    const double v = std::stod(text, &used);
    if (!std::isfinite(v)) throw std::invalid_argument("not finite");
    return v;
  } catch (const std::exception&) {
    throw std::runtime_error(path + ": '" + text + "' is not a number");
  }
}

}  // namespace

IioAdcDriver::IioAdcDriver(std::string name, IioAdcOptions options)
    : name_(std::move(name)),
      options_(std::move(options)),
      counters_({"scans", "overruns", "short_reads", "read_errors", "disconnects", "ring_overruns",
                 "timeouts"}),
      ring_(options_.ring_capacity) {}

IioAdcDriver::~IioAdcDriver() {
  deactivate();
}

std::string IioAdcDriver::attr_path(const std::string& rel) const {
  return (fs::path(options_.sysfs_dir) / rel).string();
}

// The kernel's generic name of a channel: "voltage0" -> "voltage" (its type, without the index).
static std::string channel_type_name(const std::string& channel) {
  std::size_t end = channel.size();
  while (end > 0 && channel[end - 1] >= '0' && channel[end - 1] <= '9') --end;
  return channel.substr(0, end);
}

std::optional<std::string> IioAdcDriver::first_attr(const std::vector<std::string>& names,
                                                    std::string& used) const {
  for (const std::string& n : names) {
    if (auto v = read_attr(attr_path(n))) {
      used = n;
      return v;
    }
  }
  return std::nullopt;
}

DeviceStatus IioAdcDriver::configure() {
  try {
    if (!fs::is_directory(options_.sysfs_dir))
      throw std::runtime_error(options_.sysfs_dir + ": no such IIO device directory");
    const fs::path scan_dir = fs::path(options_.sysfs_dir) / "scan_elements";
    if (!fs::is_directory(scan_dir))
      throw std::runtime_error(scan_dir.string() + ": no scan_elements directory");
    // Channels and the length can only change while the buffer is disabled (the kernel answers
    // EBUSY otherwise), so disable it first: a previous user may have left it running.
    write_attr(attr_path("buffer/enable"), "0");
    const bool has_timestamp = fs::exists(scan_dir / "in_timestamp_en");
    if (options_.timestamp == IioTimestampMode::required && !has_timestamp)
      throw std::runtime_error((scan_dir / "in_timestamp_en").string() +
                               ": no such channel (adc.timestamp is \"required\")");
    uses_timestamp_ = has_timestamp && options_.timestamp != IioTimestampMode::off;
    if (uses_timestamp_) {
      const std::string clock_file = attr_path("current_timestamp_clock");
      const std::string clock = require_attr(clock_file);
      if (clock != "monotonic")
        throw std::runtime_error(clock_file + ": timestamp clock is '" + clock +
                                 "', sweepbench needs 'monotonic' (write it there first, or set "
                                 "adc.timestamp \"off\" to time scans by their reads)");
    }
    // Enable what the run needs, and only that, so the scan layout is known: our voltage
    // channel, the timestamp when used; every other *_en is written 0.
    const std::string voltage_en = "in_" + options_.channel + "_en";
    if (!fs::exists(scan_dir / voltage_en))
      throw std::runtime_error((scan_dir / voltage_en).string() + ": no such channel");
    for (const auto& entry : fs::directory_iterator(scan_dir)) {
      const std::string file = entry.path().filename().string();
      if (file.size() < 3 || file.substr(file.size() - 3) != "_en") continue;
      const bool want = file == voltage_en || (uses_timestamp_ && file == "in_timestamp_en");
      write_attr(entry.path().string(), want ? "1" : "0");
      if (read_attr(entry.path().string()) != std::optional<std::string>(want ? "1" : "0"))
        throw std::runtime_error(entry.path().string() + ": wrote " + (want ? "1" : "0") +
                                 " but it reads back otherwise");
    }
    std::vector<IioChannel> channels;
    auto add_channel = [&](const std::string& ch) {
      const std::string prefix = (scan_dir / ("in_" + ch)).string();
      IioChannel c;
      c.name = ch;
      const std::string index_file = prefix + "_index";
      c.scan_index = static_cast<std::uint32_t>(parse_number(index_file, require_attr(index_file)));
      const std::string type_file = prefix + "_type";
      try {
        c.type = parse_iio_scan_type(require_attr(type_file));
      } catch (const std::invalid_argument& e) {
        throw std::runtime_error(type_file + ": " + e.what());
      }
      channels.push_back(c);
    };
    add_channel(options_.channel);
    if (channels.back().type.repeat != 1)
      throw std::runtime_error((scan_dir / ("in_" + options_.channel + "_type")).string() + ": " +
                               format_iio_scan_type(channels.back().type) +
                               " repeats the value; sweepbench reads one angle per scan");
    if (uses_timestamp_) add_channel("timestamp");
    layout_.emplace(channels);
    voltage_value_ = layout_->find(options_.channel)->first_value;
    timestamp_value_.reset();
    if (uses_timestamp_) timestamp_value_ = layout_->find("timestamp")->first_value;

    // The kernel's names, most specific first: per channel, per channel type, per device.
    const std::string type = channel_type_name(options_.channel);
    const std::vector<std::string> freq_names = {"in_" + options_.channel + "_sampling_frequency",
                                                 "in_" + type + "_sampling_frequency",
                                                 "sampling_frequency"};
    const auto freq = first_attr(freq_names, sampling_frequency_attr_);
    if (!freq)
      throw std::runtime_error(options_.sysfs_dir + ": no sampling frequency (none of " +
                               freq_names[0] + ", " + freq_names[1] + ", " + freq_names[2] + ")");
    const std::string freq_file = attr_path(sampling_frequency_attr_);
    sampling_frequency_hz_ = parse_number(freq_file, *freq);
    if (sampling_frequency_hz_ <= 0.0)
      throw std::runtime_error(freq_file + ": sampling frequency must be > 0");
    if (options_.scale_mv_per_lsb) {
      scale_mv_per_lsb_ = *options_.scale_mv_per_lsb;
    } else {
      const std::vector<std::string> names = {"in_" + options_.channel + "_scale",
                                              "in_" + type + "_scale"};
      std::string used;
      const auto v = first_attr(names, used);
      if (!v)
        throw std::runtime_error(options_.sysfs_dir + ": no scale (none of " + names[0] + ", " +
                                 names[1] + "; or set adc.scale_mv_per_lsb)");
      scale_mv_per_lsb_ = parse_number(attr_path(used), *v);
    }
    if (options_.offset_lsb) {
      offset_lsb_ = *options_.offset_lsb;
    } else {
      std::string used;
      const auto v = first_attr({"in_" + options_.channel + "_offset", "in_" + type + "_offset"},
                                used);
      offset_lsb_ = v ? parse_number(attr_path(used), *v) : 0.0;
    }
    write_attr(attr_path("buffer/length"), std::to_string(options_.buffer_length_scans));
  } catch (const std::exception& e) {
    state_ = LifecycleState::error;
    return DeviceStatus::failure(name_ + ": iio: " + e.what());
  }
  state_ = LifecycleState::inactive;
  return DeviceStatus::success();
}

DeviceStatus IioAdcDriver::activate() {
  if (state_ != LifecycleState::inactive)
    return DeviceStatus::failure(name_ + ": activate in state " + to_string(state_.load()));
  // Open before enabling: a FIFO's writer finds a reader, and a real node is ready to drain
  // the kernel buffer from the first scan.
  fd_ = ::open(options_.device_path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd_ < 0)
    return DeviceStatus::failure(name_ + ": iio: " + options_.device_path + ": " +
                                 std::strerror(errno));
  try {
    write_attr(attr_path("buffer/enable"), "1");
  } catch (const std::exception& e) {
    ::close(fd_);
    fd_ = -1;
    return DeviceStatus::failure(name_ + ": iio: " + e.what());
  }
  next_index_ = 0;
  last_timestamp_ns_ = -1;
  stopping_ = false;
  link_status_ = IoStatus::ok;
  thread_ = std::thread([this] { run(); });
  state_ = LifecycleState::active;
  return DeviceStatus::success();
}

DeviceStatus IioAdcDriver::deactivate() {
  stopping_ = true;
  if (thread_.joinable()) thread_.join();
  DeviceStatus status;
  if (state_ == LifecycleState::active) {
    try {
      write_attr(attr_path("buffer/enable"), "0");
    } catch (const std::exception& e) {
      status = DeviceStatus::failure(name_ + ": iio: " + e.what());
    }
    state_ = LifecycleState::inactive;
  }
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
  return status;
}

void IioAdcDriver::handle_scan(const std::uint8_t* scan, std::int64_t before, std::int64_t after) {
  std::int64_t values[8];
  std::vector<std::int64_t> big;
  std::int64_t* v = values;
  if (layout_->value_count() > 8) {
    big.resize(layout_->value_count());
    v = big.data();
  }
  layout_->decode(scan, v);
  AngleSample s;
  s.t_host_before_ns = before;
  s.t_host_after_ns = after;
  s.raw = static_cast<std::int32_t>(v[voltage_value_]);
  s.angle_deg = ((static_cast<double>(s.raw) + offset_lsb_) * scale_mv_per_lsb_ * 1e-3 -
                 options_.feedback_offset_v) *
                options_.gain_deg_per_v;
  if (timestamp_value_) {
    s.t_device_ns = v[*timestamp_value_];
    if (last_timestamp_ns_ >= 0) {
      // Scans the kernel dropped show as a gap of whole periods in the timestamp channel.
      const double periods =
          static_cast<double>(s.t_device_ns - last_timestamp_ns_) * 1e-9 * sampling_frequency_hz_;
      if (periods >= 1.5) {
        const auto k = static_cast<std::uint64_t>(std::llround(periods));
        counters_.add(kOverruns, k - 1);
        next_index_ += k - 1;
      }
    }
    last_timestamp_ns_ = s.t_device_ns;
  }
  s.index = next_index_++;
  counters_.add(kScans);
  if (!ring_.try_push(s)) counters_.add(kRingOverruns);
}

void IioAdcDriver::run() {
  (void)apply_thread_spec(ThreadId::adc_iio);
  const std::size_t scan_bytes = layout_->scan_bytes();
  std::vector<std::uint8_t> buffer(std::max<std::size_t>(65536 / scan_bytes, 1) * scan_bytes);
  std::size_t held = 0;  // bytes of an incomplete scan kept from the previous read
  std::int64_t last_data_ns = monotonic_ns();
  const std::int64_t stall_ns = std::int64_t{options_.stall_timeout_ms} * 1'000'000;
  while (!stopping_) {
    pollfd pfd{fd_, POLLIN, 0};
    const int rc = poll(&pfd, 1, 50);
    const std::int64_t now = monotonic_ns();
    if (rc > 0 && (pfd.revents & POLLIN)) {
      const std::int64_t before = monotonic_ns();
      const ssize_t n = ::read(fd_, buffer.data() + held, buffer.size() - held);
      const std::int64_t after = monotonic_ns();
      if (n > 0) {
        held += static_cast<std::size_t>(n);
        const std::size_t whole = held / scan_bytes;
        for (std::size_t i = 0; i < whole; ++i)
          handle_scan(buffer.data() + i * scan_bytes, before, after);
        const std::size_t rest = held - whole * scan_bytes;
        if (rest) {
          counters_.add(kShortReads);
          std::memmove(buffer.data(), buffer.data() + whole * scan_bytes, rest);
        }
        held = rest;
        last_data_ns = after;
        link_status_ = IoStatus::ok;
        continue;
      }
      if (n < 0 && errno != EAGAIN && errno != EINTR) counters_.add(kReadErrors);
    } else if (rc > 0 && (pfd.revents & POLLHUP)) {
      // A FIFO whose writer closed: EOF until a writer comes back (benchsim restarting).
      // Keep polling slowly; a real IIO node does not hang up while the device exists.
      if (link_status_ != IoStatus::disconnected) counters_.add(kDisconnects);
      link_status_ = IoStatus::disconnected;
      timespec ts{0, 50'000'000};
      nanosleep(&ts, nullptr);
    }
    if (now - last_data_ns > stall_ns && link_status_ == IoStatus::ok) {
      counters_.add(kTimeouts);
      link_status_ = IoStatus::timeout;
    }
  }
}

}  // namespace sweepbench::drivers
