#include <gtest/gtest.h>

#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

#include "drivers/samples.h"
#include "drivers/spsc_ring.h"

namespace sweepbench::drivers {
namespace {

#if defined(__SANITIZE_THREAD__) || defined(__SANITIZE_ADDRESS__)
constexpr bool kSanitized = true;
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer) || __has_feature(address_sanitizer)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif
#else
constexpr bool kSanitized = false;
#endif

// Tens of millions normally; sanitizers make each access ~10x dearer.
constexpr std::uint64_t kItems = kSanitized ? 2'000'000 : 20'000'000;

// An item whose two words must agree: a torn or stale slot read shows up as a mismatch.
struct Item {
  std::uint64_t seq = 0;
  std::uint64_t check = 0;
};
Item make_item(std::uint64_t seq) {
  return Item{seq, seq * 0x9E3779B97F4A7C15ull ^ 0xA5A5};
}

TEST(SpscRing, CapacityIsRoundedUpToAPowerOfTwo) {
  EXPECT_EQ(SpscRing<int>(1).capacity(), 1u);
  EXPECT_EQ(SpscRing<int>(3).capacity(), 4u);
  EXPECT_EQ(SpscRing<int>(1000).capacity(), 1024u);
  EXPECT_EQ(SpscRing<int>(4096).capacity(), 4096u);
  EXPECT_THROW(SpscRing<int>(0), std::invalid_argument);
  EXPECT_THROW(SpscRing<int>(SpscRing<int>::kMaxCapacity + 1), std::invalid_argument);
}

TEST(SpscRing, FullRingDropsTheNewItemAndCountsIt) {
  SpscRing<int> ring(4);
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(ring.try_push(i));
  EXPECT_EQ(ring.size_approx(), 4u);
  EXPECT_FALSE(ring.try_push(99));
  EXPECT_FALSE(ring.try_push(100));
  EXPECT_EQ(ring.dropped(), 2u);
  int out = -1;
  for (int i = 0; i < 4; ++i) {
    ASSERT_TRUE(ring.try_pop(out));
    EXPECT_EQ(out, i);  // the old items survived; the new ones were dropped
  }
  EXPECT_FALSE(ring.try_pop(out));
  EXPECT_EQ(ring.size_approx(), 0u);
}

TEST(SpscRing, BulkOpsWrapAroundAndDropTheTail) {
  SpscRing<int> ring(8);
  const std::vector<int> first = {0, 1, 2, 3, 4};
  EXPECT_EQ(ring.push_bulk(first.data(), first.size()), 5u);
  int out[16] = {};
  EXPECT_EQ(ring.pop_bulk(out, 3), 3u);
  EXPECT_EQ(out[0], 0);
  EXPECT_EQ(out[2], 2);
  std::vector<int> more(10);
  for (int i = 0; i < 10; ++i) more[static_cast<std::size_t>(i)] = 5 + i;
  EXPECT_EQ(ring.push_bulk(more.data(), more.size()), 6u);  // 2 queued + 6 = 8 (wraps)
  EXPECT_EQ(ring.dropped(), 4u);
  EXPECT_EQ(ring.size_approx(), 8u);
  EXPECT_EQ(ring.pop_bulk(out, 16), 8u);
  for (int i = 0; i < 8; ++i) EXPECT_EQ(out[i], 3 + i);
  EXPECT_EQ(ring.pop_bulk(out, 16), 0u);
  EXPECT_EQ(ring.push_bulk(more.data(), 0), 0u);
  EXPECT_EQ(ring.dropped(), 4u);
}

TEST(SpscRing, CarriesRateSamples) {
  SpscRing<RateSample> ring(2);
  RateSample s;
  s.counter = 42;
  s.rate_dps[2] = -3.5;
  ASSERT_TRUE(ring.try_push(s));
  RateSample out;
  ASSERT_TRUE(ring.try_pop(out));
  EXPECT_EQ(out.counter, 42u);
  EXPECT_EQ(out.rate_dps[2], -3.5);
}

struct Transfer {
  std::uint64_t received = 0;
  std::uint64_t dropped = 0;
  std::uint64_t out_of_order = 0;  // an item older than one already received
  std::uint64_t gaps = 0;          // an item skipping over others (drops)
  std::uint64_t corrupt = 0;
};

enum class Producer { waits_for_room, never_waits };

// The producer offers kItems items, mixing single and bulk pushes; the consumer drains
// concurrently, mixing single and bulk pops. A waiting producer only pushes when
// size_approx() shows room, which (being the only producer) guarantees the push fits: nothing
// may then be dropped. A producer that never waits loses items to a slow consumer.
Transfer run_two_threads(std::size_t capacity, Producer mode, bool slow_consumer) {
  SpscRing<Item> ring(capacity);
  std::atomic<bool> done{false};
  Transfer result;
  std::thread consumer([&] {
    std::vector<Item> batch(256);
    std::uint64_t expected = 0;
    std::uint64_t spins = 0;
    auto take = [&](const Item& item) {
      if (item.seq < expected) ++result.out_of_order;
      if (item.seq > expected) ++result.gaps;
      if (item.check != make_item(item.seq).check) ++result.corrupt;
      expected = item.seq + 1;
      ++result.received;
    };
    for (;;) {
      const bool finished = done.load(std::memory_order_acquire);
      std::size_t n = 0;
      if ((spins++ & 1) == 0) {
        n = ring.pop_bulk(batch.data(), 1 + spins % batch.size());
        for (std::size_t i = 0; i < n; ++i) take(batch[i]);
      } else {
        Item item;
        if (ring.try_pop(item)) {
          take(item);
          n = 1;
        }
      }
      if (slow_consumer && (spins % 16) == 0) std::this_thread::yield();
      if (n == 0 && finished && ring.size_approx() == 0) break;
    }
  });
  std::vector<Item> chunk(64);
  std::uint64_t seq = 0;
  std::uint64_t round = 0;
  auto wait_for_room = [&](std::size_t n) {
    if (mode != Producer::waits_for_room) return;
    while (ring.capacity() - ring.size_approx() < n) std::this_thread::yield();
  };
  while (seq < kItems) {
    if ((round++ % 3) == 0) {
      wait_for_room(1);
      (void)ring.try_push(make_item(seq++));
    } else {
      const std::size_t n = std::min<std::uint64_t>(1 + round % chunk.size(), kItems - seq);
      for (std::size_t i = 0; i < n; ++i) chunk[i] = make_item(seq + i);
      wait_for_room(n);
      (void)ring.push_bulk(chunk.data(), n);
      seq += n;
    }
  }
  done.store(true, std::memory_order_release);
  consumer.join();
  result.dropped = ring.dropped();
  EXPECT_EQ(result.received + result.dropped, kItems);
  EXPECT_EQ(ring.size_approx(), 0u);
  return result;
}

TEST(SpscRing, TwoThreadsMoveTensOfMillionsInOrderWithoutLoss) {
  const Transfer t = run_two_threads(1024, Producer::waits_for_room, /*slow_consumer=*/false);
  EXPECT_EQ(t.received, kItems);
  EXPECT_EQ(t.dropped, 0u);
  EXPECT_EQ(t.gaps, 0u);
  EXPECT_EQ(t.out_of_order, 0u);
  EXPECT_EQ(t.corrupt, 0u);
}

TEST(SpscRing, SlowConsumerLosesItemsButDroppedPlusReceivedIsProduced) {
  const Transfer t = run_two_threads(64, Producer::never_waits, /*slow_consumer=*/true);
  EXPECT_EQ(t.out_of_order, 0u);
  EXPECT_EQ(t.corrupt, 0u);
  EXPECT_GT(t.dropped, 0u);  // a 64-slot ring against a yielding reader must overflow
  EXPECT_GT(t.gaps, 0u);     // and the reader sees where
  RecordProperty("received", static_cast<int>(t.received));
}

}  // namespace
}  // namespace sweepbench::drivers
