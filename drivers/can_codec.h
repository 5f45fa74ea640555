// CAN IMU output: signal layouts as data (config/imus/*-can.json), an encoder for the
// simulator and an assembler that turns classic CAN frames back into whole samples.
//
// Layout JSON (see config/imus/default-can.json for the DESIGN.md default):
//   {
//     "name": "default-can",
//     "dlc": 8,                      // every frame of the layout has this DLC (1..8)
//     "signals": [                   // byte-aligned signals
//       {"name": "counter", "can_id": "0x101", "start_byte": 0, "length": 2,
//        "byte_order": "little", "signed": false},
//       {"name": "rate_x", "can_id": "0x101", "start_byte": 2, "length": 4,
//        "byte_order": "little", "signed": true, "scale": 1e-6, "unit": "deg/s"}, ...]
//   }
// Signal names: counter, rate_x, rate_y, rate_z, status. rate_x/y/z appear exactly once each
// (length 1..8 bytes, `scale` required, unit deg/s (default) or rad/s). Every frame id that
// appears carries exactly one counter (unsigned, 1, 2 or 4 bytes, the same width in all
// frames) and at most one status (1 byte, unsigned). Ids are 11-bit unless "extended_id": true
// (29-bit). byte_order defaults to "little", signed to false.
#pragma once

#include <linux/can.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "drivers/sample_counter.h"
#include "drivers/samples.h"
#include "drivers/wire_bytes.h"

namespace sweepbench::drivers {

enum class CanSignalRole : std::uint8_t { counter, rate_x, rate_y, rate_z, status };

struct CanSignal {
  CanSignalRole role;
  canid_t can_id;  // as in struct can_frame: 11-bit id, or 29-bit id | CAN_EFF_FLAG
  std::uint8_t start_byte;
  std::uint8_t length;  // bytes
  ByteOrder byte_order;
  bool is_signed;
  double scale_dps_per_lsb;  // rates only; 1 otherwise
};

// One distinct frame id of a layout and the signals it carries (indices into signals()).
struct CanFrameSpec {
  canid_t can_id;
  int counter_signal = -1;
  int status_signal = -1;
  std::vector<int> rate_signals;
};

class CanImuLayout {
 public:
  static constexpr std::size_t kMaxFrames = 8;

  // Throws std::invalid_argument naming the JSON path, e.g.
  // "can layout: signals[4].can_id: value 4096 exceeds maximum 2047".
  static CanImuLayout from_json(const nlohmann::json& layout);
  // As from_json, messages prefixed with the file.
  static CanImuLayout load(const std::string& file_path);
  // The DESIGN.md default, identical to config/imus/default-can.json.
  static CanImuLayout default_can();
  // The same layout with `offset` added to every frame id: one fixture position among several
  // on one bus (bench config imus[].can.id_offset). Throws std::invalid_argument when an id
  // would leave its format's range (11-bit: 0x7FF, 29-bit: 0x1FFFFFFF).
  CanImuLayout with_id_offset(std::uint32_t offset) const;

  const std::string& name() const { return name_; }
  std::uint8_t dlc() const { return dlc_; }
  const std::vector<CanSignal>& signals() const { return signals_; }
  // Frames of one sample in the order encode() emits them (first appearance in the JSON).
  const std::vector<CanFrameSpec>& frames() const { return frames_; }
  // Index into frames() of a received can_id (flags other than CAN_EFF_FLAG ignored), or -1.
  int frame_index(canid_t can_id) const noexcept;
  unsigned counter_bits() const { return counter_bits_; }

 private:
  CanImuLayout() = default;

  std::string name_;
  std::uint8_t dlc_ = 8;
  std::vector<CanSignal> signals_;
  std::vector<CanFrameSpec> frames_;
  unsigned counter_bits_ = 16;
};

// The frames of one sample, in layout.frames() order. Rates are rounded to the nearest LSB and
// saturate at the signal's range; NaN encodes as 0; the counter is taken modulo its width; the
// status byte is repeated in every frame that has one; unused bytes are 0.
std::vector<can_frame> encode(const CanImuLayout& layout, const ImuFrameFields& fields);
// As above into `out`, which must hold layout.frames().size() frames. Does not allocate.
void encode_into(const CanImuLayout& layout, const ImuFrameFields& fields, can_frame* out) noexcept;

// Counters of an assembler; all monotonic.
struct CanAssemblerStats {
  std::uint64_t frames_in = 0;
  std::uint64_t frames_ok = 0;           // accepted into a sample
  std::uint64_t unknown_id = 0;          // data frames whose id is not in the layout
  std::uint64_t bad_dlc = 0;             // known id, DLC different from the layout's
  std::uint64_t non_data_frames = 0;     // RTR and error frames
  std::uint64_t duplicate_frames = 0;    // same id twice for one pending sample
  std::uint64_t late_frames = 0;         // for a sample already emitted or given up
  std::uint64_t samples_ok = 0;          // complete samples emitted
  std::uint64_t incomplete_samples = 0;  // some but not all frames arrived
  std::uint64_t lost_samples = 0;        // counter values never seen at all (gaps)
  std::uint64_t counter_resets = 0;      // counter jumped backwards
};

// Assembles samples from frames arriving in any order within a sample (and interleaved with
// the next few samples). A sample is emitted once every frame id of the layout has arrived with
// its counter value; samples come out in counter order, so when one completes, any older
// pending sample can no longer be emitted and counts as incomplete. Up to kPendingSamples
// samples are assembled at once; beyond that the oldest is given up. The emitted status is the
// OR of the frames' status bytes. Never throws; does not allocate after construction.
class CanSampleAssembler {
 public:
  static constexpr std::size_t kPendingSamples = 4;

  explicit CanSampleAssembler(CanImuLayout layout);

  // Returns true when `frame` completed a sample, then available as sample().
  bool push(const can_frame& frame) noexcept;
  const DecodedImuSample& sample() const noexcept { return sample_; }

  template <typename OnSample>  // void(const DecodedImuSample&)
  void push(const can_frame* frames, std::size_t count, OnSample&& on_sample) {
    for (std::size_t i = 0; i < count; ++i) {
      if (push(frames[i])) on_sample(sample_);
    }
  }

  // End of stream (or reconnect): pending samples count as incomplete and the counter history
  // is forgotten. Stats are kept.
  void finish() noexcept;
  std::size_t pending_samples() const noexcept;
  const CanAssemblerStats& stats() const noexcept { return stats_; }
  const CanImuLayout& layout() const noexcept { return layout_; }

 private:
  struct Slot {
    bool active = false;
    std::uint32_t wire_counter = 0;
    std::uint32_t unwrapped = 0;
    std::uint32_t frames_mask = 0;
    double rate_dps[3] = {0.0, 0.0, 0.0};
    std::uint8_t status = 0;
  };
  Slot* allocate_slot() noexcept;
  void drop_pending_older_than(std::uint32_t unwrapped) noexcept;

  CanImuLayout layout_;
  std::uint32_t complete_mask_ = 0;
  SampleCounter counter_;
  std::array<Slot, kPendingSamples> slots_{};
  bool has_emitted_ = false;
  bool reset_pending_ = false;  // a reset happened since the last emitted sample
  std::uint32_t last_emitted_unwrapped_ = 0;
  DecodedImuSample sample_{};
  CanAssemblerStats stats_{};
};

}  // namespace sweepbench::drivers
