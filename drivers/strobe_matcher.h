// Gives each IMU sample the kernel timestamp of its sample-strobe GPIO edge (RateSample::
// t_strobe_ns): the instant the IMU took the sample, free of the transport's latency and jitter.
//
// A strobe edge carries no sample number, so the match is by order: edges are numbered by their
// spacing (the strobe period, learnt from the first edges; a gap of two periods is a missed edge),
// samples by their unwrapped counter, and the two numberings differ by a constant `lock` once
// found. The lock is taken from the arrivals A (kernel time if there is one, else the end of
// the host read) of the samples of the first hold_s: each one's edge is at or before
// A - latency_hint_s, and the tightest of those bounds is the lock. That is right when the least
// transport latency lies within one strobe period above the hint (the bench config's known
// latency; calibrated, docs/timing.md). A later sample that comes sooner after its edge than
// the hint allows shows the lock too late (every sample of the hold was late: a long backlog at
// the start): the lock tightens to that sample's bound and counts as a relock. A sample whose
// edge would come after its arrival,
// or lie more than max_delay_s before it for it and the next 8 samples too, shows the lock is
// wrong (a counter reset, edges lost in a burst): the matcher locks again and counts it. A
// burst of late samples followed by timely ones is a starved reader (a loaded host): they keep
// their edges and count as late().
//
// One thread: the consumer that pops both the IMU ring and the GPIO strobe ring. Samples come
// out in the order they went in, after their edge has been seen or after hold_s of newer
// arrivals have shown it is not coming (then t_strobe_ns stays -1 and the sample counts as
// unmatched). Memory is bounded: edges older than the samples still pending are dropped.
#pragma once

#include <cstdint>
#include <deque>
#include <optional>
#include <vector>

#include "drivers/samples.h"

namespace sweepbench::drivers {

struct StrobeMatcherOptions {
  double latency_hint_s = 0.0;  // a sample arrives at least this long after its strobe edge
  double max_delay_s = 0.1;     // ... and at most this long
  double hold_s = 0.25;         // how long a sample waits for its edge
  int period_edges = 16;        // edges that teach the strobe period
};

class StrobeMatcher {
 public:
  explicit StrobeMatcher(StrobeMatcherOptions options = {});

  // An asserting strobe edge (CLOCK_MONOTONIC ns), in time order.
  void add_edge(std::int64_t t_ns);
  // The next IMU sample of the stream.
  void add_sample(const RateSample& sample);
  // Appends the samples that are decided, oldest first.
  void take(std::vector<RateSample>& out);
  // End of the stream: decides every pending sample (edges still missing are not coming);
  // take() then hands them out.
  void finish();

  std::uint64_t matched() const { return matched_; }
  std::uint64_t unmatched() const { return unmatched_; }
  std::uint64_t relocks() const { return relocks_; }
  // Samples matched although they arrived more than max_delay_s after their edge (the ones
  // after them were on time: a starved reader, not a wrong lock).
  std::uint64_t late() const { return late_; }
  std::uint64_t edges() const { return edges_seen_; }
  // The learnt strobe period, ns (0 until period_edges edges have come).
  double period_ns() const { return period_ns_; }
  std::size_t pending() const { return pending_.size(); }

 private:
  struct Edge {
    std::int64_t index;
    std::int64_t t_ns;
  };
  static std::int64_t arrival_ns(const RateSample& s);
  void number_edge(std::int64_t t_ns);
  // Decides the front sample if it can be; false if it must wait.
  bool decide_front(bool final);
  bool try_lock(bool expired);
  // The lock sample s allows at most: its edge is the latest at or before its arrival less the
  // hint (none if that edge has not been seen yet, or no edge lies within max_delay_s).
  std::optional<std::int64_t> lock_bound(const RateSample& s) const;
  void emit_front(std::int64_t t_strobe_ns);
  const Edge* find(std::int64_t index) const;

  StrobeMatcherOptions options_;
  std::vector<std::int64_t> learning_;  // the first edges, until the period is known
  double period_ns_ = 0.0;
  std::deque<Edge> edges_;
  std::deque<RateSample> pending_;
  std::vector<RateSample> ready_;
  std::int64_t newest_arrival_ns_ = -1;
  bool locked_ = false;
  std::int64_t lock_ = 0;       // edge index - sample counter
  std::int64_t last_want_ = 0;  // edge index of the newest sample decided while locked
  std::uint64_t matched_ = 0;
  std::uint64_t unmatched_ = 0;
  std::uint64_t relocks_ = 0;
  std::uint64_t late_ = 0;
  std::uint64_t edges_seen_ = 0;
};

}  // namespace sweepbench::drivers
