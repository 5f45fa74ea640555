#include "daemon/service/control_request.h"

#include <array>
#include <cstdio>
#include <stdexcept>

namespace sweepbench::daemon {

namespace {

using Json = nlohmann::json;

std::string at_byte(std::size_t offset) {
  return " at byte " + std::to_string(offset);
}

// Length of the valid UTF-8 sequence starting at text[i] (which is >= 0x80), or 0 when it is
// not one (RFC 3629: no overlong forms, no surrogates, nothing above U+10FFFF).
std::size_t utf8_sequence_length(std::string_view text, std::size_t i) {
  const auto byte = [&](std::size_t k) -> unsigned {
    return i + k < text.size() ? static_cast<unsigned char>(text[i + k]) : 0u;
  };
  const unsigned lead = byte(0);
  std::size_t length = 0;
  unsigned second_min = 0x80;
  unsigned second_max = 0xBF;
  if (lead >= 0xC2 && lead <= 0xDF) {
    length = 2;
  } else if (lead >= 0xE0 && lead <= 0xEF) {
    length = 3;
    if (lead == 0xE0) second_min = 0xA0;  // overlong
    if (lead == 0xED) second_max = 0x9F;  // UTF-16 surrogates
  } else if (lead >= 0xF0 && lead <= 0xF4) {
    length = 4;
    if (lead == 0xF0) second_min = 0x90;  // overlong
    if (lead == 0xF4) second_max = 0x8F;  // above U+10FFFF
  } else {
    return 0;
  }
  if (byte(1) < second_min || byte(1) > second_max) return 0;
  for (std::size_t k = 2; k < length; ++k)
    if (byte(k) < 0x80 || byte(k) > 0xBF) return 0;
  return length;
}

// nlohmann's what() without its "[json.exception.parse_error.101] " prefix.
std::string json_message(const Json::exception& e) {
  const std::string_view what = e.what();
  const auto end = what.find("] ");
  return escape_bytes(end == std::string_view::npos ? what : what.substr(end + 2));
}

ParsedControlRequest refuse(std::string_view message) {
  return {std::nullopt, error_reply(message)};
}

const char* const kCommandList = "run, status, abort, confirm, list, get, subscribe, reset";
const char* const kRunKeys[] = {"cmd", "test", "source", "subscribe", "override", "operator"};

// Why text cannot be a bounded human text ("" when it can): empty, blank, longer than
// max_bytes, or holding a control character. UTF-8 was checked with the line.
std::string human_text_problem(const std::string& text, std::size_t max_bytes) {
  if (text.find_first_not_of(" \t") == std::string::npos) return "must not be empty or blank";
  if (text.size() > max_bytes)
    return "longer than " + std::to_string(max_bytes) + " bytes (got " +
           std::to_string(text.size()) + ")";
  for (std::size_t i = 0; i < text.size(); ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c < 0x20 || c == 0x7F) return "holds a control character at byte " + std::to_string(i);
  }
  return "";
}

// The run request's keys beyond test/source/subscribe: "operator" and "override". Returns the
// refusal ("" when they are fine).
std::string read_run_extras(const Json& req, ControlRequest& r) {
  for (auto it = req.begin(); it != req.end(); ++it) {
    bool known = false;
    for (const char* k : kRunKeys) known = known || it.key() == k;
    if (!known) {
      std::string allowed;
      for (const char* k : kRunKeys) allowed += std::string(allowed.empty() ? "" : ", ") + k;
      return "run: unknown key \"" + it.key().substr(0, 64) +
             (it.key().size() > 64 ? "...\"" : "\"") + " (allowed: " + allowed + ")";
    }
  }
  if (const auto op = req.find("operator"); op != req.end()) {
    if (!op->is_string()) return "run: \"operator\" must be a string";
    r.operator_name = op->get<std::string>();
    if (const std::string why = human_text_problem(r.operator_name, kMaxOperatorBytes);
        !why.empty())
      return "run: \"operator\" " + why;
  }
  if (const auto ov = req.find("override"); ov != req.end()) {
    if (!ov->is_object())
      return "run: \"override\" must be an object {\"expired_calibration\": \"<reason>\"}";
    for (auto it = ov->begin(); it != ov->end(); ++it)
      if (it.key() != "expired_calibration")
        return "run: unknown key \"override." + it.key().substr(0, 64) +
               "\" (allowed: override.expired_calibration)";
    const auto reason = ov->find("expired_calibration");
    if (reason == ov->end())
      return "run: \"override\" must name what it overrides: {\"expired_calibration\": "
             "\"<reason>\"}";
    if (!reason->is_string())
      return "run: \"override.expired_calibration\" must be a string (the reason)";
    const std::string text = reason->get<std::string>();
    if (const std::string why = human_text_problem(text, kMaxOverrideReasonBytes); !why.empty())
      return "run: \"override.expired_calibration\" " + why;
    r.expired_calibration_override = text;
  }
  return "";
}

}  // namespace


std::string check_json_limits(std::string_view text) {
  if (text.size() > kMaxRequestBytes)
    return "longer than " + std::to_string(kMaxRequestBytes) + " bytes";
  // Per open container: is it an array, and how many commas it has seen at its own level.
  std::array<bool, kMaxJsonDepth> is_array{};
  std::array<std::size_t, kMaxJsonDepth> commas{};
  std::size_t depth = 0;
  bool in_string = false;
  bool escaped = false;
  std::size_t string_start = 0;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c >= 0x80) {
      const std::size_t length = utf8_sequence_length(text, i);
      if (length == 0) return "invalid UTF-8" + at_byte(i);
      i += length - 1;
      escaped = false;
    } else if (in_string) {
      if (escaped)
        escaped = false;
      else if (c == '\\')
        escaped = true;
      else if (c == '"')
        in_string = false;
    } else if (c == '"') {
      in_string = true;
      string_start = i;
    } else if (c == '{' || c == '[') {
      if (depth == kMaxJsonDepth)
        return "nesting deeper than " + std::to_string(kMaxJsonDepth) + " levels" + at_byte(i);
      is_array[depth] = c == '[';
      commas[depth] = 0;
      ++depth;
    } else if (c == '}' || c == ']') {
      if (depth > 0) --depth;  // a mismatch is the parser's to report
    } else if (c == ',' && depth > 0 && is_array[depth - 1]) {
      if (++commas[depth - 1] >= kMaxJsonArrayElements)
        return "array longer than " + std::to_string(kMaxJsonArrayElements) + " elements" +
               at_byte(i);
    }
    // i is now the last byte seen; a string counts every byte between its quotes.
    if (in_string && i - string_start > kMaxJsonStringBytes)
      return "string longer than " + std::to_string(kMaxJsonStringBytes) + " bytes" +
             at_byte(string_start);
  }
  return "";
}

Json parse_limited_json(std::string_view text, const std::string& context) {
  const std::string problem = check_json_limits(text);
  if (!problem.empty()) throw std::invalid_argument(escape_bytes(context) + ": " + problem);
  try {
    return Json::parse(text);
  } catch (const Json::parse_error& e) {
    throw std::invalid_argument(escape_bytes(context) + ": invalid JSON: " + json_message(e));
  } catch (const Json::out_of_range& e) {
    // 406: a number beyond the double range, e.g. 1e309.
    throw std::invalid_argument(escape_bytes(context) + ": " + json_message(e) +
                                " (numbers must fit a double)");
  } catch (const Json::exception& e) {
    throw std::invalid_argument(escape_bytes(context) + ": " + json_message(e));
  }
}

ParsedControlRequest parse_control_request(std::string_view line) {
  Json req;
  try {
    req = parse_limited_json(line, "request");
  } catch (const std::invalid_argument& e) {
    return refuse(e.what());
  }
  if (!req.is_object())
    return refuse(std::string("request: expected an object with a string \"cmd\", got ") +
                  req.type_name());
  const auto cmd_it = req.find("cmd");
  if (cmd_it == req.end() || !cmd_it->is_string())
    return refuse("request: expected an object with a string \"cmd\"");
  const std::string& cmd = cmd_it->get_ref<const std::string&>();
  ControlRequest r;
  if (cmd == "status") {
    r.command = ControlCommand::status;
  } else if (cmd == "abort") {
    r.command = ControlCommand::abort;
  } else if (cmd == "confirm") {
    r.command = ControlCommand::confirm;
  } else if (cmd == "list") {
    r.command = ControlCommand::list;
  } else if (cmd == "subscribe") {
    r.command = ControlCommand::subscribe;
  } else if (cmd == "reset") {
    r.command = ControlCommand::reset;
  } else if (cmd == "get") {
    r.command = ControlCommand::get;
    const auto id = req.find("run_id");
    if (id == req.end() || !id->is_string()) return refuse("get: \"run_id\" (string) is required");
    r.run_id = id->get<std::string>();
    if (!safe_run_id(r.run_id)) return refuse("get: bad run_id '" + r.run_id + "'");
  } else if (cmd == "run") {
    r.command = ControlCommand::run;
    const auto test = req.find("test");
    if (test == req.end() || !test->is_object())
      return refuse("run: \"test\" must be the test config object");
    if (const auto source = req.find("source"); source != req.end()) {
      if (!source->is_string()) return refuse("run: \"source\" must be a string");
      r.source = source->get<std::string>();
    }
    if (const auto sub = req.find("subscribe"); sub != req.end()) {
      if (!sub->is_boolean()) return refuse("run: \"subscribe\" must be true or false");
      r.subscribe = sub->get<bool>();
    }
    if (const std::string why = read_run_extras(req, r); !why.empty()) return refuse(why);
    r.test = std::move(*test);
  } else {
    return refuse("unknown cmd '" + cmd + "' (" + kCommandList + ")");
  }
  return {std::move(r), Json()};
}

Json error_reply(std::string_view message) {
  return {{"ok", false}, {"error", escape_bytes(message)}};
}

std::string serialize_reply(const Json& reply) {
  try {
    return reply.dump(-1, ' ', false, Json::error_handler_t::replace) + "\n";
  } catch (const Json::exception&) {
    // Not reachable with replace; kept so that no reply can take the control thread down.
    return "{\"ok\":false,\"error\":\"internal error: the reply could not be serialised\"}\n";
  }
}

bool safe_run_id(std::string_view id) {
  if (id.empty() || id.size() > 200 || id[0] == '.') return false;
  for (const char c : id)
    if (!((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '-' ||
          c == '_' || c == '.'))
      return false;
  return true;
}

}  // namespace sweepbench::daemon
