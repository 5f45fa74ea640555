#include "drivers/can_codec.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "drivers/config_json.h"

namespace sweepbench::drivers {
namespace {

using config_json::index_path;
using config_json::Json;
using config_json::key_path;
using config_json::Reader;

constexpr const char* kContext = "can layout";

// Kept equal to config/imus/default-can.json (a test checks it).
constexpr const char* kDefaultCanJson = R"json({
  "name": "default-can",
  "dlc": 8,
  "signals": [
    {"name": "counter", "can_id": "0x101", "start_byte": 0, "length": 2, "byte_order": "little", "signed": false},
    {"name": "rate_x", "can_id": "0x101", "start_byte": 2, "length": 4, "byte_order": "little", "signed": true, "scale": 1e-6, "unit": "deg/s"},
    {"name": "status", "can_id": "0x101", "start_byte": 6, "length": 1, "byte_order": "little", "signed": false},
    {"name": "counter", "can_id": "0x102", "start_byte": 0, "length": 2, "byte_order": "little", "signed": false},
    {"name": "rate_y", "can_id": "0x102", "start_byte": 2, "length": 4, "byte_order": "little", "signed": true, "scale": 1e-6, "unit": "deg/s"},
    {"name": "status", "can_id": "0x102", "start_byte": 6, "length": 1, "byte_order": "little", "signed": false},
    {"name": "counter", "can_id": "0x103", "start_byte": 0, "length": 2, "byte_order": "little", "signed": false},
    {"name": "rate_z", "can_id": "0x103", "start_byte": 2, "length": 4, "byte_order": "little", "signed": true, "scale": 1e-6, "unit": "deg/s"},
    {"name": "status", "can_id": "0x103", "start_byte": 6, "length": 1, "byte_order": "little", "signed": false}
  ]
}
)json";

constexpr canid_t kIdKeyMask = CAN_EFF_FLAG | CAN_EFF_MASK;

constexpr config_json::Choice<CanSignalRole> kRoles[] = {{"counter", CanSignalRole::counter},
                                                         {"rate_x", CanSignalRole::rate_x},
                                                         {"rate_y", CanSignalRole::rate_y},
                                                         {"rate_z", CanSignalRole::rate_z},
                                                         {"status", CanSignalRole::status}};

CanSignalRole parse_role(const Reader& reader, const Json& value, const std::string& path) {
  return config_json::choice(reader, value, path, "signal", kRoles);
}

const char* role_name(CanSignalRole role) {
  return config_json::choice_name(role, kRoles);
}

std::string id_text(canid_t id) {
  char text[16];
  std::snprintf(text, sizeof text, "0x%X", static_cast<unsigned>(id & CAN_EFF_MASK));
  return text;
}

bool is_rate(CanSignalRole role) {
  return role == CanSignalRole::rate_x || role == CanSignalRole::rate_y ||
         role == CanSignalRole::rate_z;
}

std::size_t axis_of(CanSignalRole role) {
  return static_cast<std::size_t>(role) - static_cast<std::size_t>(CanSignalRole::rate_x);
}

std::uint64_t read_signal(const can_frame& frame, const CanSignal& s) noexcept {
  return load_uint(frame.data + s.start_byte, s.length, s.byte_order);
}

double rate_of(const can_frame& frame, const CanSignal& s) noexcept {
  const std::uint64_t raw = read_signal(frame, s);
  const double lsb =
      s.is_signed ? static_cast<double>(sign_extend(raw, 8u * s.length)) : static_cast<double>(raw);
  return lsb * s.scale_dps_per_lsb;
}

// Nearest LSB, saturated to the signal's range; NaN -> 0.
std::uint64_t rate_to_raw(double rate_dps, const CanSignal& s) noexcept {
  const double lsb = rate_dps / s.scale_dps_per_lsb;
  if (std::isnan(lsb)) return 0;
  const unsigned bits = 8u * s.length;
  const double rounded = std::nearbyint(lsb);
  if (s.is_signed) {
    const double hi = std::ldexp(1.0, static_cast<int>(bits) - 1);  // 2^(bits-1)
    if (rounded >= hi) {
      return static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()) >> (64 - bits);
    }
    if (rounded < -hi) return std::uint64_t{1} << (bits - 1);  // most negative
    return static_cast<std::uint64_t>(static_cast<std::int64_t>(rounded));
  }
  const double hi = std::ldexp(1.0, static_cast<int>(bits));  // 2^bits
  if (rounded <= 0.0) return 0;
  if (rounded >= hi) return bits >= 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << bits) - 1;
  return static_cast<std::uint64_t>(rounded);
}

}  // namespace

CanImuLayout CanImuLayout::from_json(const nlohmann::json& json) {
  const Reader reader(kContext);
  reader.expect_object(json, "", {"name", "dlc", "signals"});
  CanImuLayout layout;
  if (const Json* name = Reader::optional(json, "name")) {
    layout.name_ = reader.string(*name, "name");
  }
  const std::uint64_t dlc =
      reader.unsigned_integer(reader.required(json, "", "dlc"), "dlc", CAN_MAX_DLEN);
  if (dlc == 0) reader.fail("dlc", "must be 1..8");
  layout.dlc_ = static_cast<std::uint8_t>(dlc);

  const Json& signals = reader.expect_array(reader.required(json, "", "signals"), "signals");
  std::array<int, 3> rate_seen{-1, -1, -1};
  int counter_bits = -1;
  int counter_first = -1;
  // Which signal owns each byte of each frame, for the overlap check.
  std::vector<std::array<int, CAN_MAX_DLEN>> owners;
  for (std::size_t i = 0; i < signals.size(); ++i) {
    const std::string path = index_path("signals", i);
    const Json& j = signals[i];
    reader.expect_object(j, path,
                         {"name", "can_id", "extended_id", "start_byte", "length", "byte_order",
                          "signed", "scale", "unit"});
    CanSignal s{};
    s.role = parse_role(reader, reader.required(j, path, "name"), key_path(path, "name"));
    bool extended = false;
    if (const Json* ext = Reader::optional(j, "extended_id")) {
      extended = reader.boolean(*ext, key_path(path, "extended_id"));
    }
    const auto raw_id = static_cast<canid_t>(
        reader.unsigned_integer(reader.required(j, path, "can_id"), key_path(path, "can_id"),
                                extended ? CAN_EFF_MASK : CAN_SFF_MASK));
    s.can_id = extended ? (raw_id | CAN_EFF_FLAG) : raw_id;
    s.start_byte = static_cast<std::uint8_t>(reader.unsigned_integer(
        reader.required(j, path, "start_byte"), key_path(path, "start_byte"), CAN_MAX_DLEN - 1));
    s.length = static_cast<std::uint8_t>(reader.unsigned_integer(
        reader.required(j, path, "length"), key_path(path, "length"), CAN_MAX_DLEN));
    if (s.length == 0) reader.fail(key_path(path, "length"), "must be 1..8 bytes");
    if (s.start_byte + s.length > layout.dlc_) {
      reader.fail(path, std::string("signal '") + role_name(s.role) + "' (bytes " +
                            std::to_string(s.start_byte) + ".." +
                            std::to_string(s.start_byte + s.length - 1) + ") ends past dlc " +
                            std::to_string(layout.dlc_));
    }
    s.byte_order = ByteOrder::little;
    if (const Json* order = Reader::optional(j, "byte_order")) {
      s.byte_order = reader.byte_order(*order, key_path(path, "byte_order"));
    }
    s.is_signed = false;
    if (const Json* sign = Reader::optional(j, "signed")) {
      s.is_signed = reader.boolean(*sign, key_path(path, "signed"));
    }
    s.scale_dps_per_lsb = 1.0;
    if (is_rate(s.role)) {
      s.scale_dps_per_lsb = reader.rate_scale_dps_per_lsb(j, path);
      int& seen = rate_seen[axis_of(s.role)];
      if (seen >= 0) {
        reader.fail(key_path(path, "name"), std::string("duplicate signal '") + role_name(s.role) +
                                                "' (also signals[" + std::to_string(seen) + "])");
      }
      seen = static_cast<int>(i);
    } else {
      for (const char* key : {"scale", "unit"}) {
        if (Reader::optional(j, key)) {
          reader.fail(key_path(path, key), std::string("only rate signals take a ") + key +
                                               ", not '" + role_name(s.role) + "'");
        }
      }
      if (s.is_signed) {
        reader.fail(key_path(path, "signed"),
                    std::string("'") + role_name(s.role) + "' must be unsigned");
      }
      if (s.role == CanSignalRole::status && s.length != 1) {
        reader.fail(key_path(path, "length"), "status must be 1 byte");
      }
      if (s.role == CanSignalRole::counter) {
        if (s.length != 1 && s.length != 2 && s.length != 4) {
          reader.fail(key_path(path, "length"), "counter must be 1, 2 or 4 bytes");
        }
        if (counter_bits < 0) {
          counter_bits = 8 * s.length;
          counter_first = static_cast<int>(i);
        } else if (counter_bits != 8 * s.length) {
          reader.fail(key_path(path, "length"), "all counters must have the same length (signals[" +
                                                    std::to_string(counter_first) + "] has " +
                                                    std::to_string(counter_bits / 8) + " bytes)");
        }
      }
    }

    const int index = layout.frame_index(s.can_id);
    std::size_t frame = 0;
    if (index < 0) {
      if (layout.frames_.size() == kMaxFrames) {
        reader.fail(key_path(path, "can_id"),
                    "more than " + std::to_string(kMaxFrames) + " frame ids per sample");
      }
      frame = layout.frames_.size();
      layout.frames_.push_back(CanFrameSpec{s.can_id, -1, -1, {}});
      std::array<int, CAN_MAX_DLEN> none{};
      none.fill(-1);
      owners.push_back(none);
    } else {
      frame = static_cast<std::size_t>(index);
    }
    CanFrameSpec& spec = layout.frames_[frame];
    const int signal_index = static_cast<int>(layout.signals_.size());
    if (s.role == CanSignalRole::counter || s.role == CanSignalRole::status) {
      int& slot = s.role == CanSignalRole::counter ? spec.counter_signal : spec.status_signal;
      if (slot >= 0) {
        reader.fail(key_path(path, "name"), std::string("second '") + role_name(s.role) +
                                                "' in frame " + id_text(s.can_id));
      }
      slot = signal_index;
    } else {
      spec.rate_signals.push_back(signal_index);
    }
    for (std::size_t b = s.start_byte; b < s.start_byte + s.length; ++b) {
      int& owner = owners[frame][b];
      if (owner >= 0) {
        reader.fail(path, std::string("signal '") + role_name(s.role) + "' overlaps signals[" +
                              std::to_string(owner) + "] in frame " + id_text(s.can_id) +
                              " at byte " + std::to_string(b));
      }
      owner = static_cast<int>(i);
    }
    layout.signals_.push_back(s);
  }
  for (std::size_t axis = 0; axis < 3; ++axis) {
    if (rate_seen[axis] < 0) {
      reader.fail("signals", std::string("missing required signal '") +
                                 role_name(static_cast<CanSignalRole>(
                                     static_cast<std::size_t>(CanSignalRole::rate_x) + axis)) +
                                 "'");
    }
  }
  for (const CanFrameSpec& spec : layout.frames_) {
    if (spec.counter_signal < 0) {
      reader.fail("signals", "frame " + id_text(spec.can_id) +
                                 " has no 'counter' (needed to assemble samples)");
    }
  }
  layout.counter_bits_ = static_cast<unsigned>(counter_bits);
  return layout;
}

CanImuLayout CanImuLayout::load(const std::string& file_path) {
  return config_json::load_as<CanImuLayout>(kContext, file_path);
}

CanImuLayout CanImuLayout::default_can() {
  static const CanImuLayout layout = from_json(Json::parse(kDefaultCanJson));
  return layout;
}

CanImuLayout CanImuLayout::with_id_offset(std::uint32_t offset) const {
  CanImuLayout out = *this;
  auto shift = [offset](canid_t id) {
    const bool extended = (id & CAN_EFF_FLAG) != 0;
    const std::uint64_t raw = (id & (extended ? CAN_EFF_MASK : CAN_SFF_MASK));
    const std::uint64_t max = extended ? CAN_EFF_MASK : CAN_SFF_MASK;
    if (raw + offset > max) {
      char text[96];
      std::snprintf(text, sizeof text, "can layout: id 0x%llX + offset 0x%X exceeds 0x%llX",
                    static_cast<unsigned long long>(raw), static_cast<unsigned>(offset),
                    static_cast<unsigned long long>(max));
      throw std::invalid_argument(text);
    }
    return static_cast<canid_t>((raw + offset) | (id & CAN_EFF_FLAG));
  };
  for (CanSignal& s : out.signals_) s.can_id = shift(s.can_id);
  for (CanFrameSpec& f : out.frames_) f.can_id = shift(f.can_id);
  return out;
}

int CanImuLayout::frame_index(canid_t can_id) const noexcept {
  const canid_t key = can_id & kIdKeyMask;
  for (std::size_t i = 0; i < frames_.size(); ++i) {
    if (frames_[i].can_id == key) return static_cast<int>(i);
  }
  return -1;
}

void encode_into(const CanImuLayout& layout, const ImuFrameFields& fields,
                 can_frame* out) noexcept {
  const auto& signals = layout.signals();
  for (std::size_t f = 0; f < layout.frames().size(); ++f) {
    const CanFrameSpec& spec = layout.frames()[f];
    can_frame& frame = out[f];
    std::memset(&frame, 0, sizeof frame);
    frame.can_id = spec.can_id;
    frame.len = layout.dlc();
    const CanSignal& counter = signals[static_cast<std::size_t>(spec.counter_signal)];
    store_uint(frame.data + counter.start_byte, counter.length, fields.counter, counter.byte_order);
    if (spec.status_signal >= 0) {
      frame.data[signals[static_cast<std::size_t>(spec.status_signal)].start_byte] = fields.status;
    }
    for (int r : spec.rate_signals) {
      const CanSignal& s = signals[static_cast<std::size_t>(r)];
      store_uint(frame.data + s.start_byte, s.length,
                 rate_to_raw(fields.rate_dps[axis_of(s.role)], s), s.byte_order);
    }
  }
}

std::vector<can_frame> encode(const CanImuLayout& layout, const ImuFrameFields& fields) {
  std::vector<can_frame> frames(layout.frames().size());
  encode_into(layout, fields, frames.data());
  return frames;
}

CanSampleAssembler::CanSampleAssembler(CanImuLayout layout)
    : layout_(std::move(layout)),
      complete_mask_((1u << layout_.frames().size()) - 1u),
      counter_(layout_.counter_bits(), kPendingSamples) {}

std::size_t CanSampleAssembler::pending_samples() const noexcept {
  return static_cast<std::size_t>(
      std::count_if(slots_.begin(), slots_.end(), [](const Slot& s) { return s.active; }));
}

void CanSampleAssembler::finish() noexcept {
  for (Slot& slot : slots_) {
    if (slot.active) ++stats_.incomplete_samples;
    slot.active = false;
  }
  counter_.restart();
  has_emitted_ = false;
  reset_pending_ = false;
}

CanSampleAssembler::Slot* CanSampleAssembler::allocate_slot() noexcept {
  Slot* oldest = &slots_[0];
  for (Slot& slot : slots_) {
    if (!slot.active) {
      slot = Slot{};
      slot.active = true;
      return &slot;
    }
    if (slot.unwrapped < oldest->unwrapped) oldest = &slot;
  }
  ++stats_.incomplete_samples;  // window full: give up the oldest
  *oldest = Slot{};
  oldest->active = true;
  return oldest;
}

void CanSampleAssembler::drop_pending_older_than(std::uint32_t unwrapped) noexcept {
  for (Slot& slot : slots_) {
    if (slot.active && slot.unwrapped < unwrapped) {
      slot.active = false;
      ++stats_.incomplete_samples;
    }
  }
}

bool CanSampleAssembler::push(const can_frame& frame) noexcept {
  ++stats_.frames_in;
  if ((frame.can_id & (CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0) {
    ++stats_.non_data_frames;
    return false;
  }
  const int frame_index = layout_.frame_index(frame.can_id);
  if (frame_index < 0) {
    ++stats_.unknown_id;
    return false;
  }
  if (frame.len != layout_.dlc()) {
    ++stats_.bad_dlc;
    return false;
  }
  const CanFrameSpec& spec = layout_.frames()[static_cast<std::size_t>(frame_index)];
  const auto& signals = layout_.signals();
  const auto wire_counter = static_cast<std::uint32_t>(
      read_signal(frame, signals[static_cast<std::size_t>(spec.counter_signal)]));
  const std::uint32_t bit = 1u << frame_index;

  Slot* slot = nullptr;
  for (Slot& s : slots_) {
    if (s.active && s.wire_counter == wire_counter) slot = &s;
  }
  if (slot == nullptr) {
    const SampleCounter::Step step = counter_.classify(wire_counter);
    switch (step.kind) {
      case SampleCounter::Kind::repeat:
      case SampleCounter::Kind::late:
        ++stats_.late_frames;
        return false;
      case SampleCounter::Kind::reset:
        ++stats_.counter_resets;
        for (Slot& s : slots_) {
          if (s.active) ++stats_.incomplete_samples;
          s.active = false;
        }
        reset_pending_ = true;
        break;
      case SampleCounter::Kind::advance:
        stats_.lost_samples += step.lost;
        break;
      case SampleCounter::Kind::first:
        break;
    }
    counter_.accept(wire_counter, step);
    slot = allocate_slot();
    slot->wire_counter = wire_counter;
    slot->unwrapped = step.unwrapped;
  }
  if ((slot->frames_mask & bit) != 0) {
    ++stats_.duplicate_frames;
    return false;
  }
  ++stats_.frames_ok;
  slot->frames_mask |= bit;
  if (spec.status_signal >= 0) {
    slot->status |= frame.data[signals[static_cast<std::size_t>(spec.status_signal)].start_byte];
  }
  for (int r : spec.rate_signals) {
    const CanSignal& s = signals[static_cast<std::size_t>(r)];
    slot->rate_dps[axis_of(s.role)] = rate_of(frame, s);
  }
  if (slot->frames_mask != complete_mask_) return false;

  DecodedImuSample sample{};
  sample.wire.counter = slot->wire_counter;
  std::copy(std::begin(slot->rate_dps), std::end(slot->rate_dps), sample.wire.rate_dps);
  sample.wire.status = slot->status;
  sample.counter_unwrapped = slot->unwrapped;
  sample.counter_reset = reset_pending_;
  if (has_emitted_ && !reset_pending_) {
    sample.lost_before = slot->unwrapped - last_emitted_unwrapped_ - 1;
  }
  slot->active = false;
  drop_pending_older_than(sample.counter_unwrapped);
  has_emitted_ = true;
  reset_pending_ = false;
  last_emitted_unwrapped_ = sample.counter_unwrapped;
  ++stats_.samples_ok;
  sample_ = sample;
  return true;
}

}  // namespace sweepbench::drivers
