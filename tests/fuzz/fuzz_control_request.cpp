// The control socket's request handling on arbitrary bytes, with no bench and no run: a line
// goes through parse_control_request() (limits, UTF-8, numbers, field types) and, when it is a
// run request, its "test" through parse_test_config(); every reply is serialised as the socket
// would. Invariants: nothing but std::bad_alloc escapes; a refusal is {"ok": false, "error":
// printable ASCII}; a serialised reply is one line that parses back; an accepted request met
// the byte-level limits; an accepted test config holds only values the table can take. Each
// input is also tried as the "test" object of a run request, so the config reader sees the
// same arbitrary JSON.
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <string_view>

#include "daemon/config/test_config.h"
#include "daemon/service/control_request.h"

namespace {

using namespace sweepbench::daemon;
using Json = nlohmann::json;

#define FUZZ_CHECK(cond)       \
  do {                         \
    if (!(cond)) std::abort(); \
  } while (0)

bool printable_ascii(const std::string& s) {
  for (const char c : s)
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) > 0x7E) return false;
  return true;
}

void check_wire(const Json& reply) {
  const std::string wire = serialize_reply(reply);
  FUZZ_CHECK(!wire.empty() && wire.back() == '\n');
  FUZZ_CHECK(wire.find('\n') == wire.size() - 1);
  const Json back = Json::parse(wire, nullptr, /*allow_exceptions=*/false);
  FUZZ_CHECK(back.is_object());
}

bool fits_table_float(double x) {
  return std::isfinite(x) && std::fabs(x) <= FLT_MAX && (x == 0.0 || std::fabs(x) >= FLT_MIN);
}

void check_test_config(const ControlRequest& r) {
  try {
    const TestConfig t = parse_test_config(r.test, r.source);
    FUZZ_CHECK(!t.serial_number.empty() && t.serial_number.size() <= kMaxSerialNumberBytes);
    FUZZ_CHECK(!t.steps.empty());
    for (const AxisStep& s : t.steps) {
      FUZZ_CHECK(s.axis >= 0 && s.axis <= 2);
      FUZZ_CHECK(s.sign == 1 || s.sign == -1);
    }
    const SweepPlan& s = t.sweep;
    for (const double x :
         {s.f_start_hz, s.f_end_hz, s.duration_s, s.preroll_s, s.postroll_s, s.amplitude})
      FUZZ_CHECK(fits_table_float(x));
    FUZZ_CHECK(static_cast<float>(s.f_end_hz) > static_cast<float>(s.f_start_hz));
    FUZZ_CHECK(s.duration_s > 0 && s.duration_s <= kMaxSweepDurationS);
    FUZZ_CHECK(s.preroll_s >= 0 && s.preroll_s <= kMaxRollS);
    FUZZ_CHECK(s.postroll_s >= 0 && s.postroll_s <= kMaxRollS);
    FUZZ_CHECK(t.analysis.points >= 2 && t.analysis.points <= kMaxAnalysisPoints);
    FUZZ_CHECK(t.units.size() <= kMaxTestUnits);
    for (std::size_t i = 0; i < t.units.size(); ++i) {
      const UnitSpec& u = t.units[i];
      FUZZ_CHECK(!u.position.empty() && !u.serial_number.empty());
      FUZZ_CHECK(u.serial_number != "." && u.serial_number != "..");
      FUZZ_CHECK(u.serial_number.find('/') == std::string::npos);  // a directory name
      for (std::size_t k = 0; k < i; ++k)
        FUZZ_CHECK(t.units[k].position != u.position &&
                   t.units[k].serial_number != u.serial_number);
      FUZZ_CHECK(t.for_unit(i).serial_number == u.serial_number);
    }
    (void)check_against_bench(t, BenchCapabilities{});
    BenchCapabilities positioned;
    positioned.positions = {"P1", "P2"};
    (void)check_against_bench(t, positioned);
    check_wire({{"ok", true}, {"run_id", t.serial_number}, {"run_dir", r.source}});
  } catch (const std::invalid_argument& e) {
    // The socket answers this as error_reply("run: " + what).
    const Json reply = error_reply(std::string("run: ") + e.what());
    FUZZ_CHECK(printable_ascii(reply["error"].get<std::string>()));
    check_wire(reply);
  }
}

void one_line(std::string_view line) {
  const ParsedControlRequest p = parse_control_request(line);
  if (!p.request) {
    FUZZ_CHECK(p.error.is_object());
    FUZZ_CHECK(p.error.value("ok", true) == false);
    FUZZ_CHECK(p.error["error"].is_string());
    FUZZ_CHECK(printable_ascii(p.error["error"].get<std::string>()));
    check_wire(p.error);
    return;
  }
  FUZZ_CHECK(check_json_limits(line).empty());
  const ControlRequest& r = *p.request;
  if (r.command == ControlCommand::get) FUZZ_CHECK(safe_run_id(r.run_id));
  if (r.command == ControlCommand::run) {
    FUZZ_CHECK(r.test.is_object());
    check_test_config(r);
  }
  check_wire({{"ok", true}, {"echo", r.source}, {"run_id", r.run_id}});
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view line(reinterpret_cast<const char*>(data), size);
  FUZZ_CHECK(printable_ascii(escape_bytes(line)));
  one_line(line);
  one_line(R"({"cmd":"run","source":"fuzz","test":)" + std::string(line) + "}");
  return 0;
}
