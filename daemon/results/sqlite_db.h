// A thin RAII layer over SQLite 3 (Debian's libsqlite3) for the bench's results index
// (daemon/results/history_index.h): one connection, prepared statements with bound values, and
// errors as std::runtime_error naming the database file and what was being done
// ("<file>: insert run: UNIQUE constraint failed: runs.run_uuid").
#pragma once

#include <cstdint>
#include <optional>
#include <string>

struct sqlite3;
struct sqlite3_stmt;

namespace sweepbench::daemon::results {

class SqliteDb;

// One prepared statement. Bind by 1-based index; step() returns true while a row is there.
class SqliteStatement {
 public:
  SqliteStatement(SqliteDb& db, const std::string& sql, std::string what);
  ~SqliteStatement();
  SqliteStatement(const SqliteStatement&) = delete;
  SqliteStatement& operator=(const SqliteStatement&) = delete;

  SqliteStatement& bind(int index, const std::string& text);
  SqliteStatement& bind(int index, std::int64_t value);
  SqliteStatement& bind(int index, double value);  // NaN and infinities are stored as NULL
  SqliteStatement& bind(int index, const std::optional<double>& value);
  SqliteStatement& bind_null(int index);
  bool step();  // true: a row is available; false: done
  void reset();
  bool is_null(int column) const;
  std::string text(int column) const;  // "" for NULL
  std::int64_t integer(int column) const;
  std::optional<double> real(int column) const;  // nullopt for NULL

 private:
  SqliteDb& db_;
  sqlite3_stmt* stmt_ = nullptr;
  std::string what_;
};

class SqliteDb {
 public:
  enum class Mode { read_only, read_write };
  // Opens (read_write: creates) `file`, WAL journal, synchronous=FULL (a committed transaction
  // survives a crash of the process and of the machine), a 5 s busy timeout so the daemon and a
  // CLI can use the file at the same time. Throws std::runtime_error naming the file.
  SqliteDb(const std::string& file, Mode mode);
  ~SqliteDb();
  SqliteDb(const SqliteDb&) = delete;
  SqliteDb& operator=(const SqliteDb&) = delete;

  void exec(const std::string& sql, const std::string& what);
  std::int64_t user_version();
  const std::string& file() const { return file_; }
  sqlite3* handle() { return db_; }
  [[noreturn]] void fail(const std::string& what) const;  // with sqlite3_errmsg
  std::int64_t changes() const;

 private:
  sqlite3* db_ = nullptr;
  std::string file_;
};

// BEGIN IMMEDIATE ... COMMIT, rolled back when destroyed uncommitted (an exception).
class SqliteTransaction {
 public:
  explicit SqliteTransaction(SqliteDb& db);
  ~SqliteTransaction();
  SqliteTransaction(const SqliteTransaction&) = delete;
  SqliteTransaction& operator=(const SqliteTransaction&) = delete;
  void commit();

 private:
  SqliteDb& db_;
  bool done_ = false;
};

}  // namespace sweepbench::daemon::results
