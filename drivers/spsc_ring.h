// The one ring buffer of sweepbench: a bounded, lock-free, single-producer/single-consumer
// queue carrying samples from a driver's capture thread to the recorder.
//
// Why our own and not boost::lockfree::spsc_queue: no Boost dependency for one header, and the
// bench needs two things it lacks: a drop counter (a driver must never block on a slow reader,
// so a full ring drops the *new* sample and counts it, letting the consumer report exactly how
// much it lost), and bulk push/pop that publish many items with one release store.
//
// Promises:
// - Exactly one producer thread calls try_push/push_bulk and exactly one consumer thread calls
//   try_pop/pop_bulk; size_approx(), dropped() and capacity() may be called from any thread.
// - Items come out in the order they went in; an item is visible to the consumer only after it
//   is fully written (release on the producer's index, acquire on the consumer's side).
// - Capacity is fixed at construction (rounded up to a power of two); nothing allocates after.
// - Every item offered is either popped eventually or counted in dropped():
//     offered == popped + dropped + size (once both threads are quiet).
// Head and tail live on separate cache lines, and each side caches the other's index, so in
// steady state the threads share a cache line only when the cached view runs out.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace sweepbench::drivers {

// alignas: the ring's size is a whole number of cache lines, so no neighbouring object shares
// the consumer's line.
template <typename T>
class alignas(64) SpscRing {
  static_assert(std::is_default_constructible_v<T>, "slots are constructed up front");
  static_assert(std::is_nothrow_copy_assignable_v<T>, "push/pop must not throw mid-update");

 public:
  static constexpr std::size_t kMaxCapacity = std::size_t{1} << 30;

  // Throws std::invalid_argument if capacity is 0 or above kMaxCapacity.
  explicit SpscRing(std::size_t capacity)
      : capacity_(round_up_pow2(capacity)), mask_(capacity_ - 1) {
    slots_ = std::make_unique<T[]>(capacity_);
  }
  SpscRing(const SpscRing&) = delete;
  SpscRing& operator=(const SpscRing&) = delete;

  // Producer. False (and the item counted in dropped()) when the ring is full.
  [[nodiscard]] bool try_push(const T& item) noexcept {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    if (head - tail_cache_ >= capacity_) {
      tail_cache_ = tail_.load(std::memory_order_acquire);
      if (head - tail_cache_ >= capacity_) {
        count_dropped(1);
        return false;
      }
    }
    slots_[head & mask_] = item;
    head_.store(head + 1, std::memory_order_release);
    return true;
  }

  // Producer. Pushes the longest prefix of items[0..count) that fits, drops (and counts) the
  // rest, and returns how many were pushed.
  [[nodiscard]] std::size_t push_bulk(const T* items, std::size_t count) noexcept {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    std::size_t free_slots = capacity_ - (head - tail_cache_);
    if (free_slots < count) {
      tail_cache_ = tail_.load(std::memory_order_acquire);
      free_slots = capacity_ - (head - tail_cache_);
    }
    const std::size_t n = count < free_slots ? count : free_slots;
    for (std::size_t i = 0; i < n; ++i) slots_[(head + i) & mask_] = items[i];
    if (n > 0) head_.store(head + n, std::memory_order_release);
    if (n < count) count_dropped(count - n);
    return n;
  }

  // Consumer. False when the ring is empty.
  [[nodiscard]] bool try_pop(T& item) noexcept {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    if (tail == head_cache_) {
      head_cache_ = head_.load(std::memory_order_acquire);
      if (tail == head_cache_) return false;
    }
    item = slots_[tail & mask_];
    tail_.store(tail + 1, std::memory_order_release);
    return true;
  }

  // Consumer. Pops up to max_count items into out[] and returns how many.
  [[nodiscard]] std::size_t pop_bulk(T* out, std::size_t max_count) noexcept {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    std::size_t available = head_cache_ - tail;
    if (available < max_count) {
      head_cache_ = head_.load(std::memory_order_acquire);
      available = head_cache_ - tail;
    }
    const std::size_t n = max_count < available ? max_count : available;
    for (std::size_t i = 0; i < n; ++i) out[i] = slots_[(tail + i) & mask_];
    if (n > 0) tail_.store(tail + n, std::memory_order_release);
    return n;
  }

  // Items currently queued; exact when neither side is active, otherwise a snapshot that may
  // be stale by the time it is used.
  std::size_t size_approx() const noexcept {
    // Tail first: head read afterwards is at least as new, so the difference is never negative.
    const std::size_t tail = tail_.load(std::memory_order_acquire);
    const std::size_t head = head_.load(std::memory_order_acquire);
    const std::size_t size = head - tail;
    return size > capacity_ ? capacity_ : size;
  }

  // Items refused because the ring was full, since construction. Monotonic.
  std::uint64_t dropped() const noexcept { return dropped_.load(std::memory_order_acquire); }

  std::size_t capacity() const noexcept { return capacity_; }

 private:
  // Most CPUs we run on (x86-64, Cortex-A) have 64-byte lines; a constant rather than
  // std::hardware_destructive_interference_size, whose value GCC warns may change between
  // compiler versions (an ABI hazard in a header).
  static constexpr std::size_t kCacheLine = 64;

  static std::size_t round_up_pow2(std::size_t capacity) {
    if (capacity == 0 || capacity > kMaxCapacity) {
      throw std::invalid_argument("SpscRing: capacity must be 1.." + std::to_string(kMaxCapacity));
    }
    std::size_t rounded = 1;
    while (rounded < capacity) rounded <<= 1;
    return rounded;
  }

  void count_dropped(std::size_t n) noexcept {
    // Only the producer writes: a plain load + store is enough (no read-modify-write).
    dropped_.store(dropped_.load(std::memory_order_relaxed) + n, std::memory_order_release);
  }

  // Read-mostly configuration, shared by both sides.
  const std::size_t capacity_;
  const std::size_t mask_;
  std::unique_ptr<T[]> slots_;

  // Producer side: its index, its cached view of the consumer's, and the drop counter.
  alignas(kCacheLine) std::atomic<std::size_t> head_{0};
  std::size_t tail_cache_ = 0;
  std::atomic<std::uint64_t> dropped_{0};

  // Consumer side.
  alignas(kCacheLine) std::atomic<std::size_t> tail_{0};
  std::size_t head_cache_ = 0;
};

}  // namespace sweepbench::drivers
