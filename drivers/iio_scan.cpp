#include "drivers/iio_scan.h"

#include <algorithm>
#include <charconv>
#include <stdexcept>

namespace sweepbench::drivers {
namespace {

class TypeParser {
 public:
  // Parses `rest`, quoting `original` in messages.
  TypeParser(std::string_view original, std::string_view rest) : original_(original), rest_(rest) {}

  [[noreturn]] void fail(const std::string& message) const {
    throw std::invalid_argument("iio scan type '" + printable(original_) + "': " + message);
  }

  void expect(std::string_view token, const char* what) {
    if (rest_.substr(0, token.size()) != token) fail(std::string("expected ") + what);
    rest_.remove_prefix(token.size());
  }

  bool accept(std::string_view token) {
    if (rest_.substr(0, token.size()) != token) return false;
    rest_.remove_prefix(token.size());
    return true;
  }

  // 1..4 decimal digits (no sign, no spaces); no valid field is longer.
  unsigned number(const char* what) {
    std::size_t digits = 0;
    while (digits < rest_.size() && rest_[digits] >= '0' && rest_[digits] <= '9') ++digits;
    if (digits == 0) fail(std::string("expected a number for ") + what);
    if (digits > 4) fail(std::string(what) + " is too large");
    unsigned value = 0;
    std::from_chars(rest_.data(), rest_.data() + digits, value);
    rest_.remove_prefix(digits);
    return value;
  }

  bool done() const { return rest_.empty(); }

 private:
  // Quotes fuzz-grade input safely: control and non-ASCII bytes as \xNN, at most 64 chars.
  static std::string printable(std::string_view text) {
    std::string out;
    for (std::size_t i = 0; i < text.size() && i < 64; ++i) {
      const auto c = static_cast<unsigned char>(text[i]);
      if (c >= 0x20 && c < 0x7F) {
        out += static_cast<char>(c);
      } else {
        static constexpr char kHex[] = "0123456789abcdef";
        out += "\\x";
        out += kHex[c >> 4];
        out += kHex[c & 0xF];
      }
    }
    if (text.size() > 64) out += "...";
    return out;
  }

  std::string_view original_;
  std::string_view rest_;
};

std::size_t round_up(std::size_t value, std::size_t multiple) {
  return (value + multiple - 1) / multiple * multiple;
}

}  // namespace

IioScanType parse_iio_scan_type(std::string_view text) {
  std::string_view body = text;
  if (!body.empty() && body.back() == '\n') body.remove_suffix(1);
  TypeParser p(text, body);
  IioScanType type;
  if (p.accept("le:")) {
    type.byte_order = ByteOrder::little;
  } else if (p.accept("be:")) {
    type.byte_order = ByteOrder::big;
  } else {
    p.fail("expected 'le:' or 'be:' at the start");
  }
  if (p.accept("s")) {
    type.is_signed = true;
  } else if (p.accept("u")) {
    type.is_signed = false;
  } else {
    p.fail("expected 's' or 'u' after the byte order");
  }
  type.real_bits = p.number("real bits");
  p.expect("/", "'/' after the real bits");
  type.storage_bits = p.number("storage bits");
  type.repeat = 1;
  if (p.accept("X")) {
    type.repeat = p.number("repeat");
    if (type.repeat < 1 || type.repeat > IioScanType::kMaxRepeat) {
      p.fail("repeat must be 1.." + std::to_string(IioScanType::kMaxRepeat) + ", got " +
             std::to_string(type.repeat));
    }
  }
  p.expect(">>", "'>>' before the shift");
  type.shift = p.number("shift");
  if (!p.done()) p.fail("unexpected characters after the shift");
  if (type.storage_bits != 8 && type.storage_bits != 16 && type.storage_bits != 32 &&
      type.storage_bits != 64) {
    p.fail("storage bits must be 8, 16, 32 or 64, got " + std::to_string(type.storage_bits));
  }
  if (type.real_bits < 1 || type.real_bits > type.storage_bits) {
    p.fail("real bits must be 1.." + std::to_string(type.storage_bits) + ", got " +
           std::to_string(type.real_bits));
  }
  if (type.shift + type.real_bits > type.storage_bits) {
    p.fail("shift " + std::to_string(type.shift) + " + real bits " +
           std::to_string(type.real_bits) + " exceed storage bits " +
           std::to_string(type.storage_bits));
  }
  return type;
}

std::string format_iio_scan_type(const IioScanType& type) {
  std::string out = type.byte_order == ByteOrder::little ? "le:" : "be:";
  out += type.is_signed ? 's' : 'u';
  out += std::to_string(type.real_bits) + "/" + std::to_string(type.storage_bits);
  if (type.repeat > 1) out += "X" + std::to_string(type.repeat);
  out += ">>" + std::to_string(type.shift);
  return out;
}

IioScanLayout::IioScanLayout(std::vector<IioChannel> enabled) {
  if (enabled.empty()) throw std::invalid_argument("iio scan layout: no enabled channels");
  std::stable_sort(enabled.begin(), enabled.end(), [](const IioChannel& a, const IioChannel& b) {
    return a.scan_index < b.scan_index;
  });
  std::size_t bytes = 0;
  std::size_t largest = 1;
  for (std::size_t i = 0; i < enabled.size(); ++i) {
    const IioChannel& channel = enabled[i];
    if (i > 0 && channel.scan_index == enabled[i - 1].scan_index) {
      throw std::invalid_argument("iio scan layout: channels '" + enabled[i - 1].name + "' and '" +
                                  channel.name + "' share scan index " +
                                  std::to_string(channel.scan_index));
    }
    // A hand-built IioScanType may bypass the parser: keep decode()'s reads in bounds.
    const IioScanType& t = channel.type;
    if ((t.storage_bits != 8 && t.storage_bits != 16 && t.storage_bits != 32 &&
         t.storage_bits != 64) ||
        t.real_bits < 1 || t.shift + t.real_bits > t.storage_bits || t.repeat < 1 ||
        t.repeat > IioScanType::kMaxRepeat) {
      throw std::invalid_argument("iio scan layout: channel '" + channel.name + "': invalid type " +
                                  format_iio_scan_type(t));
    }
    const std::size_t length = t.element_bytes();
    bytes = round_up(bytes, length);
    channels_.push_back(IioChannelPlacement{channel, bytes, value_count_});
    bytes += length;
    value_count_ += t.repeat;
    largest = std::max(largest, length);
  }
  scan_bytes_ = round_up(bytes, largest);
}

const IioChannelPlacement* IioScanLayout::find(std::string_view name) const noexcept {
  for (const IioChannelPlacement& placement : channels_) {
    if (placement.channel.name == name) return &placement;
  }
  return nullptr;
}

void IioScanLayout::decode(const std::uint8_t* scan, std::int64_t* values) const noexcept {
  for (const IioChannelPlacement& placement : channels_) {
    const IioScanType& t = placement.channel.type;
    const std::size_t size = t.storage_bytes();
    for (unsigned r = 0; r < t.repeat; ++r) {
      const std::uint64_t raw =
          load_uint(scan + placement.offset_bytes + r * size, size, t.byte_order) >> t.shift;
      const std::uint64_t mask =
          t.real_bits >= 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << t.real_bits) - 1;
      values[placement.first_value + r] =
          t.is_signed ? sign_extend(raw, t.real_bits) : static_cast<std::int64_t>(raw & mask);
    }
  }
}

void IioScanLayout::encode(const std::int64_t* values, std::uint8_t* scan) const {
  std::fill(scan, scan + scan_bytes_, std::uint8_t{0});
  for (const IioChannelPlacement& placement : channels_) {
    const IioScanType& t = placement.channel.type;
    const std::size_t size = t.storage_bytes();
    for (unsigned r = 0; r < t.repeat; ++r) {
      const std::int64_t value = values[placement.first_value + r];
      const std::uint64_t mask =
          t.real_bits >= 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << t.real_bits) - 1;
      bool fits = true;
      if (t.real_bits < 64) {
        if (t.is_signed) {
          const std::int64_t half = std::int64_t{1} << (t.real_bits - 1);
          fits = value >= -half && value < half;
        } else {
          fits = value >= 0 && static_cast<std::uint64_t>(value) <= mask;
        }
      }
      if (!fits) {
        throw std::out_of_range("iio channel '" + placement.channel.name + "': value " +
                                std::to_string(value) + " does not fit " + format_iio_scan_type(t));
      }
      const std::uint64_t bits = (static_cast<std::uint64_t>(value) & mask) << t.shift;
      store_uint(scan + placement.offset_bytes + r * size, size, bits, t.byte_order);
    }
  }
}

}  // namespace sweepbench::drivers
