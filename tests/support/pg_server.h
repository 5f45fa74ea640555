// A real PostgreSQL server for a test (Debian's postgresql: /usr/lib/postgresql/15/bin, or
// $SWEEPBENCH_PG_BIN): initdb into a fresh temporary directory (superuser `sweepbench` with
// the password kPassword, scram-sha-256 over TCP), pg_ctl on a free loopback port, stopped and
// removed by the destructor. As root (CI) the server runs as the `postgres` user (initdb refuses
// root), through runuser. stop() and start() again keep the data and the port: an outage.
#pragma once

#include <optional>
#include <string>

namespace sweepbench::testing {

class PgTestServer {
 public:
  static constexpr const char* kPassword = "bench-secret";

  // Why no server can be started here ("" when one can): the binaries are absent.
  static std::string unavailable();

  PgTestServer();  // throws std::runtime_error with the command and its log
  ~PgTestServer();
  PgTestServer(const PgTestServer&) = delete;
  PgTestServer& operator=(const PgTestServer&) = delete;

  void start();
  void stop();  // fast shutdown: connections are cut
  int port() const { return port_; }
  // libpq conninfo for the server's `postgres` database.
  std::string conninfo(const std::string& password = kPassword) const;
  const std::string& dir() const { return dir_; }

 private:
  void run(const std::string& command, const std::string& what) const;
  std::string bin_, dir_;
  int port_ = 0;
  bool running_ = false;
  bool as_postgres_ = false;
};

}  // namespace sweepbench::testing
