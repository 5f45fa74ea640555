// Fast exact parsing of the decimal numbers the stream CSV writer produces (drivers/stream_csv.h:
// std::to_chars shortest round-trip, e.g. "0.051000000000000004", "5e-04", "-0.0039217115586811").
// std::from_chars costs about 225 instructions a number on this toolchain and was the largest
// single part of `sweepbench analyze`; this handles the common shapes in a fraction of that and
// leaves everything else (and the rare value it cannot round provably) to std::from_chars.
#pragma once

namespace sweepbench::daemon {

// Parses [-]digits[.digits][(e|E)[+|-]digits] at first (stopping at the first character that
// does not continue that shape, or at last) into value, correctly rounded to nearest: the same
// double std::from_chars gives for that text. Returns the end of the number, or nullptr when the
// text is not of that shape (no digit before or after a '.', ".5", "inf", "+1", ...), has more
// than 19 significant digits, an exponent outside a range that always gives a normal double, or
// falls within rounding error of a tie between two doubles: the caller then uses std::from_chars,
// which decides all of those (and reports the errors). Does not allocate; no locale.
const char* parse_decimal_double(const char* first, const char* last, double& value);

// A stream CSV data line in its plain form, "a,b" ending in LF, CRLF or at last: both numbers
// as parse_decimal_double reads them. Returns the start of the next line (last at the end), or
// nullptr when the line is anything else (spaces, other number shapes, more fields), which
// the caller then reads the general way.
const char* parse_decimal_pair_line(const char* first, const char* last, double& a, double& b);

}  // namespace sweepbench::daemon
