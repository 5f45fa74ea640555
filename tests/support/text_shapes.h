// Shapes of identifiers in reports, checked without std::regex (GCC 12 under the sanitizers
// warns -Wmaybe-uninitialized inside <regex>, and the project builds with -Werror).
#pragma once

#include <cstddef>
#include <string_view>

namespace sweepbench::testing {

inline bool is_lower_hex(char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); }

// n lower-case hex digits.
inline bool is_lower_hex_of_length(std::string_view s, std::size_t n) {
  if (s.size() != n) return false;
  for (char c : s)
    if (!is_lower_hex(c)) return false;
  return true;
}

// A random (version 4, RFC 4122 variant) UUID: xxxxxxxx-xxxx-4xxx-[89ab]xxx-xxxxxxxxxxxx.
inline bool is_uuid_v4(std::string_view s) {
  if (s.size() != 36) return false;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const bool dash = i == 8 || i == 13 || i == 18 || i == 23;
    if (dash ? s[i] != '-' : !is_lower_hex(s[i])) return false;
  }
  return s[14] == '4' && (s[19] == '8' || s[19] == '9' || s[19] == 'a' || s[19] == 'b');
}

}  // namespace sweepbench::testing
