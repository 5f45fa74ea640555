// Unwrapping of a device's wrapping sample counter, shared by the serial frame decoder and the
// CAN sample assembler so both count gaps and resets the same way.
//
// With a counter of modulus M (2^bits) and the newest accepted value p, a new value c is read
// through d = (c - p) mod M:
//   d == 0                 repeat: the same sample again (retransmit, duplicate frame)
//   1 <= d < M/2           advance: d - 1 samples were lost in between
//   M/2 <= d, M - d <= W   late: an older sample arriving after a newer one (W = late window)
//   otherwise              reset: the counter jumped backwards, e.g. the device restarted
// A forward jump of k samples and a reset landing k ahead are indistinguishable from the counter
// alone; we read forward jumps below M/2 as losses.
#pragma once

#include <cstdint>

namespace sweepbench::drivers {

class SampleCounter {
 public:
  enum class Kind : std::uint8_t { first, advance, repeat, late, reset };
  struct Step {
    Kind kind = Kind::first;
    std::uint32_t lost = 0;       // for advance: samples missing before this one
    std::uint32_t unwrapped = 0;  // for first/advance/reset: the value accept() will commit
  };

  // modulus_bits: width of the wire counter (1..32). late_window: see above (0 = none).
  explicit SampleCounter(unsigned modulus_bits, std::uint32_t late_window = 0) noexcept
      : modulus_(std::uint64_t{1} << modulus_bits), late_window_(late_window) {}

  // Classifies `wire` against the newest accepted value without changing state.
  Step classify(std::uint32_t wire) const noexcept {
    Step step;
    const std::uint64_t c = wire % modulus_;
    if (!started_) {
      step.kind = Kind::first;
      step.unwrapped = static_cast<std::uint32_t>(c);
      return step;
    }
    const std::uint64_t d = (c + modulus_ - newest_wire_) % modulus_;
    if (d == 0) {
      step.kind = Kind::repeat;
    } else if (d < modulus_ / 2) {
      step.kind = Kind::advance;
      step.lost = static_cast<std::uint32_t>(d - 1);
      step.unwrapped = static_cast<std::uint32_t>(newest_unwrapped_ + d);
    } else if (modulus_ - d <= late_window_) {
      step.kind = Kind::late;
    } else {
      step.kind = Kind::reset;
      step.unwrapped = newest_unwrapped_ + 1;
    }
    return step;
  }

  // Makes `wire` the newest value (call only for first, advance and reset steps).
  void accept(std::uint32_t wire, const Step& step) noexcept {
    started_ = true;
    newest_wire_ = wire % modulus_;
    newest_unwrapped_ = step.unwrapped;
  }

  void restart() noexcept { started_ = false; }
  bool started() const noexcept { return started_; }
  std::uint32_t newest_unwrapped() const noexcept { return newest_unwrapped_; }

 private:
  std::uint64_t modulus_;
  std::uint32_t late_window_;
  bool started_ = false;
  std::uint64_t newest_wire_ = 0;
  std::uint32_t newest_unwrapped_ = 0;
};

}  // namespace sweepbench::drivers
