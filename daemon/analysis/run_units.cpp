#include "daemon/analysis/run_units.h"

#include <algorithm>
#include <atomic>
#include <stdexcept>
#include <thread>

#include "drivers/threads.h"

namespace sweepbench::daemon {

namespace {

// A unit's stream and its position ("imu-P3" -> "P3"; "imu" -> "").
UnitAnalysis unit_of(const std::string& stream) {
  UnitAnalysis u;
  u.stream = stream;
  u.position = stream.rfind("imu-", 0) == 0 ? stream.substr(4) : "";
  return u;
}

UnitAnalysis analyze_unit(const std::string& run_dir, const RunReference& reference,
                          const std::string& stream, const dsp::BodeOptions& options,
                          const std::vector<double>& at_hz, BandCoverage coverage) {
  UnitAnalysis u = unit_of(stream);
  try {
    RunStreams streams = load_run_response(run_dir, reference, -1, stream);
    for (double& v : streams.response.values) v *= streams.response_sign;
    u.result = analyze_gridded(streams.reference, streams.response, options, at_hz, coverage);
    u.time_source_response = streams.time_source_response;
    u.time_source_reference = streams.time_source_reference;
    u.notes = std::move(streams.notes);
  } catch (const std::exception& e) {  // InputError, a bad option: this unit's, on its thread
    u.error = e.what();
  }
  return u;
}

}  // namespace

std::vector<UnitAnalysis> analyze_run_units(const std::string& run_dir,
                                            const std::vector<std::string>& streams,
                                            const dsp::BodeOptions& options,
                                            const std::vector<double>& at_hz, BandCoverage coverage,
                                            std::size_t threads) {
  std::vector<UnitAnalysis> out(streams.size());
  // The shared reference once; a bad one is every unit's error.
  RunReference reference;
  try {
    reference = load_run_reference(run_dir);
  } catch (const std::exception& e) {
    for (std::size_t i = 0; i < streams.size(); ++i) {
      out[i] = unit_of(streams[i]);
      out[i].error = e.what();
    }
    return out;
  }
  for_each_in_parallel(streams.size(), threads, [&](std::size_t i) {
    out[i] = analyze_unit(run_dir, reference, streams[i], options, at_hz, coverage);
  });
  return out;
}

void for_each_in_parallel(std::size_t n, std::size_t threads,
                          const std::function<void(std::size_t)>& work) {
  if (threads == 0) threads = std::max(1u, std::thread::hardware_concurrency());
  threads = std::min(threads, n);
  std::atomic<std::size_t> next{0};
  auto worker = [&] {
    for (std::size_t i = next++; i < n; i = next++) work(i);
  };
  std::vector<std::thread> pool;
  for (std::size_t t = 1; t < threads; ++t)
    pool.emplace_back([&] {
      (void)drivers::apply_thread_spec(drivers::ThreadId::unit_analysis);  // SCHED_OTHER
      worker();
    });
  worker();
  for (auto& t : pool) t.join();
}

nlohmann::json units_to_json(const std::string& run_dir, const std::vector<UnitAnalysis>& units) {
  nlohmann::json list = nlohmann::json::array();
  for (const UnitAnalysis& u : units) {
    nlohmann::json j = u.error.empty() ? result_to_json(u.result) : nlohmann::json::object();
    j["stream"] = u.stream;
    j["position"] = u.position;
    if (!u.error.empty()) {
      j["error"] = u.error;
    } else {
      j["run"] = {{"time_source",
                   {{"reference", u.time_source_reference}, {"response", u.time_source_response}}},
                  {"notes", u.notes}};
    }
    list.push_back(std::move(j));
  }
  return {{"run", {{"run_dir", run_dir}}}, {"units", list}};
}

}  // namespace sweepbench::daemon
