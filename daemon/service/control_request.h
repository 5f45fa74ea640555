// The control socket's request parsing, without any I/O or run control
// (daemon/service/control_socket.h does those): one line of bytes from an untrusted client becomes
// either a typed ControlRequest or an error reply. Pure, so that tests and the fuzzer
// (tests/fuzz/fuzz_control_request.cpp) can throw anything at it without a bench.
//
// Every byte is hostile. Before nlohmann's parser sees a line, check_json_limits() walks its
// bytes once (tracking string state and bracket depth, never recursing) and refuses:
//   - lines longer than kMaxRequestBytes,
//   - nesting deeper than kMaxJsonDepth (the parser, the destructor and dump() recurse per
//     level: 100,000 levels overflow the stack, 10,000 become a 200 MB indented config.json),
//   - a string (value or key) longer than kMaxJsonStringBytes as written,
//   - an array of more than kMaxJsonArrayElements elements,
//   - invalid UTF-8 anywhere (nlohmann would store it and dump() would throw later).
// Numbers beyond the double range (1e309) are refused by the parser, naming the number. Each
// refusal names the limit and where: "request: nesting deeper than 32 levels at byte 123".
//
// Replies never echo raw bytes: error texts go through escape_bytes() (anything not printable
// ASCII becomes \xNN), and serialize_reply() dumps with error_handler_t::replace as a second
// line of defence.
#pragma once

#include <cstddef>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>

#include "drivers/config_json.h"

namespace sweepbench::daemon {

// One request line, without its '\n'.
inline constexpr std::size_t kMaxRequestBytes = 1 << 20;
// Containers ({ or [) open at once; {"cmd":"run","test":{...}} uses 2 before the test's own.
inline constexpr std::size_t kMaxJsonDepth = 32;
// Bytes of any one string value or object key as written between its quotes (escapes count
// as written), so no field can carry a megabyte into logs, run ids or file names.
inline constexpr std::size_t kMaxJsonStringBytes = 4096;
// Elements of any one array.
inline constexpr std::size_t kMaxJsonArrayElements = 10000;

// text with every byte that is not printable ASCII written as \xNN and '\' as "\\": safe to
// log and to put in a reply whatever the client sent.
using drivers::config_json::escape_bytes;  // drivers/config_json.h

// The first violation of the limits above in raw JSON text ("" when none), e.g.
// "nesting deeper than 32 levels at byte 123". Linear time, constant stack; does not check
// the JSON grammar (the parser does, after this).
std::string check_json_limits(std::string_view text);

// text parsed as JSON under the limits above. Throws std::invalid_argument
// "<context>: <problem>" (escaped: printable ASCII only) for a limit, a syntax error, invalid
// UTF-8 or a number out of range; nothing else escapes it but std::bad_alloc.
nlohmann::json parse_limited_json(std::string_view text, const std::string& context);

// The run request's "operator" (who says they run it): at most this many bytes.
inline constexpr std::size_t kMaxOperatorBytes = 64;
// The run request's "override.expired_calibration" (why a run goes ahead with a calibration
// past due): at most this many bytes.
inline constexpr std::size_t kMaxOverrideReasonBytes = 512;

enum class ControlCommand { run, status, abort, confirm, list, get, subscribe, reset };

struct ControlRequest {
  ControlCommand command = ControlCommand::status;
  nlohmann::json test;             // run: the test config object (not yet validated)
  std::string source = "request";  // run: where the test came from, for messages and reports
  bool subscribe = false;          // run: also receive the run's events
  std::string operator_name;       // run: the request's "operator" ("" when not given)
  // run: "override": {"expired_calibration": reason}, the reason when given.
  std::optional<std::string> expired_calibration_override;
  std::string run_id;  // get: checked by safe_run_id()
};

struct ParsedControlRequest {
  std::optional<ControlRequest> request;  // set when the line is a well-formed request
  nlohmann::json error;                   // otherwise the reply: {"ok": false, "error": ...}
};

// One request line (without '\n') to a typed request or an error reply. Never throws but
// std::bad_alloc. A run request is strict: keys other than cmd, test, source, subscribe,
// override and operator are refused by name (a misspelt "operator" must not vanish from the
// report); "operator" is 1-64 bytes without control characters, "override" an object with
// only "expired_calibration", a reason of 1-512 bytes, not blank, without control characters.
ParsedControlRequest parse_control_request(std::string_view line);

// {"ok": false, "error": escape_bytes(message)}.
nlohmann::json error_reply(std::string_view message);

// reply as one line ending in '\n'. Invalid UTF-8 is replaced (U+FFFD), and a reply that cannot
// be serialised at all becomes a fixed error line; throws only std::bad_alloc.
std::string serialize_reply(const nlohmann::json& reply);

// Run ids are directory names under runs/: letters, digits, '-', '_', '.', not starting with
// '.', at most 200 bytes, so that nothing can leave runs/.
bool safe_run_id(std::string_view id);

}  // namespace sweepbench::daemon
