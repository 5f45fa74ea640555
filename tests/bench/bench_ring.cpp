// Throughput of the SPSC ring (drivers/spsc_ring.h): items/s through one producer and one
// consumer thread, single and bulk, for a plain word and for the RateSample drivers push.
// On a 2-core machine the two threads each get a core only when nothing else runs; numbers
// from a loaded machine understate the ring.
#include <benchmark/benchmark.h>

#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

#include "drivers/samples.h"
#include "drivers/spsc_ring.h"

namespace {

using sweepbench::drivers::RateSample;
using sweepbench::drivers::SpscRing;

constexpr std::size_t kCapacity = 4096;

// Busy-waits briefly, then gives the core away: pure spinning measures the ring on a quiet
// machine, and the yield keeps a loaded one from livelocking the two threads.
class Backoff {
 public:
  void wait() {
    if (++spins_ < 1024) {
#if defined(__x86_64__) || defined(__i386__)
      __builtin_ia32_pause();
#endif
      return;
    }
    spins_ = 0;
    std::this_thread::yield();
  }
  void reset() {
    spins_ = 0;
  }

 private:
  unsigned spins_ = 0;
};

// Drains `ring` in batches of `batch` until told to stop, then empties it.
template <typename T>
class Drainer {
 public:
  Drainer(SpscRing<T>& ring, std::size_t batch) : ring_(ring), buffer_(batch) {
    thread_ = std::thread([this] {
      Backoff backoff;
      while (!stop_.load(std::memory_order_acquire)) {
        if (ring_.pop_bulk(buffer_.data(), buffer_.size()) == 0) {
          backoff.wait();
        } else {
          backoff.reset();
        }
      }
      while (ring_.pop_bulk(buffer_.data(), buffer_.size()) > 0) {
      }
    });
  }
  ~Drainer() {
    stop_.store(true, std::memory_order_release);
    thread_.join();
  }

 private:
  SpscRing<T>& ring_;
  std::vector<T> buffer_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// Uncontended cost of one push and one pop on the same thread.
template <typename T>
void BM_PushPopSameThread(benchmark::State& state) {
  SpscRing<T> ring(kCapacity);
  T item{};
  for (auto _ : state) {
    benchmark::DoNotOptimize(ring.try_push(item));
    benchmark::DoNotOptimize(ring.try_pop(item));
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}

// One item per try_push (retried while full) against a bulk-draining consumer.
template <typename T>
void BM_TwoThreadsSinglePush(benchmark::State& state) {
  SpscRing<T> ring(kCapacity);
  Drainer<T> drainer(ring, 256);
  T item{};
  Backoff backoff;
  for (auto _ : state) {
    while (!ring.try_push(item)) backoff.wait();
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}

// push_bulk of state.range(0) items (rest retried while full) against a bulk consumer.
template <typename T>
void BM_TwoThreadsBulkPush(benchmark::State& state) {
  const auto batch = static_cast<std::size_t>(state.range(0));
  SpscRing<T> ring(kCapacity);
  Drainer<T> drainer(ring, 256);
  std::vector<T> items(batch);
  Backoff backoff;
  for (auto _ : state) {
    std::size_t pushed = ring.push_bulk(items.data(), batch);
    while (pushed < batch) {
      backoff.wait();
      pushed += ring.push_bulk(items.data() + pushed, batch - pushed);
    }
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * batch));
}

BENCHMARK_TEMPLATE(BM_PushPopSameThread, std::uint64_t);
BENCHMARK_TEMPLATE(BM_PushPopSameThread, RateSample);
BENCHMARK_TEMPLATE(BM_TwoThreadsSinglePush, std::uint64_t)->UseRealTime();
BENCHMARK_TEMPLATE(BM_TwoThreadsSinglePush, RateSample)->UseRealTime();
BENCHMARK_TEMPLATE(BM_TwoThreadsBulkPush, std::uint64_t)->Arg(16)->Arg(64)->Arg(256)->UseRealTime();
BENCHMARK_TEMPLATE(BM_TwoThreadsBulkPush, RateSample)->Arg(16)->Arg(64)->Arg(256)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
