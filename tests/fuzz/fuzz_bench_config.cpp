// The bench config parser (daemon/config/bench_config.h, the IMUs: imu_config.h) on arbitrary
// JSON. Parsing must succeed or throw std::invalid_argument naming the config; a parsed config
// must round-trip through to_json. String values naming files outside the source tree are
// neutralised first (the fuzzer must not read /dev/stdin or a FIFO): any string with a '/'
// that is not under config/ becomes "x".
#include <cstdint>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "daemon/config/bench_config.h"

namespace {

#define FUZZ_CHECK(cond)       \
  do {                         \
    if (!(cond)) std::abort(); \
  } while (0)

void neutralise(nlohmann::json& j, int depth) {
  if (depth > 64) return;
  if (j.is_string()) {
    const std::string& s = j.get_ref<const std::string&>();
    if (s.find('/') != std::string::npos &&
        (s.rfind("config/", 0) != 0 || s.find("..") != std::string::npos))
      j = "x";
  } else if (j.is_structured()) {
    for (auto& v : j) neutralise(v, depth + 1);
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  nlohmann::json json = nlohmann::json::parse(data, data + size, nullptr, false);
  if (json.is_discarded()) return 0;
  neutralise(json, 0);
  if (json.is_object()) json.erase("from_endpoints");
  try {
    const auto config =
        sweepbench::daemon::parse_bench_config(json, SWEEPBENCH_SOURCE_DIR, "bench config: fuzz");
    FUZZ_CHECK(!config.imus.empty());
    const nlohmann::json again = sweepbench::daemon::to_json(config);
    const auto reparsed =
        sweepbench::daemon::parse_bench_config(again, SWEEPBENCH_SOURCE_DIR, "again");
    FUZZ_CHECK(sweepbench::daemon::to_json(reparsed) == again);
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
