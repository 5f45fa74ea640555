// The CSV reader's fast number parser against std::from_chars, bit for bit: it must either give
// exactly from_chars' double for the same text and stop where from_chars stops, or decline.
#include <gtest/gtest.h>

#include <bit>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <random>
#include <string>

#include "daemon/record/decimal_double.h"

using sweepbench::daemon::parse_decimal_double;

namespace {

// True if the fast parser handled text; then its value and end must equal from_chars'.
bool SameAsFromChars(const std::string& text) {
  double fast = 0.0;
  const char* fast_end = parse_decimal_double(text.data(), text.data() + text.size(), fast);
  if (fast_end == nullptr) return false;
  double reference = 0.0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), reference);
  EXPECT_EQ(ec, std::errc()) << text;
  EXPECT_EQ(end, fast_end) << text;
  EXPECT_EQ(std::bit_cast<std::uint64_t>(fast), std::bit_cast<std::uint64_t>(reference))
      << text << ": " << fast << " vs " << reference;
  return true;
}

std::string Shortest(double x) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, x);
  return std::string(buf, r.ptr);
}

}  // namespace

TEST(DecimalDouble, WhatTheStreamWriterProduces) {
  for (const char* text : {"0",
                           "-0",
                           "0.0025",
                           "5e-04",
                           "0.051000000000000004",
                           "248",
                           "-0.00014199902340018464",
                           "5.760383815722255e-05",
                           "1.133577",
                           "-4.818676",
                           "1e6",
                           "1000000.0025",
                           "007",
                           "1E5",
                           "2e+03",
                           "9007199254740993",
                           "9007199254740992",
                           "1.7976931348623157e308",
                           "2.2250738585072014e-308",
                           "4.9e-324",
                           "1e23",
                           "8.98846567431158e307"})
    SameAsFromChars(text);
  EXPECT_TRUE(SameAsFromChars("5e-04"));
  EXPECT_TRUE(SameAsFromChars("0.051000000000000004"));
  EXPECT_TRUE(SameAsFromChars("-0.00014199902340018464"));
  double v = 1.0;
  const std::string minus_zero = "-0";
  ASSERT_NE(parse_decimal_double(minus_zero.data(), minus_zero.data() + 2, v), nullptr);
  EXPECT_TRUE(std::signbit(v));
}

TEST(DecimalDouble, DeclinesWhatItDoesNotHandle) {
  for (const char* text :
       {"", "-", ".5", "5.", "+1", "inf", "nan", "-inf", "1e", "1e+", "1e12345",
        "12345678901234567890", "0.12345678901234567890", "1e-400", "1e400", " 1", "x"}) {
    double v = 0.0;
    const std::string s = text;
    EXPECT_EQ(parse_decimal_double(s.data(), s.data() + s.size(), v), nullptr) << s;
  }
}

TEST(DecimalDouble, StopsWhereFromCharsStops) {
  for (const char* text : {"1,2", "1.5x", "1e5e", "-2.5\r", "3 ", "0.1.2", "1e5.5", "12-3"})
    EXPECT_TRUE(SameAsFromChars(text)) << text;
}

// Shortest round-trip and fixed-precision renderings of random doubles over the whole exponent
// range, and random digit strings: every one the fast parser takes must match from_chars.
TEST(DecimalDouble, MatchesFromCharsOnRandomNumbers) {
  std::mt19937_64 rng(20261217);
  std::size_t handled = 0, total = 0;
  char buf[64];
  for (int i = 0; i < 300000; ++i) {
    const double x = std::bit_cast<double>(rng());
    if (!std::isfinite(x)) continue;
    total += 2;
    handled += SameAsFromChars(Shortest(x)) ? 1 : 0;
    std::snprintf(buf, sizeof buf, "%.*g", static_cast<int>(1 + rng() % 19), x);
    handled += SameAsFromChars(buf) ? 1 : 0;
  }
  std::uniform_real_distribution<double> log_magnitude(-30.0, 30.0);
  for (int i = 0; i < 300000; ++i) {
    const double x = std::pow(10.0, log_magnitude(rng)) * ((rng() & 1) ? -1.0 : 1.0);
    total += 2;
    handled += SameAsFromChars(Shortest(x)) ? 1 : 0;
    std::snprintf(buf, sizeof buf, "%.*e", static_cast<int>(rng() % 19), x);
    handled += SameAsFromChars(buf) ? 1 : 0;
  }
  for (int i = 0; i < 300000; ++i) {
    std::string s = std::to_string(rng() % 10'000'000'000'000'000'000ull);
    s.insert(rng() % s.size() + 1, ".");
    s += "e" + std::to_string(static_cast<int>(rng() % 120) - 90);
    ++total;
    handled += SameAsFromChars(s) ? 1 : 0;
  }
  // Midpoints between adjacent doubles, written exactly with 17+ digits, are ties or near-ties:
  // the parser must decline or agree.
  for (int i = 0; i < 100000; ++i) {
    const double x = std::abs(std::bit_cast<double>(rng() >> 2));
    std::snprintf(buf, sizeof buf, "%.18e", x + (std::nextafter(x, INFINITY) - x) / 2);
    ++total;
    handled += SameAsFromChars(buf) ? 1 : 0;
  }
  // Most of them are in its range.
  EXPECT_GT(static_cast<double>(handled), 0.5 * static_cast<double>(total));
}

TEST(DecimalDouble, PairLineTakesOnlyThePlainForm) {
  using sweepbench::daemon::parse_decimal_pair_line;
  auto next = [](const std::string& s, double& a, double& b) -> long {
    const char* p = parse_decimal_pair_line(s.data(), s.data() + s.size(), a, b);
    return p == nullptr ? -1 : p - s.data();
  };
  double a = 0.0, b = 0.0;
  EXPECT_EQ(next("0.5,-2e-3\nrest", a, b), 10);
  EXPECT_EQ(a, 0.5);
  EXPECT_EQ(b, -2e-3);
  EXPECT_EQ(next("1,2\r\n", a, b), 5);
  EXPECT_EQ(next("1,2", a, b), 3);  // the last line without a line end
  for (const char* other : {"1, 2\n", " 1,2\n", "1,2 \n", "1,2,3\n", "1\n", "1,2\r", "1,2\rx\n",
                            "1,\n", ",2\n", "1;2\n", "1,inf\n", "t_s,value\n"})
    EXPECT_EQ(next(other, a, b), -1) << other;
}
