// The control socket treats every byte as hostile: invalid UTF-8, numbers beyond the double
// range, deep nesting, over-long strings and arrays get an error reply naming the limit and
// where (printable ASCII only), never a crash; the connection and the daemon go on. The socket
// caps its connections and, out of file descriptors, refuses clients with a reply instead of
// spinning on a readable listener. A run request is strict (unknown keys are refused by name)
// and carries the operator and the expired-calibration override, bounded and checked.
#include <fcntl.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "daemon/cli/cli_client.h"
#include "daemon/config/test_config.h"
#include "daemon/run/run_controller.h"
#include "daemon/service/control_request.h"
#include "daemon/service/control_socket.h"
#include "tests/sim/benchsim_process.h"

namespace sweepbench::daemon {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;
using sim::testing::ScratchDir;
using ::testing::HasSubstr;
using ::testing::Not;
using Clock = std::chrono::steady_clock;

bool printable_ascii(const std::string& s) {
  for (const char c : s)
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) > 0x7E) return false;
  return true;
}

// The error text of a refused line; fails the test if the line was accepted or the reply
// cannot be serialised as the socket would.
std::string refusal(const std::string& line) {
  const ParsedControlRequest p = parse_control_request(line);
  EXPECT_FALSE(p.request.has_value()) << line.substr(0, 80);
  if (p.request) return "";
  const std::string wire = serialize_reply(p.error);
  EXPECT_EQ(wire.back(), '\n');
  const Json back = Json::parse(wire);
  EXPECT_FALSE(back["ok"].get<bool>());
  const std::string error = back["error"].get<std::string>();
  EXPECT_TRUE(printable_ascii(error)) << error;
  return error;
}

std::string nested(std::size_t levels) {
  return R"({"cmd":"run","test":{"comment":)" + std::string(levels, '[') +
         std::string(levels, ']') + "}}";
}

Json minimal_test() {
  return Json::parse(R"({
    "name": "t",
    "unit": {"serial_number": "SN-1", "part_number": "PN"},
    "steps": [{"axis": "x"}],
    "sweep": {"law": "log", "f_start_hz": 2, "f_end_hz": 40, "duration_s": 4},
    "amplitude": {"value": 20, "unit": "deg/s"},
    "limits": {"min_bandwidth_hz": 10}
  })");
}

TEST(ControlRequest, ValidRequestsBecomeTypedRequests) {
  auto p = parse_control_request(R"({"cmd":"status"})");
  ASSERT_TRUE(p.request);
  EXPECT_EQ(p.request->command, ControlCommand::status);
  p = parse_control_request(R"({"cmd":"get","run_id":"20260101T000000Z-SN-1"})");
  ASSERT_TRUE(p.request);
  EXPECT_EQ(p.request->run_id, "20260101T000000Z-SN-1");
  const Json run = {
      {"cmd", "run"}, {"test", minimal_test()}, {"source", "t.json"}, {"subscribe", true}};
  p = parse_control_request(run.dump());
  ASSERT_TRUE(p.request);
  EXPECT_EQ(p.request->command, ControlCommand::run);
  EXPECT_EQ(p.request->source, "t.json");
  EXPECT_TRUE(p.request->subscribe);
  EXPECT_NO_THROW(parse_test_config(p.request->test, p.request->source));
}

TEST(ControlRequest, InvalidUtf8InJsonTextIsRefusedWithoutEchoingIt) {
  // A lone lead byte where a value belongs: nlohmann's message quotes it raw.
  EXPECT_THAT(refusal("{\"cmd\":\xc3}"), HasSubstr("invalid UTF-8 at byte 7"));
  EXPECT_THAT(refusal("{\"cmd\":\xc3\xa9}"), HasSubstr("request: invalid JSON"));
  EXPECT_THAT(refusal("\xff\xfe{}"), HasSubstr("invalid UTF-8 at byte 0"));
}

TEST(ControlRequest, InvalidUtf8InAStringValueIsRefused) {
  EXPECT_THAT(refusal("{\"cmd\":\"get\",\"run_id\":\"\xff\"}"),
              HasSubstr("invalid UTF-8 at byte 23"));
  // Overlong '/', a UTF-16 surrogate, above U+10FFFF, a truncated sequence.
  for (const char* bad : {"\xc0\xaf", "\xed\xa0\x80", "\xf4\x90\x80\x80", "\xe2\x82"}) {
    EXPECT_THAT(refusal(std::string("{\"cmd\":\"status\",\"x\":\"") + bad + "\"}"),
                HasSubstr("invalid UTF-8"))
        << bad;
  }
  // Valid UTF-8 is fine where JSON allows it.
  EXPECT_TRUE(parse_control_request("{\"cmd\":\"status\",\"x\":\"\xc3\xa9\xe2\x82\xac\"}").request);
}

TEST(ControlRequest, NumberBeyondDoubleRangeIsRefusedByName) {
  const std::string e = refusal(R"({"cmd":"status","x":1e309})");
  EXPECT_THAT(e, HasSubstr("1e309"));
  EXPECT_THAT(e, HasSubstr("double"));
  EXPECT_THAT(refusal(R"({"cmd":"status","x":-1e309})"), HasSubstr("-1e309"));
  EXPECT_THAT(refusal("{\"cmd\":\"status\",\"x\":1" + std::string(400, '0') + "}"),
              HasSubstr("double"));
}

// Refused at the first byte past the limit, before nlohmann's recursive parser sees anything
// (100,000 levels crashed the old daemon's stack). No timing is asserted (timers jitter here);
// the refusal's offset shows the scan stopped there.
TEST(ControlRequest, DeepNestingIsRefusedBeforeParsing) {
  for (const std::size_t levels : {std::size_t{100000}, std::size_t{10000}, std::size_t{31}}) {
    const std::string e = refusal(nested(levels));
    // {, {, then the 31st [ is the 33rd container: the first [ is at byte 31.
    EXPECT_THAT(e, HasSubstr("request: nesting deeper than 32 levels at byte 61")) << levels;
  }
  // 32 levels are allowed (the run then fails on the config, not on the nesting).
  const ParsedControlRequest ok = parse_control_request(nested(30));
  ASSERT_TRUE(ok.request);
  // Brackets inside a string are text, not nesting.
  EXPECT_TRUE(
      parse_control_request(R"({"cmd":"status","x":")" + std::string(1000, '[') + "\"}").request);
}

TEST(ControlRequest, OverlongStringsAndArraysAreRefusedNamingTheLimit) {
  const std::string at_limit(kMaxJsonStringBytes, 'a');
  EXPECT_TRUE(parse_control_request(R"({"cmd":"status","x":")" + at_limit + "\"}").request);
  EXPECT_THAT(refusal(R"({"cmd":"status","x":")" + at_limit + "a\"}"),
              HasSubstr("string longer than 4096 bytes at byte 20"));
  EXPECT_THAT(refusal("{\"" + at_limit + "b\":1,\"cmd\":\"status\"}"),
              HasSubstr("string longer than 4096 bytes at byte 1"));
  // Escapes count as written: 2049 escaped quotes are 4098 bytes.
  std::string escapes;
  for (int i = 0; i < 2049; ++i) escapes += "\\\"";
  EXPECT_THAT(refusal(R"({"cmd":"status","x":")" + escapes + "\"}"),
              HasSubstr("string longer than 4096"));

  auto array_of = [](std::size_t n) {
    std::string a = "[";
    for (std::size_t i = 0; i < n; ++i) a += i ? ",0" : "0";
    return R"({"cmd":"status","x":)" + a + "]}";
  };
  EXPECT_TRUE(parse_control_request(array_of(kMaxJsonArrayElements)).request);
  EXPECT_THAT(refusal(array_of(kMaxJsonArrayElements + 1)),
              HasSubstr("array longer than 10000 elements at byte"));
  EXPECT_THAT(refusal(std::string(kMaxRequestBytes + 1, ' ')),
              HasSubstr("longer than 1048576 bytes"));
}

TEST(ControlRequest, OverlongSerialNumberIsRefusedByTheTestConfig) {
  Json test = minimal_test();
  test["unit"]["serial_number"] = std::string(kMaxSerialNumberBytes, 'S');
  EXPECT_NO_THROW(parse_test_config(test, "request"));
  test["unit"]["serial_number"] = std::string(kMaxSerialNumberBytes + 1, 'S');
  try {
    parse_test_config(test, "request");
    ADD_FAILURE() << "accepted a 65-character serial number";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("unit.serial_number: longer than 64 characters (got 65)"));
  }
}

TEST(ControlRequest, FieldTypesAreChecked) {
  EXPECT_THAT(refusal(R"({"cmd":"run","test":{},"source":5})"), HasSubstr("\"source\""));
  EXPECT_THAT(refusal(R"({"cmd":"run","test":{},"subscribe":"yes"})"), HasSubstr("\"subscribe\""));
  EXPECT_THAT(refusal(R"({"cmd":"get","run_id":"../../etc"})"), HasSubstr("bad run_id"));
  EXPECT_THAT(refusal(R"({"cmd":"fly"})"), HasSubstr("unknown cmd 'fly'"));
  EXPECT_THAT(refusal(R"([1,2])"), HasSubstr("got array"));
  EXPECT_THAT(refusal("{\"cmd\":\"\x7f\xc3\xa9\"}"), HasSubstr("unknown cmd '\\x7F\\xC3\\xA9'"));
}

TEST(ControlRequest, RunCarriesOperatorAndExpiredCalibrationOverride) {
  Json run = {{"cmd", "run"},
              {"test", minimal_test()},
              {"operator", "J. M\xc3\xbcller"},
              {"override", {{"expired_calibration", "ADC recalibration booked, ticket 4711"}}}};
  auto p = parse_control_request(run.dump());
  ASSERT_TRUE(p.request) << p.error.dump();
  EXPECT_EQ(p.request->operator_name, "J. M\xc3\xbcller");
  ASSERT_TRUE(p.request->expired_calibration_override.has_value());
  EXPECT_EQ(*p.request->expired_calibration_override, "ADC recalibration booked, ticket 4711");
  // Neither given: no operator text, no override.
  p = parse_control_request(Json({{"cmd", "run"}, {"test", minimal_test()}}).dump());
  ASSERT_TRUE(p.request);
  EXPECT_EQ(p.request->operator_name, "");
  EXPECT_FALSE(p.request->expired_calibration_override.has_value());
  // At the bounds.
  run["operator"] = std::string(kMaxOperatorBytes, 'o');
  run["override"]["expired_calibration"] = std::string(kMaxOverrideReasonBytes, 'r');
  EXPECT_TRUE(parse_control_request(run.dump()).request);
}

TEST(ControlRequest, BadOperatorAndOverrideAreRefusedNamingTheField) {
  const auto run_with = [](const char* key, const Json& value) {
    Json run = {{"cmd", "run"}, {"test", minimal_test()}};
    run[key] = value;
    return refusal(run.dump());
  };
  EXPECT_THAT(run_with("operator", 5), HasSubstr("run: \"operator\" must be a string"));
  EXPECT_THAT(run_with("operator", ""), HasSubstr("run: \"operator\" must not be empty"));
  EXPECT_THAT(run_with("operator", "   "), HasSubstr("run: \"operator\" must not be empty"));
  EXPECT_THAT(run_with("operator", std::string(kMaxOperatorBytes + 1, 'o')),
              HasSubstr("run: \"operator\" longer than 64 bytes (got 65)"));
  EXPECT_THAT(run_with("operator", "a\tb"),
              HasSubstr("run: \"operator\" holds a control character at byte 1"));
  EXPECT_THAT(run_with("override", "because"), HasSubstr("run: \"override\" must be an object"));
  EXPECT_THAT(run_with("override", Json::object()),
              HasSubstr("run: \"override\" must name what it overrides"));
  EXPECT_THAT(run_with("override", {{"expired_calibration", true}}),
              HasSubstr("run: \"override.expired_calibration\" must be a string"));
  EXPECT_THAT(run_with("override", {{"expired_calibration", ""}}),
              HasSubstr("run: \"override.expired_calibration\" must not be empty"));
  EXPECT_THAT(run_with("override", {{"expired_calibration", std::string(513, 'r')}}),
              HasSubstr("run: \"override.expired_calibration\" longer than 512 bytes (got 513)"));
  EXPECT_THAT(run_with("override", {{"expired_calibration", "line\nbreak"}}),
              HasSubstr("holds a control character at byte 4"));
  EXPECT_THAT(run_with("override", {{"expired_calibration", "x"}, {"limits", "off"}}),
              HasSubstr("run: unknown key \"override.limits\""));
  // Strict: a misspelt key is refused by name, not silently dropped from the report.
  EXPECT_THAT(run_with("operater", "alice"),
              HasSubstr("run: unknown key \"operater\" (allowed: cmd, test, source, subscribe, "
                        "override, operator)"));
}

TEST(ControlRequest, EscapingAndSerialisationNeverPassRawBytes) {
  EXPECT_EQ(escape_bytes("a\xff\n\\b"), "a\\xFF\\x0A\\\\b");
  // A reply holding invalid UTF-8 (second line of defence) still serialises, as one line.
  const std::string wire = serialize_reply({{"ok", false}, {"error", "bad \xff byte"}});
  EXPECT_EQ(wire.find('\n'), wire.size() - 1);
  EXPECT_TRUE(Json::parse(wire).is_object());
}

// A real socket in a scratch directory, with a RunController that has a bench config but no
// devices: status, list, get and every refusal work without a bench.
class ControlSocketTest : public ::testing::Test {
 protected:
  void SetUp() override {
    BenchConfig bench;
    bench.name = "none";
    bench.data_dir = (dir_.path() / "data").string();
    controller_ = std::make_unique<RunController>(bench, [](const Json&) {});
    socket_path_ = (dir_.path() / "s.sock").string();
    socket_ = std::make_unique<ControlSocket>(socket_path_, "", *controller_);
    socket_->start();
  }
  void TearDown() override {
    socket_.reset();
    controller_.reset();
  }

  ScratchDir dir_;
  std::unique_ptr<RunController> controller_;
  std::string socket_path_;
  std::unique_ptr<ControlSocket> socket_;
};

// One client connection with line-wise request/reply and a timeout.
class Client {
 public:
  explicit Client(const std::string& path) {
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::snprintf(a.sun_path, sizeof a.sun_path, "%s", path.c_str());
    connected_ = ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  }
  ~Client() {
    if (fd_ >= 0) ::close(fd_);
  }
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;
  bool connected() const { return connected_; }
  bool send(const std::string& line) {
    std::size_t off = 0;
    while (off < line.size()) {
      const ssize_t n = ::send(fd_, line.data() + off, line.size() - off, MSG_NOSIGNAL);
      if (n <= 0) return false;
      off += static_cast<std::size_t>(n);
    }
    return true;
  }
  // The next reply line, or null on timeout or close.
  Json receive(int timeout_ms = 5000) {
    while (buf_.find('\n') == std::string::npos) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, timeout_ms) <= 0) return Json();
      char tmp[65536];
      const ssize_t n = ::read(fd_, tmp, sizeof tmp);
      if (n <= 0) return Json();
      buf_.append(tmp, static_cast<std::size_t>(n));
    }
    const auto pos = buf_.find('\n');
    const std::string line = buf_.substr(0, pos);
    buf_.erase(0, pos + 1);
    return Json::parse(line);
  }
  // The reply is read even when sending failed: the socket may have answered and closed.
  Json request(const std::string& line, int timeout_ms = 5000) {
    (void)send(line + "\n");
    return receive(timeout_ms);
  }
  bool status_ok(int timeout_ms = 5000) {
    const Json r = request(R"({"cmd":"status"})", timeout_ms);
    return r.is_object() && r.value("ok", false) && r["status"].is_object();
  }

 private:
  int fd_ = -1;
  bool connected_ = false;
  std::string buf_;
};

TEST_F(ControlSocketTest, EveryHostileLineGetsAnErrorAndTheConnectionGoesOn) {
  Client c(socket_path_);
  ASSERT_TRUE(c.connected());
  ASSERT_TRUE(c.status_ok());
  std::string array = R"({"cmd":"status","x":[)";
  for (std::size_t i = 0; i <= kMaxJsonArrayElements; ++i) array += i ? ",1" : "1";
  array += "]}";
  Json long_serial = {{"cmd", "run"}, {"test", minimal_test()}};
  long_serial["test"]["unit"]["serial_number"] = std::string(100, 'S');
  Json big_sign = {{"cmd", "run"}, {"test", minimal_test()}};
  big_sign["test"]["steps"][0]["sign"] = 4294967295u;
  const std::string hostile[] = {
      "{\"cmd\":\xc3\xa9}",
      "{\"cmd\":\"get\",\"run_id\":\"\xff\"}",
      R"({"cmd":"status","x":1e309})",
      nested(100000),
      nested(10000),
      R"({"cmd":"status","x":")" + std::string(5000, 'x') + "\"}",
      array,
      long_serial.dump(),
      big_sign.dump(),
      std::string("{\"cmd\":\"status\"\0}", 17),
      "\x01\x02\x03\x80\x81",
      R"({"cmd":"run","test":{"name":1}})",
      R"({"cmd":"get","run_id":"../../etc"})",
  };
  for (const std::string& line : hostile) {
    const Json r = c.request(line);
    ASSERT_TRUE(r.is_object()) << "no reply to " << escape_bytes(line.substr(0, 60));
    EXPECT_FALSE(r["ok"].get<bool>()) << escape_bytes(line.substr(0, 60));
    const std::string e = r["error"].get<std::string>();
    EXPECT_FALSE(e.empty());
    EXPECT_TRUE(printable_ascii(e)) << e;
    EXPECT_TRUE(c.status_ok()) << "after " << escape_bytes(line.substr(0, 60));
  }
  const Json sign = c.request(big_sign.dump());
  EXPECT_THAT(sign["error"].get<std::string>(), HasSubstr("steps[0].sign"));
  Client fresh(socket_path_);
  EXPECT_TRUE(fresh.status_ok());
}

// A bench whose ADC calibration ran out in 2020: the run is refused before anything exists,
// naming the record, and the socket goes on serving.
TEST(ControlSocketCalibration, ExpiredCalibrationRefusesTheRunBeforeAnyRunDirectory) {
  ScratchDir dir;
  BenchConfig bench;
  bench.name = "none";
  bench.data_dir = (dir.path() / "data").string();
  bench.calibrations.push_back(
      {"angle sensor", "AS-1", "C-1", CalendarDate{2019, 1, 1}, CalendarDate{9999, 12, 31}});
  bench.calibrations.push_back({"adc", "ADC-9", "", std::nullopt, CalendarDate{2020, 6, 30}});
  bench.calibrations.push_back({"table", "T-2", "", std::nullopt, CalendarDate{2021, 1, 31}});
  RunController controller(bench, [](const Json&) {});
  const std::string path = (dir.path() / "s.sock").string();
  ControlSocket socket(path, "", controller);
  socket.start();
  Client c(path);
  ASSERT_TRUE(c.connected());
  const Json r = c.request(Json({{"cmd", "run"}, {"test", minimal_test()}}).dump());
  ASSERT_TRUE(r.is_object());
  EXPECT_FALSE(r["ok"].get<bool>());
  const std::string e = r["error"].get<std::string>();
  EXPECT_THAT(e, HasSubstr("calibration of adc s/n ADC-9 expired on 2020-06-30; "
                           "calibration of table s/n T-2 expired on 2021-01-31"));
  EXPECT_THAT(e, Not(HasSubstr("AS-1")));
  EXPECT_THAT(e, HasSubstr("override"));
  EXPECT_FALSE(controller.active());
  EXPECT_TRUE(!fs::exists(controller.runs_dir()) || fs::is_empty(controller.runs_dir()));
  EXPECT_TRUE(c.status_ok());
  socket.stop();
}

TEST_F(ControlSocketTest, OversizedLineClosesOnlyThatConnection) {
  Client c(socket_path_);
  const Json r = c.request(std::string(kMaxRequestBytes + 70000, 'x'));
  ASSERT_TRUE(r.is_object());
  EXPECT_THAT(r["error"].get<std::string>(), HasSubstr("longer than 1048576 bytes"));
  EXPECT_TRUE(c.receive(2000).is_null());  // closed
  Client fresh(socket_path_);
  EXPECT_TRUE(fresh.status_ok());
}

TEST_F(ControlSocketTest, ConnectionsBeyondTheCapAreRefusedWithAReply) {
  std::vector<std::unique_ptr<Client>> clients;
  for (std::size_t i = 0; i < kMaxConnections; ++i) {
    clients.push_back(std::make_unique<Client>(socket_path_));
    ASSERT_TRUE(clients.back()->status_ok()) << "client " << i;
  }
  Client extra(socket_path_);
  const Json r = extra.request(R"({"cmd":"status"})");
  ASSERT_TRUE(r.is_object());
  EXPECT_FALSE(r["ok"].get<bool>());
  EXPECT_THAT(r["error"].get<std::string>(), HasSubstr("too many connections (64)"));
  // The served clients are unaffected, and a freed slot is served again.
  EXPECT_TRUE(clients.front()->status_ok());
  clients.pop_back();
  bool served = false;
  for (int attempt = 0; attempt < 20 && !served; ++attempt) {
    Client again(socket_path_);
    served = again.status_ok();
    if (!served) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_TRUE(served);
}

// CPU time (user + system) of process pid, seconds.
double process_cpu_s(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto close_paren = text.rfind(')');
  if (close_paren == std::string::npos) return -1;
  std::istringstream fields(text.substr(close_paren + 2));
  std::string f;
  double utime = 0;
  double stime = 0;
  for (int i = 3; i <= 15 && fields >> f; ++i) {  // field 3 is the state
    if (i == 14) utime = std::stod(f);
    if (i == 15) stime = std::stod(f);
  }
  return (utime + stime) / static_cast<double>(::sysconf(_SC_CLK_TCK));
}

bool read_byte(int fd, char expected, int timeout_ms) {
  pollfd p{fd, POLLIN, 0};
  char c = 0;
  return ::poll(&p, 1, timeout_ms) == 1 && ::read(fd, &c, 1) == 1 && c == expected;
}

// The socket runs in a child with a low RLIMIT_NOFILE whose descriptors are then all used up:
// accept() fails with EMFILE. The child must not spin (the listener stays readable), clients
// must get a refusal reply, and once descriptors are free again status is served.
TEST(ControlSocketFds, OutOfDescriptorsRefusesClientsWithoutSpinning) {
  ScratchDir dir;
  const std::string path = (dir.path() / "s.sock").string();
  int to_child[2];
  int to_parent[2];
  ASSERT_EQ(::pipe(to_child), 0);
  ASSERT_EQ(::pipe(to_parent), 0);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    int code = 0;
    try {
      ::close(to_child[1]);
      ::close(to_parent[0]);
      int highest = 0;
      for (const auto& e : fs::directory_iterator("/proc/self/fd"))
        highest = std::max(highest, std::stoi(e.path().filename().string()));
      const rlim_t limit = static_cast<rlim_t>(highest) + 32;
      const rlimit lim{limit, limit};
      if (::setrlimit(RLIMIT_NOFILE, &lim) != 0) ::_exit(10);
      BenchConfig bench;
      bench.data_dir = (dir.path() / "data").string();
      RunController controller(bench, [](const Json&) {});
      ControlSocket socket(path, "", controller);
      socket.start();
      std::vector<int> filler;
      for (int fd; (fd = ::open("/dev/null", O_RDONLY | O_CLOEXEC)) >= 0;) filler.push_back(fd);
      if (errno != EMFILE) ::_exit(11);
      (void)!::write(to_parent[1], "r", 1);
      if (!read_byte(to_child[0], 'f', 30000)) ::_exit(12);
      for (const int fd : filler) ::close(fd);
      (void)!::write(to_parent[1], "f", 1);
      if (!read_byte(to_child[0], 'q', 30000)) ::_exit(13);
      socket.stop();
    } catch (...) {
      code = 14;
    }
    ::_exit(code);
  }
  ::close(to_child[0]);
  ::close(to_parent[1]);
  ASSERT_TRUE(read_byte(to_parent[0], 'r', 10000)) << "the child did not get ready";

  const double cpu0_s = process_cpu_s(pid);
  const auto t0 = Clock::now();
  std::vector<std::unique_ptr<Client>> clients;
  for (int i = 0; i < 3; ++i) {
    clients.push_back(std::make_unique<Client>(path));
    ASSERT_TRUE(clients.back()->connected());
    const Json r = clients.back()->request(R"({"cmd":"status"})", 3000);
    ASSERT_TRUE(r.is_object()) << "client " << i << " got no reply";
    EXPECT_FALSE(r["ok"].get<bool>());
    EXPECT_THAT(r["error"].get<std::string>(), HasSubstr("out of file descriptors"));
  }
  // One more that connects and never sends: it sits in the listen queue until refused.
  Client silent(path);
  std::this_thread::sleep_for(std::chrono::seconds(1));
  const double wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  const double cpu_s = process_cpu_s(pid) - cpu0_s;
  EXPECT_LT(cpu_s, 0.5 * wall_s) << "the control thread spins: " << cpu_s << " s CPU in " << wall_s
                                 << " s";
  EXPECT_FALSE(silent.receive(1000).value("ok", true));

  ASSERT_EQ(::write(to_child[1], "f", 1), 1);
  ASSERT_TRUE(read_byte(to_parent[0], 'f', 10000));
  Client after(path);
  EXPECT_TRUE(after.status_ok());
  ASSERT_EQ(::write(to_child[1], "q", 1), 1);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  EXPECT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  ::close(to_child[1]);
  ::close(to_parent[0]);
}

TEST(CliTestFile, NumberBeyondDoubleRangeIsAOneLineErrorNamingTheFile) {
  ScratchDir dir;
  Json test = minimal_test();
  std::string text = test.dump();
  text.replace(text.find("\"duration_s\":4"), 14, "\"duration_s\":1e309");
  const std::string file = dir.write("huge.json", text).string();
  try {
    (void)read_test_file(file);
    ADD_FAILURE() << "accepted 1e309";
  } catch (const std::runtime_error& e) {
    const std::string m = e.what();
    EXPECT_THAT(m, HasSubstr(file));
    EXPECT_THAT(m, HasSubstr("1e309"));
    EXPECT_EQ(m.find('\n'), std::string::npos);
    EXPECT_EQ(m.find("json.exception"), std::string::npos) << m;
  }
  const std::string deep = dir.write("deep.json", nested(100)).string();
  EXPECT_THROW((void)read_test_file(deep), std::runtime_error);
  const std::string fine = dir.write("fine.json", minimal_test().dump()).string();
  EXPECT_EQ(read_test_file(fine), minimal_test());
}

}  // namespace
}  // namespace sweepbench::daemon
