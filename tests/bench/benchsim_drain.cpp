// benchsim_drain: plain readers that drain a live benchsim's IMU pty, IMU CAN socket and IIO
// FIFO for a while and count what arrived (scripts/bench_benchsim.sh; BENCHMARKS.md
// "benchsim throughput"). Deliberately not our drivers: the pty is framed with
// drivers::reference_decode, CAN frames are read field by field from the DESIGN.md default
// layout, IIO scans with drivers/iio_scan.h. With --sweep-s it first commands a log sweep over
// Modbus (libmodbus client) so the devices evaluate a moving table.
//
//   benchsim_drain --endpoints E.json --seconds 60 [--sweep-s 55]
//
// Prints one JSON line: per stream frames/samples, lost (counter or timestamp gaps), CRC
// errors / bad frames, and the reader's own CPU time. Exit 0, or 1 if a stream could not be
// opened.
#include <fcntl.h>
#include <linux/can.h>
#include <modbus/modbus.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <termios.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "drivers/iio_scan.h"
#include "drivers/imu_frame_codec.h"
#include "drivers/monotonic_clock.h"
#include "drivers/register_map.h"

namespace {

std::string read_attr(const std::string& dir, const std::string& rel) {
  std::ifstream in(dir + "/" + rel);
  std::string s;
  std::getline(in, s);
  return s;
}

struct PtyStats {
  std::uint64_t bytes = 0, frames = 0, lost = 0, bad_bytes = 0;
};
struct CanStats {
  std::uint64_t packets = 0, bad_packets = 0, unknown_id = 0, samples = 0, lost = 0;
};
struct IioStats {
  std::uint64_t scans = 0, lost = 0;
};

bool command_sweep(const nlohmann::json& ep, double sweep_s) {
  namespace tp = sweepbench::drivers::table_points;
  const auto map = sweepbench::drivers::RegisterMap::generic();
  modbus_t* ctx = modbus_new_tcp(ep.at("modbus_tcp").at("host").get<std::string>().c_str(),
                                 ep.at("modbus_tcp").at("port").get<int>());
  modbus_set_slave(ctx, 1);
  bool ok = modbus_connect(ctx) == 0;
  auto put = [&](std::string_view name, double v) {
    const auto& p = map.at(name);
    const auto regs = sweepbench::drivers::encode(p, v);
    ok = ok &&
         modbus_write_registers(ctx, p.address, static_cast<int>(regs.size()), regs.data()) >= 0;
  };
  put(tp::sweep_mode, 0);
  put(tp::amplitude_unit, 1);
  put(tp::f_start_hz, 1.0);
  put(tp::f_end_hz, 180.0);
  put(tp::duration_s, sweep_s);
  put(tp::amplitude, 10.0);
  put(tp::preroll_s, 1.0);
  put(tp::postroll_s, 0.5);
  put(tp::command, 1);
  modbus_close(ctx);
  modbus_free(ctx);
  return ok;
}

}  // namespace

int main(int argc, char** argv) {
  std::string endpoints_path;
  double seconds = 60.0;
  double sweep_s = 0.0;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--endpoints")
      endpoints_path = argv[i + 1];
    else if (a == "--seconds")
      seconds = std::stod(argv[i + 1]);
    else if (a == "--sweep-s")
      sweep_s = std::stod(argv[i + 1]);
    else {
      std::fprintf(stderr, "benchsim_drain: unknown option %s\n", a.c_str());
      return 2;
    }
  }
  if (endpoints_path.empty()) {
    std::fprintf(stderr, "usage: benchsim_drain --endpoints E.json [--seconds S] [--sweep-s S]\n");
    return 2;
  }
  const auto ep = nlohmann::json::parse(std::ifstream(endpoints_path));

  // Open every stream first, then command motion, so nothing moving is missed.
  int pty = -1, can = -1, iio = -1;
  if (ep.contains("imu_serial_pty")) {
    pty = open(ep["imu_serial_pty"].get<std::string>().c_str(), O_RDONLY | O_NOCTTY | O_NONBLOCK);
    if (pty < 0) return std::perror("open pty"), 1;
    tcflush(pty, TCIFLUSH);
  }
  if (ep.contains("imu_can_socket")) {
    can = socket(AF_UNIX, SOCK_SEQPACKET, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, ep["imu_can_socket"].get<std::string>().c_str(),
                 sizeof addr.sun_path - 1);
    if (connect(can, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0)
      return std::perror("connect can"), 1;
  }
  std::optional<sweepbench::drivers::IioScanLayout> layout;
  std::int64_t iio_period_ns = 0;
  if (ep.contains("iio_dir")) {
    const std::string dir = ep["iio_dir"];
    std::vector<sweepbench::drivers::IioChannel> ch;
    ch.push_back(
        {"voltage0",
         static_cast<std::uint32_t>(std::stoul(read_attr(dir, "scan_elements/in_voltage0_index"))),
         sweepbench::drivers::parse_iio_scan_type(
             read_attr(dir, "scan_elements/in_voltage0_type"))});
    ch.push_back(
        {"timestamp",
         static_cast<std::uint32_t>(std::stoul(read_attr(dir, "scan_elements/in_timestamp_index"))),
         sweepbench::drivers::parse_iio_scan_type(
             read_attr(dir, "scan_elements/in_timestamp_type"))});
    layout.emplace(ch);
    iio_period_ns =
        static_cast<std::int64_t>(1e9 / std::stod(read_attr(dir, "sampling_frequency")) + 0.5);
    std::ofstream(dir + "/buffer/enable") << "1\n";
    iio = open(ep["iio_device"].get<std::string>().c_str(), O_RDONLY | O_NONBLOCK);
    if (iio < 0) return std::perror("open iio"), 1;
  }
  if (sweep_s > 0 && ep.contains("modbus_tcp") && !command_sweep(ep, sweep_s)) {
    std::fprintf(stderr, "benchsim_drain: could not command the sweep over Modbus\n");
    return 1;
  }

  PtyStats ps;
  CanStats cs;
  IioStats is;
  std::vector<std::uint8_t> pty_bytes, iio_bytes;
  std::optional<std::uint16_t> pty_prev;
  std::optional<std::uint16_t> can_prev[3];
  std::optional<std::int64_t> iio_prev;
  const std::int64_t end =
      sweepbench::drivers::monotonic_ns() + static_cast<std::int64_t>(seconds * 1e9);
  std::uint8_t buf[16384];
  while (sweepbench::drivers::monotonic_ns() < end) {
    pollfd p[3] = {{pty, POLLIN, 0}, {can, POLLIN, 0}, {iio, POLLIN, 0}};
    if (poll(p, 3, 50) <= 0) continue;
    if (pty >= 0 && (p[0].revents & POLLIN)) {
      const ssize_t r = read(pty, buf, sizeof buf);
      if (r > 0) {
        ps.bytes += static_cast<std::uint64_t>(r);
        pty_bytes.insert(pty_bytes.end(), buf, buf + r);
        std::size_t i = 0;
        while (i + 20 <= pty_bytes.size()) {
          const auto f = sweepbench::drivers::reference_decode(&pty_bytes[i]);
          if (!f) {
            ++i;
            ++ps.bad_bytes;
            continue;
          }
          const auto c = static_cast<std::uint16_t>(f->counter);
          if (pty_prev) ps.lost += static_cast<std::uint16_t>(c - *pty_prev - 1);
          pty_prev = c;
          ++ps.frames;
          i += 20;
        }
        pty_bytes.erase(pty_bytes.begin(), pty_bytes.begin() + static_cast<std::ptrdiff_t>(i));
      }
    }
    if (can >= 0 && (p[1].revents & POLLIN)) {
      for (;;) {
        can_frame f{};
        const ssize_t r = recv(can, &f, sizeof f, MSG_DONTWAIT);
        if (r < 0) break;
        if (r == 0) {
          close(can);
          can = -1;
          break;
        }
        ++cs.packets;
        if (r != sizeof f || f.can_dlc != 8) {
          ++cs.bad_packets;
          continue;
        }
        const canid_t id = f.can_id & CAN_SFF_MASK;
        if (id < 0x101 || id > 0x103) {
          ++cs.unknown_id;
          continue;
        }
        const auto c = static_cast<std::uint16_t>(f.data[0] | (f.data[1] << 8));
        auto& prev = can_prev[id - 0x101];
        if (prev) cs.lost += static_cast<std::uint16_t>(c - *prev - 1);
        prev = c;
        if (id == 0x103) ++cs.samples;  // z closes a sample of the default layout
      }
    }
    if (iio >= 0 && (p[2].revents & POLLIN)) {
      const ssize_t r = read(iio, buf, sizeof buf);
      if (r > 0) {
        iio_bytes.insert(iio_bytes.end(), buf, buf + r);
        const std::size_t n = layout->scan_bytes();
        const auto* ts = layout->find("timestamp");
        const std::size_t ts_at = ts == &layout->channels()[0] ? 0 : 1;
        std::size_t i = 0;
        for (; i + n <= iio_bytes.size(); i += n) {
          std::int64_t v[2];
          layout->decode(&iio_bytes[i], v);
          if (iio_prev) {
            const std::int64_t gap = v[ts_at] - *iio_prev;
            if (gap > iio_period_ns + iio_period_ns / 2)
              is.lost += static_cast<std::uint64_t>((gap + iio_period_ns / 2) / iio_period_ns - 1);
          }
          iio_prev = v[ts_at];
          ++is.scans;
        }
        iio_bytes.erase(iio_bytes.begin(), iio_bytes.begin() + static_cast<std::ptrdiff_t>(i));
      }
    }
  }
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  const double cpu_s = static_cast<double>(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
                       1e-6 * static_cast<double>(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
  nlohmann::json out = {{"seconds", seconds},
                        {"reader_cpu_s", cpu_s},
                        {"imu_serial",
                         {{"bytes", ps.bytes},
                          {"frames", ps.frames},
                          {"lost", ps.lost},
                          {"bad_bytes", ps.bad_bytes}}},
                        {"imu_can",
                         {{"packets", cs.packets},
                          {"samples", cs.samples},
                          {"lost", cs.lost},
                          {"bad_packets", cs.bad_packets},
                          {"unknown_id", cs.unknown_id}}},
                        {"iio", {{"scans", is.scans}, {"lost", is.lost}}}};
  std::printf("%s\n", out.dump().c_str());
  return 0;
}
