// Thin RAII wrappers over the SQLite C API, with every call returning
// absl::Status / absl::StatusOr (no exceptions, no aborts on bad input).
//
//   Database     owns a sqlite3* connection. Open() applies the connection
//                settings every cosafe database uses: WAL journal mode,
//                synchronous=NORMAL, foreign_keys=ON and a busy timeout.
//   Statement    owns one prepared sqlite3_stmt*. SQL text is fixed at
//                prepare time; user data only ever enters through Bind*().
//   Transaction  BEGIN ... COMMIT guard: rolls back in its destructor unless
//                Commit() succeeded.
//
// Error mapping (SqliteStatus): the message names the operation and carries
// SQLite's own message and extended code name; the code is chosen so callers
// can react without parsing text:
//   SQLITE_FULL, SQLITE_NOMEM           -> ResourceExhausted (disk/memory full)
//   SQLITE_READONLY                     -> FailedPrecondition (read-only file
//                                          or connection)
//   SQLITE_BUSY, SQLITE_LOCKED,
//   SQLITE_IOERR                        -> Unavailable (retry later)
//   SQLITE_CONSTRAINT_PRIMARYKEY/UNIQUE -> AlreadyExists
//   SQLITE_CONSTRAINT_FOREIGNKEY        -> NotFound (a referenced row is absent)
//   other SQLITE_CONSTRAINT, SQLITE_TOOBIG, SQLITE_RANGE -> InvalidArgument
//   SQLITE_CORRUPT, SQLITE_NOTADB       -> DataLoss
//   SQLITE_CANTOPEN, SQLITE_PERM        -> FailedPrecondition / PermissionDenied
//   SQLITE_INTERRUPT                    -> Cancelled
//   anything else                       -> Internal
//
// Thread safety: a Database (and its Statements) must be used by one thread
// at a time; the connection is opened with SQLITE_OPEN_NOMUTEX. Never carry a
// connection across fork(): open a new one in the child.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

struct sqlite3;
struct sqlite3_stmt;

namespace cosafe::store {

// Builds the status for SQLite result code `rc` from operation `op` on `db`
// (db may be null). Returns OK for SQLITE_OK/ROW/DONE.
absl::Status SqliteStatus(sqlite3* db, int rc, absl::string_view op);
// The absl code for SQLite (extended) result code `rc`.
absl::StatusCode SqliteCode(int rc);

struct DatabaseOptions {
  // Open without write access (SQLITE_OPEN_READONLY). Pragmas that would
  // write (journal_mode) are skipped; every write fails FailedPrecondition.
  bool read_only = false;
  // Create the file if it does not exist (ignored when read_only).
  bool create = true;
  // How long a statement waits for another connection's lock before it
  // fails with Unavailable (SQLITE_BUSY).
  int busy_timeout_ms = 5000;
};

class Database {
 public:
  Database() = default;
  ~Database();
  Database(Database&& other) noexcept : db_(std::exchange(other.db_, nullptr)) {}
  Database& operator=(Database&& other) noexcept;
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  // Opens (or creates) the database file at `path`; ":memory:" gives a
  // private in-memory database (journal_mode stays "memory").
  static absl::StatusOr<Database> Open(const std::string& path,
                                       const DatabaseOptions& options = {});

  // Runs one or more statements of fixed SQL (schema DDL, pragmas). Never
  // pass text that contains user data: use Statement + Bind for that.
  absl::Status Exec(const char* sql, absl::string_view op);

  // The connection is read-only (opened so, or the file is write-protected).
  bool read_only() const;
  // Rows changed by the most recent INSERT/UPDATE/DELETE.
  int64_t changes() const;
  // Rowid of the most recent successful INSERT.
  int64_t last_insert_rowid() const;
  // In autocommit mode (no transaction open).
  bool autocommit() const;
  // PRAGMA user_version / application_id (integer pragmas, no user data).
  absl::StatusOr<int64_t> PragmaInt(const char* pragma);
  // PRAGMA journal_mode's current value ("wal", "memory", "delete", ...).
  absl::StatusOr<std::string> JournalMode();

  sqlite3* get() const { return db_; }

 private:
  explicit Database(sqlite3* db) : db_(db) {}
  sqlite3* db_ = nullptr;
};

class Statement {
 public:
  Statement() = default;
  ~Statement();
  Statement(Statement&& other) noexcept
      : stmt_(std::exchange(other.stmt_, nullptr)), db_(std::exchange(other.db_, nullptr)) {}
  Statement& operator=(Statement&& other) noexcept;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  // Prepares exactly one statement (trailing SQL is an error). `persistent`
  // hints that the statement is cached and reused many times.
  static absl::StatusOr<Statement> Prepare(Database& db, absl::string_view sql,
                                           bool persistent = true);

  // Parameters are 1-based, as in SQLite.
  absl::Status BindInt64(int index, int64_t value);
  absl::Status BindDouble(int index, double value);
  absl::Status BindNull(int index);
  // Copies the bytes (SQLITE_TRANSIENT).
  absl::Status BindText(int index, absl::string_view text);
  absl::Status BindBlob(int index, std::span<const uint8_t> bytes);
  absl::Status BindBlob(int index, absl::string_view bytes);
  // Does not copy (SQLITE_STATIC): `text` must stay alive and unchanged until
  // the statement is stepped to completion, reset or rebound. For hot loops.
  absl::Status BindTextNoCopy(int index, absl::string_view text);
  absl::Status BindBlobNoCopy(int index, absl::string_view bytes);

  // Advances: true when a row is available, false when done.
  absl::StatusOr<bool> Step();
  // Steps a statement that returns no rows (INSERT/UPDATE/DELETE); a row
  // is an Internal error.
  absl::Status Run();
  // Resets for re-execution and clears the bindings. Always safe to call.
  void Reset();
  // Resets for re-execution keeping the bound values (hot loops rebinding
  // only what changes). Text bound NoCopy must still be alive.
  void ResetKeepBindings();

  int64_t ColumnInt64(int col) const;
  double ColumnDouble(int col) const;
  bool ColumnIsNull(int col) const;
  // Views into SQLite's buffer: valid until the next Step/Reset.
  absl::string_view ColumnText(int col) const;
  absl::string_view ColumnBlob(int col) const;

  sqlite3_stmt* get() const { return stmt_; }
  // The SQL text, for error messages.
  absl::string_view sql() const;

 private:
  Statement(sqlite3_stmt* stmt, sqlite3* db) : stmt_(stmt), db_(db) {}
  absl::Status BindResult(int rc, int index);
  sqlite3_stmt* stmt_ = nullptr;
  sqlite3* db_ = nullptr;
};

// Resets a (cached) statement when it leaves scope, so an early return can
// never leave it mid-step holding a read snapshot open.
class ScopedReset {
 public:
  explicit ScopedReset(Statement& stmt) : stmt_(stmt) {}
  ~ScopedReset() { stmt_.Reset(); }
  ScopedReset(const ScopedReset&) = delete;
  ScopedReset& operator=(const ScopedReset&) = delete;

 private:
  Statement& stmt_;
};

class Transaction {
 public:
  enum class Mode {
    kDeferred,   // BEGIN: a read transaction until the first write.
    kImmediate,  // BEGIN IMMEDIATE: takes the write lock now (waits busy_timeout).
  };

  Transaction() = default;
  ~Transaction();
  Transaction(Transaction&& other) noexcept : db_(std::exchange(other.db_, nullptr)) {}
  Transaction& operator=(Transaction&& other) noexcept;
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;

  static absl::StatusOr<Transaction> Begin(Database& db, Mode mode = Mode::kImmediate);

  // Commits; afterwards the guard is inactive. On failure SQLite has either
  // rolled back already or the guard rolls back on destruction.
  absl::Status Commit();
  // Rolls back now (idempotent).
  void Rollback();
  bool active() const { return db_ != nullptr; }

 private:
  explicit Transaction(Database* db) : db_(db) {}
  Database* db_ = nullptr;
};

}  // namespace cosafe::store
