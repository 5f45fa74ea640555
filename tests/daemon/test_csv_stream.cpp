#include "daemon/record/csv_stream.h"
#include "drivers/stream_csv.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>

using sweepbench::daemon::InputError;
using sweepbench::daemon::read_stream_csv;
namespace fs = std::filesystem;

namespace {
std::string Write(const std::string& name, const std::string& text) {
  const fs::path p = fs::temp_directory_path() / ("sweepbench-csv-" + name);
  std::ofstream(p, std::ios::binary) << text;
  return p.string();
}

std::string Body(int n, double dt = 0.001) {
  std::string s;
  for (int i = 0; i < n; ++i) s += std::to_string(i * dt) + "," + std::to_string(i % 7) + "\n";
  return s;
}

// The error names the file and the line.
void ExpectError(const std::string& path, const std::string& fragment) {
  try {
    read_stream_csv(path);
    FAIL() << "no error for " << path;
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}
}  // namespace

TEST(CsvStream, ReadsTheDesignFormat) {
  const auto s = read_stream_csv(Write("ok.csv", "t_s,value\n" + Body(20)));
  ASSERT_EQ(s.t_s.size(), 20u);
  EXPECT_DOUBLE_EQ(s.t_s[3], 0.003);
  EXPECT_DOUBLE_EQ(s.value[3], 3.0);
}

TEST(CsvStream, AcceptsCrlfSpacesAndTrailingBlankLines) {
  std::string text = "t_s , value\r\n";
  for (int i = 0; i < 20; ++i) text += " " + std::to_string(i * 0.01) + " ,  1.5e-3\r\n";
  text += "\r\n\n";
  const auto s = read_stream_csv(Write("crlf.csv", text));
  EXPECT_EQ(s.t_s.size(), 20u);
  EXPECT_DOUBLE_EQ(s.value[0], 1.5e-3);
}

TEST(CsvStream, BadInputNamesFileAndLine) {
  ExpectError("/nonexistent/sweepbench.csv", "cannot open");
  ExpectError(Write("empty.csv", ""), ":1: empty file");
  ExpectError(Write("header.csv", "time,val\n" + Body(20)), ":1: header 'time,val' is not 't_s,value'");
  ExpectError(Write("nonnum.csv", "t_s,value\n" + Body(5) + "0.5,abc\n" + Body(20)),
              ":7: value 'abc' is not a number");
  ExpectError(Write("nontime.csv", "t_s,value\n" + Body(5) + "x1,2\n"), ":7: time 'x1' is not a number");
  ExpectError(Write("fields.csv", "t_s,value\n" + Body(5) + "1,2,3\n"), ":7: expected 2 fields");
  ExpectError(Write("onefield.csv", "t_s,value\n" + Body(5) + "1\n"), ":7: expected 2 fields");
  ExpectError(Write("nonmono.csv", "t_s,value\n0.1,1\n0.2,1\n0.15,1\n" + Body(20)),
              ":4: time 0.15 s does not increase");
  ExpectError(Write("dup.csv", "t_s,value\n0.1,1\n0.1,1\n"), ":3: time 0.1 s does not increase");
  ExpectError(Write("inf.csv", "t_s,value\n0.1,inf\n"), ":2: value 'inf' is not finite");
  ExpectError(Write("short.csv", "t_s,value\n" + Body(5)), "too short: 5 samples");
  ExpectError(Write("blank.csv", "t_s,value\n" + Body(5) + "\n" + "1,1\n"), ":7: blank line inside the data");
}

TEST(CsvStream, WriterRoundTripsEveryDoubleExactly) {
  const fs::path p = fs::temp_directory_path() / "sweepbench-csv-roundtrip.csv";
  std::vector<double> t, v;
  for (int i = 0; i < 100; ++i) {
    t.push_back(1e6 + i * 0.0025);  // large times keep their last bit
    v.push_back(std::sin(i) * 1e-5);
  }
  sweepbench::drivers::StreamCsvWriter out(p);
  for (int i = 0; i < 100; ++i) out.append(t[i], v[i]);
  out.close();
  const auto s = read_stream_csv(p.string());
  ASSERT_EQ(s.t_s.size(), t.size());
  for (int i = 0; i < 100; ++i) {
    EXPECT_EQ(s.t_s[i], t[i]) << i;
    EXPECT_EQ(s.value[i], v[i]) << i;
  }
  fs::remove(p);
}

// A file longer than the reader's 256 kB sample whose later lines are much shorter than its
// first (so the vectors' first size is too small and they grow): every sample is read, exactly.
TEST(CsvStream, LaterShorterLinesOfALongFileAreAllRead) {
  std::string text = "t_s,value\n";
  int n = 0;
  for (; text.size() < (std::size_t{1} << 18); ++n)
    text += std::to_string(n) + ".000000000000001,-0.0039217115586811945\n";
  const int long_lines = n;
  for (; text.size() < (std::size_t{3} << 20); ++n) text += std::to_string(n) + ",1\n";
  const auto s = read_stream_csv(Write("shorter.csv", text));
  ASSERT_EQ(s.t_s.size(), static_cast<std::size_t>(n));
  EXPECT_EQ(s.t_s[0], 1e-15);
  EXPECT_EQ(s.value[long_lines - 1], -0.0039217115586811945);
  EXPECT_EQ(s.t_s[n - 1], static_cast<double>(n - 1));
  EXPECT_EQ(s.value[n - 1], 1.0);
}
