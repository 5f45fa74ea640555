// Live Bode points while a step sweeps (the "bode_points" events and status' live_bandwidth_hz).
//
// LiveBode: the analyser needs each stream on a model grid from its first sample on, so the
// first ~0.5 s (the pre-roll) are buffered, a clock line is fitted to them and extrapolated; the
// drift this misses over a short run is far below what a live estimate needs. The final analysis
// refits the whole record (daemon/analysis/run_analysis.h). Failures of the analysis end the
// live curve (problem()), never the run.
//
// LiveWorker: LiveBode on the "analysis" thread (normal priority). The recorder thread, which may
// run SCHED_FIFO, hands it samples through two SPSC rings (drivers/spsc_ring.h: no lock, no
// allocation, never blocks; a full ring drops the batch's rest and counts it, the live curve then
// has a gap the final analysis does not). Points come back through a third ring; the bandwidth
// and point count are atomics. The worker polls its rings every 20 ms.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "drivers/samples.h"
#include "drivers/spsc_ring.h"
#include "dsp/bode_analyzer.h"

namespace sweepbench::daemon {

// What a live point says (the "bode_points" event's fields).
struct LivePoint {
  double f_hz = 0.0;
  double mag_db = 0.0;
  double phase_deg = 0.0;
  double snr_db = 0.0;
  bool valid = false;
};

class LiveBode {
 public:
  // axis: the IMU channel (0 x, 1 y, 2 z); sign: the mounting sign; latencies are subtracted.
  LiveBode(const dsp::BodeOptions& options, int axis, int sign, double imu_latency_s,
           double adc_latency_s);
  ~LiveBode();

  void add(const drivers::RateSample* s, std::size_t n);
  void add(const drivers::AngleSample* s, std::size_t n);
  void finish();
  // The points completed since the last call. A point computed on the feedback's noise before
  // the motion started comes again, computed at the sweep's real passage: the later one stands.
  std::vector<dsp::BodePoint> take();
  // The -3 dB bandwidth of every point so far (nullopt before 8 points).
  std::optional<double> bandwidth_hz() const;
  const std::string& problem() const { return problem_; }
  std::size_t points() const { return all_.size(); }

 private:
  template <typename F>
  void guarded(F&& f);
  double to_s(std::int64_t ns, double latency_s) const;
  void step();
  void start();
  void push();

  dsp::BodeOptions options_;
  int axis_;
  int sign_;
  double imu_latency_s_;
  double adc_latency_s_;
  std::int64_t origin_ns_ = 0;
  std::vector<drivers::RateSample> imu_;
  std::vector<drivers::AngleSample> adc_;
  std::vector<double> values_;
  std::uint32_t imu_next_ = 0;
  std::uint64_t adc_next_ = 0;
  std::unique_ptr<dsp::BodeAnalyzer> analyzer_;
  std::vector<dsp::BodePoint> all_;
  bool failed_ = false;
  std::string problem_;
};

class LiveWorker {
 public:
  static constexpr std::size_t kImuRingSamples = 1 << 15;  // 16 s at 2 kHz
  static constexpr std::size_t kAdcRingSamples = 1 << 17;  // 13 s at 10 kHz
  static constexpr std::size_t kPointRing = 1 << 12;

  LiveWorker(const dsp::BodeOptions& options, int axis, int sign, double imu_latency_s,
             double adc_latency_s);
  ~LiveWorker();
  LiveWorker(const LiveWorker&) = delete;
  LiveWorker& operator=(const LiveWorker&) = delete;

  // Producer side (one thread): never blocks.
  void add(const drivers::RateSample* s, std::size_t n);
  void add(const drivers::AngleSample* s, std::size_t n);
  // Evaluates what is pending and joins the thread. Idempotent.
  void finish();
  // Consumer side of the points (the producer's thread).
  std::vector<LivePoint> take();
  std::optional<double> bandwidth_hz() const;
  std::size_t points() const { return count_.load(); }
  // Samples the rings had no room for.
  std::uint64_t dropped() const { return dropped_.load(); }
  // Why the live curve stopped ("" if it did not); after finish().
  std::string problem() const;

 private:
  void loop();
  void evaluate(bool last);

  LiveBode live_;
  drivers::SpscRing<drivers::RateSample> imu_ring_{kImuRingSamples};
  drivers::SpscRing<drivers::AngleSample> adc_ring_{kAdcRingSamples};
  drivers::SpscRing<LivePoint> point_ring_{kPointRing};
  std::atomic<double> bandwidth_hz_;
  std::atomic<std::size_t> count_{0};
  std::atomic<std::uint64_t> dropped_{0};
  std::atomic<bool> finishing_{false};
  bool joined_ = false;
  std::vector<drivers::RateSample> imu_buf_;
  std::vector<drivers::AngleSample> adc_buf_;
  std::thread thread_;
};

}  // namespace sweepbench::daemon
