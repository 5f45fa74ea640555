#include "tests/support/pg_server.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <pwd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace sweepbench::testing {

namespace {

namespace fs = std::filesystem;

std::string bin_dir() {
  const char* env = std::getenv("SWEEPBENCH_PG_BIN");
  return env && *env ? env : "/usr/lib/postgresql/15/bin";
}

// A loopback port nobody listens on now (the kernel's pick).
int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof a;
  if (fd < 0 || ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) {
    if (fd >= 0) ::close(fd);
    throw std::runtime_error("pg test server: no free loopback port");
  }
  const int port = ntohs(a.sin_port);
  ::close(fd);
  return port;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

}  // namespace

std::string PgTestServer::unavailable() {
  for (const char* tool : {"initdb", "pg_ctl", "postgres"})
    if (!fs::exists(fs::path(bin_dir()) / tool))
      return "no PostgreSQL server binaries (" + (fs::path(bin_dir()) / tool).string() +
             " is missing; apt-get install postgresql, or set SWEEPBENCH_PG_BIN)";
  if (::geteuid() == 0 && !getpwnam("postgres"))
    return "running as root and there is no `postgres` user to run the server as";
  return "";
}

PgTestServer::PgTestServer() : bin_(bin_dir()) {
  as_postgres_ = ::geteuid() == 0;
  char templ[] = "/tmp/sweepbench-pg-XXXXXX";
  if (!::mkdtemp(templ)) throw std::runtime_error("pg test server: mkdtemp failed");
  dir_ = templ;
  std::ofstream(fs::path(dir_) / "pwfile") << kPassword << "\n";
  if (as_postgres_) {
    const passwd* pw = getpwnam("postgres");
    if (!pw || ::chown(dir_.c_str(), pw->pw_uid, pw->pw_gid) != 0 ||
        ::chown((dir_ + "/pwfile").c_str(), pw->pw_uid, pw->pw_gid) != 0)
      throw std::runtime_error("pg test server: cannot give " + dir_ + " to user postgres");
  }
  port_ = free_port();
  run("'" + bin_ + "/initdb' -D '" + dir_ + "/data' -U sweepbench --pwfile='" + dir_ +
          "/pwfile' --auth-host=scram-sha-256 --auth-local=trust --no-sync --no-instructions" +
          " > '" + dir_ + "/initdb.log' 2>&1",
      "initdb");
  start();
}

PgTestServer::~PgTestServer() {
  try {
    if (running_)
      run("'" + bin_ + "/pg_ctl' -D '" + dir_ + "/data' -m immediate -w stop >/dev/null 2>&1",
          "pg_ctl stop");
  } catch (...) {
  }
  std::error_code ec;
  fs::remove_all(dir_, ec);
}

void PgTestServer::run(const std::string& command, const std::string& what) const {
  const std::string cmd =
      as_postgres_ ? "runuser -u postgres -- sh -c \"" + command + "\"" : command;
  if (std::system(cmd.c_str()) != 0)
    throw std::runtime_error("pg test server: " + what + " failed: " + cmd + "\n" +
                             slurp(fs::path(dir_) / "initdb.log") +
                             slurp(fs::path(dir_) / "server.log"));
}

void PgTestServer::start() {
  if (running_) return;
  // fsync off: the tests' durability is the bench's SQLite, not this throw-away server's.
  run("'" + bin_ + "/pg_ctl' -D '" + dir_ + "/data' -l '" + dir_ + "/server.log' -w -t 30 -o '-p " +
          std::to_string(port_) + " -k " + dir_ +
          " -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=40' start >/dev/null",
      "pg_ctl start");
  running_ = true;
}

void PgTestServer::stop() {
  if (!running_) return;
  run("'" + bin_ + "/pg_ctl' -D '" + dir_ + "/data' -m fast -w stop >/dev/null", "pg_ctl stop");
  running_ = false;
}

std::string PgTestServer::conninfo(const std::string& password) const {
  return "host=127.0.0.1 port=" + std::to_string(port_) +
         " dbname=postgres user=sweepbench connect_timeout=3 password=" + password;
}

}  // namespace sweepbench::testing
