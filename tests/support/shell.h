// Runs a shell command for the CLI tests and keeps what it printed (stdout and stderr merged).
#pragma once

#include <sys/wait.h>

#include <cstdio>
#include <string>

namespace sweepbench::testing {

struct CommandResult {
  int status = -1;     // the exit status, -1 when it did not exit normally
  std::string output;  // stdout + stderr
};

inline CommandResult Shell(const std::string& command) {
  CommandResult r;
  FILE* p = popen((command + " 2>&1").c_str(), "r");
  if (!p) return r;
  char buf[4096];
  std::size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) r.output.append(buf, n);
  const int rc = pclose(p);
  r.status = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  return r;
}

}  // namespace sweepbench::testing
