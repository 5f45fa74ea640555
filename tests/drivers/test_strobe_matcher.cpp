// StrobeMatcher: each IMU sample gets the time of its own strobe edge, by order alone, through
// transport latency and jitter, lost samples, missed edges, a counter reset and edges that
// reach the consumer after the sample they belong to.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <set>
#include <vector>

#include "drivers/strobe_matcher.h"

namespace sweepbench::drivers {
namespace {

struct Stream {
  double period_ns = 2.5e6;        // 400 Hz
  double drift_ppm = 100.0;        // IMU oscillator
  double latency_ns = 1.0e6;       // least transport latency
  double jitter_ns = 0.4e6;        // one-sided, uniform on [0, jitter]
  double edge_delivery_ns = 0.0;   // how late the consumer sees an edge (GPIO thread)
  std::uint32_t counter0 = 65530;  // first sample's unwrapped counter
  std::int64_t t0_ns = 5'000'000'000;
  int samples = 4000;
  std::set<int> lost_samples;  // never arrive
  std::set<int> missed_edges;  // never seen on the GPIO
  int reset_at = -1;           // counter reset: time jumps 40 periods, counter goes +1
  unsigned seed = 1;
};

struct Truth {
  std::vector<std::int64_t> sample_instant_ns;  // by sample number
};

// Runs a stream through the matcher in the consumer's order (by the time each item is seen),
// in small batches; returns the samples out, and the truth of each sample's instant.
std::vector<RateSample> run(const Stream& st, StrobeMatcher& m, Truth& truth) {
  std::mt19937 rng(st.seed);
  std::uniform_real_distribution<double> jitter(0.0, st.jitter_ns);
  struct Item {
    std::int64_t seen_ns;
    bool edge;
    std::int64_t t_ns;
    RateSample s;
  };
  std::vector<Item> items;
  std::uint32_t counter = st.counter0;
  double slot = 0.0;
  for (int k = 0; k < st.samples; ++k) {
    if (k == st.reset_at) slot += 40.0;
    const auto instant =
        st.t0_ns + static_cast<std::int64_t>(slot * st.period_ns * (1.0 + st.drift_ppm * 1e-6));
    truth.sample_instant_ns.push_back(instant);
    if (!st.missed_edges.count(k))
      items.push_back(
          {instant + static_cast<std::int64_t>(st.edge_delivery_ns), true, instant, {}});
    if (!st.lost_samples.count(k)) {
      RateSample s;
      s.counter = counter;
      s.t_host_before_ns = instant + static_cast<std::int64_t>(st.latency_ns + jitter(rng));
      s.t_host_after_ns = s.t_host_before_ns + 20'000;
      s.rate_dps[0] = k;  // the sample number, to look the truth up
      items.push_back({s.t_host_before_ns, false, 0, s});
    }
    ++counter;
    slot += 1.0;
  }
  std::stable_sort(items.begin(), items.end(),
                   [](const Item& a, const Item& b) { return a.seen_ns < b.seen_ns; });
  std::vector<RateSample> out;
  for (std::size_t i = 0; i < items.size(); ++i) {
    if (items[i].edge) {
      m.add_edge(items[i].t_ns);
    } else {
      m.add_sample(items[i].s);
    }
    if (i % 7 == 6) m.take(out);
  }
  m.finish();
  m.take(out);
  return out;
}

std::int64_t instant_of(const Truth& t, const RateSample& s) {
  return t.sample_instant_ns[static_cast<std::size_t>(s.rate_dps[0])];
}

TEST(StrobeMatcher, EverySampleGetsItsOwnEdgeThroughLatencyJitterAndDrift) {
  for (const double drift : {-100.0, 100.0}) {
    Stream st;
    st.drift_ppm = drift;
    StrobeMatcher m;
    Truth truth;
    const auto out = run(st, m, truth);
    ASSERT_EQ(out.size(), static_cast<std::size_t>(st.samples));
    for (std::size_t i = 0; i < out.size(); ++i) {
      ASSERT_EQ(out[i].t_strobe_ns, instant_of(truth, out[i])) << "sample " << i;
      if (i > 0) {
        ASSERT_EQ(out[i].counter, out[i - 1].counter + 1) << "order kept";
      }
    }
    EXPECT_EQ(m.matched(), static_cast<std::uint64_t>(st.samples));
    EXPECT_EQ(m.unmatched(), 0u);
    EXPECT_EQ(m.relocks(), 0u);
    EXPECT_NEAR(m.period_ns(), st.period_ns * (1.0 + drift * 1e-6), 1.0);
    EXPECT_LT(m.pending(), 1u);
  }
}

TEST(StrobeMatcher, LatencyLongerThanAPeriodNeedsTheHint) {
  Stream st;
  st.latency_ns = 3.3e6;  // more than one 2.5 ms period
  st.jitter_ns = 0.8e6;
  {
    StrobeMatcher m({.latency_hint_s = 3.0e-3});
    Truth truth;
    const auto out = run(st, m, truth);
    for (const auto& s : out) ASSERT_EQ(s.t_strobe_ns, instant_of(truth, s));
    EXPECT_EQ(m.unmatched(), 0u);
  }
  {
    // Without the hint every sample is matched one edge late: that is what the calibration
    // run is for (docs/timing.md), and why the latency is part of the bench config.
    StrobeMatcher m;
    Truth truth;
    const auto out = run(st, m, truth);
    const auto late = std::count_if(out.begin(), out.end(), [&](const RateSample& s) {
      return s.t_strobe_ns > instant_of(truth, s);
    });
    EXPECT_GT(late, st.samples / 2);
  }
}

TEST(StrobeMatcher, LostSamplesAndMissedEdgesLeaveTheRestMatched) {
  Stream st;
  for (int k = 100; k < 3900; k += 97) st.lost_samples.insert(k);
  for (int k = 150; k < 3900; k += 89) st.missed_edges.insert(k);
  st.missed_edges.insert(2000);
  st.missed_edges.insert(2001);  // two in a row
  StrobeMatcher m;
  Truth truth;
  const auto out = run(st, m, truth);
  ASSERT_EQ(out.size(), st.samples - st.lost_samples.size());
  std::size_t unmatched = 0;
  for (const auto& s : out) {
    const int k = static_cast<int>(s.rate_dps[0]);
    if (st.missed_edges.count(k)) {
      EXPECT_EQ(s.t_strobe_ns, -1) << "sample " << k << " has no edge";
      ++unmatched;
    } else {
      ASSERT_EQ(s.t_strobe_ns, instant_of(truth, s)) << "sample " << k;
    }
  }
  EXPECT_EQ(m.unmatched(), unmatched);
  EXPECT_EQ(m.relocks(), 0u);
}

TEST(StrobeMatcher, CounterResetRelocks) {
  Stream st;
  st.reset_at = 2000;  // the device restarted: 40 periods of silence, counter +1 only
  StrobeMatcher m;
  Truth truth;
  const auto out = run(st, m, truth);
  ASSERT_EQ(out.size(), static_cast<std::size_t>(st.samples));
  EXPECT_GE(m.relocks(), 1u);
  for (const auto& s : out) {
    const int k = static_cast<int>(s.rate_dps[0]);
    if (k < 1990 || k > 2010) {
      ASSERT_EQ(s.t_strobe_ns, instant_of(truth, s)) << "sample " << k;
    }
    if (s.t_strobe_ns >= 0) {
      ASSERT_EQ(s.t_strobe_ns, instant_of(truth, s)) << "never a wrong edge";
    }
  }
}

TEST(StrobeMatcher, AStartBeforeWeListenedCostsOnlyThoseSamples) {
  // The GPIO connects after the IMU: the first samples' edges were never seen, and they sat in
  // the socket buffer, arriving several periods late, together.
  Stream st;
  st.missed_edges = {0, 1, 2};
  st.lost_samples = {};
  StrobeMatcher m;
  Truth truth;
  const auto out = run(st, m, truth);
  // And again with the first four samples buffered: all arrive at once, 11 ms after the first
  // sample instant, and the edges of the first three were missed.
  StrobeMatcher m2;
  Truth truth2;
  std::vector<RateSample> out2;
  {
    std::vector<RateSample> samples;
    for (int k = 0; k < 400; ++k) {
      RateSample s;
      s.counter = 100 + static_cast<std::uint32_t>(k);
      const std::int64_t instant = 1'000'000'000 + static_cast<std::int64_t>(k) * 2'500'000;
      truth2.sample_instant_ns.push_back(instant);
      s.t_host_before_ns =
          k < 4 ? 1'000'000'000 + 11'000'000 : instant + 1'000'000 + k % 3 * 100'000;
      s.t_host_after_ns = s.t_host_before_ns + 10'000;
      s.rate_dps[0] = k;
      samples.push_back(s);
    }
    for (int k = 3; k < 420; ++k)
      m2.add_edge(1'000'000'000 + static_cast<std::int64_t>(k) * 2'500'000);
    for (const auto& s : samples) m2.add_sample(s);
    m2.finish();
    m2.take(out2);
  }
  for (const auto& s : out) {
    const int k = static_cast<int>(s.rate_dps[0]);
    ASSERT_EQ(s.t_strobe_ns, k < 3 ? -1 : instant_of(truth, s)) << "sample " << k;
  }
  ASSERT_EQ(out2.size(), 400u);
  for (const auto& s : out2) {
    const int k = static_cast<int>(s.rate_dps[0]);
    ASSERT_EQ(s.t_strobe_ns, k < 3 ? -1 : instant_of(truth2, s)) << "buffered start, sample " << k;
  }
  EXPECT_EQ(m.relocks() + m2.relocks(), 0u);
  EXPECT_EQ(m2.unmatched(), 3u);
}

TEST(StrobeMatcher, AStarvedReaderIsNotAWrongLock) {
  // The host stalls the reader for 300 ms (more than max_delay_s): the frames of that time
  // arrive together, late, then the stream is on time again. They keep their own edges.
  StrobeMatcher m;
  std::vector<RateSample> out;
  std::vector<std::int64_t> instant;
  for (std::uint32_t k = 0; k < 1000; ++k) {
    const std::int64_t t = 1'000'000'000 + static_cast<std::int64_t>(k) * 2'500'000;
    instant.push_back(t);
    m.add_edge(t);
    RateSample s;
    s.counter = 500 + k;
    const bool starved = k >= 400 && k < 520;  // 120 frames = 300 ms
    s.t_host_before_ns = starved ? instant[400] + 301'000'000 : t + 1'000'000;
    s.t_host_after_ns = s.t_host_before_ns + 10'000;
    s.rate_dps[0] = k;
    m.add_sample(s);
    m.take(out);
  }
  m.finish();
  m.take(out);
  ASSERT_EQ(out.size(), 1000u);
  for (const auto& s : out)
    ASSERT_EQ(s.t_strobe_ns, instant[static_cast<std::size_t>(s.rate_dps[0])]) << s.rate_dps[0];
  EXPECT_EQ(m.relocks(), 0u);
  EXPECT_GT(m.late(), 0u);
}

TEST(StrobeMatcher, ABacklogAtTheStartDoesNotLockAnEdgeLate) {
  // A serial stream starts with the frames queued while the reader was starting: the reader
  // catches up at one frame per ms (the strobe period is 2.5 ms), the first frame 40 ms late,
  // until the stream is on time (3-4 ms, more than a period: the hint of 2 ms places it).
  // Bounded by the first 8 samples alone the lock came out edges late (a strobe e2e run read the
  // phase at 120 Hz 107.8 deg off). The default hold spans the backlog: every sample is right. A
  // hold shorter than the backlog locks late, and the first timely samples tighten the lock.
  for (const double hold_s : {0.25, 0.005}) {
    StrobeMatcher m({.latency_hint_s = 2e-3, .hold_s = hold_s});
    struct Item {
      std::int64_t seen_ns;
      bool edge;
      RateSample s;
    };
    std::vector<Item> items;
    std::vector<std::int64_t> instant;
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> jitter(0.0, 1.0e6);
    for (std::uint32_t k = 0; k < 800; ++k) {
      const std::int64_t t = 2'000'000'000 + static_cast<std::int64_t>(k) * 2'500'000;
      instant.push_back(t);
      RateSample e;
      e.t_host_before_ns = t;
      items.push_back({t, true, e});
      RateSample s;
      s.counter = 70 + k;
      const std::int64_t timely = t + 3'000'000 + static_cast<std::int64_t>(jitter(rng));
      const std::int64_t catching_up = instant[0] + 40'000'000 + static_cast<std::int64_t>(k) * 1'000'000;
      s.t_host_before_ns = std::max(timely, catching_up);
      s.t_host_after_ns = s.t_host_before_ns + 10'000;
      s.rate_dps[0] = k;
      items.push_back({s.t_host_before_ns, false, s});
    }
    std::stable_sort(items.begin(), items.end(),
                     [](const Item& a, const Item& b) { return a.seen_ns < b.seen_ns; });
    std::vector<RateSample> out;
    for (const Item& it : items) {
      if (it.edge)
        m.add_edge(it.s.t_host_before_ns);
      else
        m.add_sample(it.s);
      m.take(out);
    }
    m.finish();
    m.take(out);
    ASSERT_EQ(out.size(), 800u);
    std::size_t right = 0;
    for (const auto& s : out)
      right += s.t_strobe_ns == instant[static_cast<std::size_t>(s.rate_dps[0])];
    if (hold_s > 0.1) {
      EXPECT_EQ(right, 800u) << "the hold spans the backlog: every sample is right";
      EXPECT_EQ(m.relocks(), 0u);
    } else {
      EXPECT_GE(m.relocks(), 1u) << "the short hold must have locked late and tightened";
      EXPECT_GE(right, 770u) << "only samples decided before the lock tightened can be wrong";
      std::size_t right_after = 0;
      for (std::size_t i = 100; i < out.size(); ++i)
        right_after += out[i].t_strobe_ns == instant[static_cast<std::size_t>(out[i].rate_dps[0])];
      EXPECT_EQ(right_after, out.size() - 100);
    }
  }
}

TEST(StrobeMatcher, EdgesSeenAfterTheirSampleAreWaitedFor) {
  Stream st;
  st.edge_delivery_ns = 3.0e6;  // the GPIO thread hands edges over after the frame has come
  StrobeMatcher m;
  Truth truth;
  const auto out = run(st, m, truth);
  ASSERT_EQ(out.size(), static_cast<std::size_t>(st.samples));
  for (const auto& s : out) ASSERT_EQ(s.t_strobe_ns, instant_of(truth, s));
}

TEST(StrobeMatcher, WithoutEdgesSamplesComeOutUnmatched) {
  StrobeMatcher m({.hold_s = 0.05});
  std::vector<RateSample> out;
  for (std::uint32_t k = 0; k < 100; ++k) {
    RateSample s;
    s.counter = k;
    s.t_host_before_ns = 1'000'000'000 + static_cast<std::int64_t>(k) * 2'500'000;
    m.add_sample(s);
    m.take(out);
  }
  // Held for hold_s of newer arrivals (20 samples), then let go without a strobe.
  EXPECT_GT(out.size(), 70u);
  EXPECT_LT(out.size(), 90u);
  m.finish();
  m.take(out);
  ASSERT_EQ(out.size(), 100u);
  for (const auto& s : out) EXPECT_EQ(s.t_strobe_ns, -1);
  EXPECT_EQ(m.unmatched(), 100u);
}

}  // namespace
}  // namespace sweepbench::drivers
