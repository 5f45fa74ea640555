// A run's traceability block (daemon/report/traceability.h).
#include "daemon/report/traceability.h"

#include <fcntl.h>
#include <pwd.h>
#include <sys/random.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#ifndef SWEEPBENCH_BUILD_ID
#define SWEEPBENCH_BUILD_ID "unknown"
#endif

namespace sweepbench::daemon {

namespace {

using Json = nlohmann::json;

Json text_or_null(const std::string& s) {
  return s.empty() ? Json(nullptr) : Json(s);
}

// n random bytes from getrandom(2), or from /dev/urandom where the kernel has no getrandom.
bool random_bytes(unsigned char* out, std::size_t n) {
  std::size_t got = 0;
  while (got < n) {
    const ssize_t r = ::getrandom(out + got, n - got, 0);
    if (r > 0) {
      got += static_cast<std::size_t>(r);
      continue;
    }
    if (r < 0 && errno == EINTR) continue;
    break;
  }
  if (got == n) return true;
  const int fd = ::open("/dev/urandom", O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  got = 0;
  while (got < n) {
    const ssize_t r = ::read(fd, out + got, n - got);
    if (r > 0) {
      got += static_cast<std::size_t>(r);
    } else if (!(r < 0 && errno == EINTR)) {
      break;
    }
  }
  ::close(fd);
  return got == n;
}

Json calibration_json(const CalibrationRecord& c, const CalendarDate& run_date) {
  return {{"item", c.item},
          {"serial_number", c.serial_number},
          {"certificate", text_or_null(c.certificate)},
          {"calibrated_on", c.calibrated_on ? Json(c.calibrated_on->iso()) : Json(nullptr)},
          {"due", c.due.iso()},
          {"expired", c.expired_on(run_date)}};
}

}  // namespace

std::optional<std::string> user_name(std::uint32_t uid) {
  long size = ::sysconf(_SC_GETPW_R_SIZE_MAX);
  if (size <= 0) size = 4096;
  std::vector<char> buffer(static_cast<std::size_t>(size));
  for (int attempt = 0; attempt < 8; ++attempt) {
    passwd entry{};
    passwd* found = nullptr;
    const int rc =
        ::getpwuid_r(static_cast<uid_t>(uid), &entry, buffer.data(), buffer.size(), &found);
    if (rc == ERANGE) {
      buffer.resize(buffer.size() * 2);
      continue;
    }
    if (rc != 0 || found == nullptr || found->pw_name == nullptr) return std::nullopt;
    return std::string(found->pw_name);
  }
  return std::nullopt;
}

Traceability make_traceability(const BenchConfig& bench, const TestConfig& test,
                               const CalendarDate& run_date, std::string run_uuid) {
  Traceability t;
  t.run_uuid = std::move(run_uuid);
  t.run_date = run_date;
  t.station_id = bench.station_id;
  t.fixture_id = bench.fixture_id;
  t.calibrations = bench.calibrations;
  t.bench_config_hash = config_hash(to_json(bench));
  t.test_config_hash = config_hash(test.source);
  return t;
}

Json traceability_json(const Traceability& t) {
  Json calibrations = Json::array();
  for (const auto& c : t.calibrations) calibrations.push_back(calibration_json(c, t.run_date));
  const OperatorIdentity& op = t.operator_identity;
  Json override_json = nullptr;
  if (t.calibration_override) {
    Json expired = Json::array();
    for (const auto& c : t.calibration_override->expired)
      expired.push_back(
          {{"item", c.item}, {"serial_number", c.serial_number}, {"due", c.due.iso()}});
    override_json = {{"expired_calibration",
                      {{"reason", t.calibration_override->reason}, {"expired", expired}}}};
  }
  return {{"run_uuid", t.run_uuid},
          {"run_date_utc", t.run_date.iso()},
          {"station_id", text_or_null(t.station_id)},
          {"fixture_id", text_or_null(t.fixture_id)},
          {"operator",
           {{"uid", op.uid ? Json(*op.uid) : Json(nullptr)},
            {"user", op.user ? Json(*op.user) : Json(nullptr)},
            {"stated", text_or_null(op.stated)}}},
          {"software", {{"version", SWEEPBENCH_VERSION}, {"build_id", build_id()}}},
          {"config_hashes", {{"bench", t.bench_config_hash}, {"test", t.test_config_hash}}},
          {"calibrations", calibrations},
          {"override", override_json}};
}

Json traceability_json(const std::optional<Traceability>& t) {
  return t ? traceability_json(*t) : Json(nullptr);
}

std::string random_uuid_v4() {
  std::array<unsigned char, 16> b{};
  if (!random_bytes(b.data(), b.size()))
    throw std::runtime_error(std::string("run uuid: no random bytes (getrandom, /dev/urandom): ") +
                             std::strerror(errno));
  b[6] = static_cast<unsigned char>((b[6] & 0x0F) | 0x40);  // version 4
  b[8] = static_cast<unsigned char>((b[8] & 0x3F) | 0x80);  // variant 10xx (RFC 9562)
  std::string out;
  for (std::size_t i = 0; i < b.size(); ++i) {
    if (i == 4 || i == 6 || i == 8 || i == 10) out += '-';
    char hex[3];
    std::snprintf(hex, sizeof hex, "%02x", static_cast<unsigned>(b[i]));
    out += hex;
  }
  return out;
}

const char* build_id() {
  return SWEEPBENCH_BUILD_ID;
}

CalendarDate utc_date(std::time_t t) {
  std::tm tm{};
  gmtime_r(&t, &tm);
  return {tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday};
}

}  // namespace sweepbench::daemon
