#include "libs/store/sqlite.h"

#include <sqlite3.h>

#include <limits>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "libs/core/status.h"

namespace cosafe::store {
namespace {

const char* PrimaryCodeName(int rc) {
  switch (rc & 0xff) {
    case SQLITE_ERROR: return "SQLITE_ERROR";
    case SQLITE_INTERNAL: return "SQLITE_INTERNAL";
    case SQLITE_PERM: return "SQLITE_PERM";
    case SQLITE_ABORT: return "SQLITE_ABORT";
    case SQLITE_BUSY: return "SQLITE_BUSY";
    case SQLITE_LOCKED: return "SQLITE_LOCKED";
    case SQLITE_NOMEM: return "SQLITE_NOMEM";
    case SQLITE_READONLY: return "SQLITE_READONLY";
    case SQLITE_INTERRUPT: return "SQLITE_INTERRUPT";
    case SQLITE_IOERR: return "SQLITE_IOERR";
    case SQLITE_CORRUPT: return "SQLITE_CORRUPT";
    case SQLITE_NOTFOUND: return "SQLITE_NOTFOUND";
    case SQLITE_FULL: return "SQLITE_FULL";
    case SQLITE_CANTOPEN: return "SQLITE_CANTOPEN";
    case SQLITE_PROTOCOL: return "SQLITE_PROTOCOL";
    case SQLITE_SCHEMA: return "SQLITE_SCHEMA";
    case SQLITE_TOOBIG: return "SQLITE_TOOBIG";
    case SQLITE_CONSTRAINT: return "SQLITE_CONSTRAINT";
    case SQLITE_MISMATCH: return "SQLITE_MISMATCH";
    case SQLITE_MISUSE: return "SQLITE_MISUSE";
    case SQLITE_AUTH: return "SQLITE_AUTH";
    case SQLITE_RANGE: return "SQLITE_RANGE";
    case SQLITE_NOTADB: return "SQLITE_NOTADB";
    default: return "SQLITE_?";
  }
}

// The first line of `sql`, shortened: statements are fixed text, but a whole
// CREATE TABLE in an error message helps nobody.
std::string ShortSql(absl::string_view sql) {
  sql = absl::StripLeadingAsciiWhitespace(sql);
  constexpr size_t kMax = 96;
  std::string out;
  out.reserve(kMax + 3);
  for (char c : sql) {
    if (out.size() >= kMax) {
      out += "...";
      break;
    }
    out.push_back(c == '\n' ? ' ' : c);
  }
  return out;
}

}  // namespace

absl::StatusCode SqliteCode(int rc) {
  switch (rc) {
    case SQLITE_CONSTRAINT_PRIMARYKEY:
    case SQLITE_CONSTRAINT_UNIQUE: return absl::StatusCode::kAlreadyExists;
    case SQLITE_CONSTRAINT_FOREIGNKEY: return absl::StatusCode::kNotFound;
    default: break;
  }
  switch (rc & 0xff) {
    case SQLITE_OK:
    case SQLITE_ROW:
    case SQLITE_DONE: return absl::StatusCode::kOk;
    case SQLITE_FULL:
    case SQLITE_NOMEM: return absl::StatusCode::kResourceExhausted;
    case SQLITE_READONLY:
    case SQLITE_CANTOPEN: return absl::StatusCode::kFailedPrecondition;
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
    case SQLITE_IOERR:
    case SQLITE_PROTOCOL: return absl::StatusCode::kUnavailable;
    case SQLITE_CONSTRAINT:
    case SQLITE_TOOBIG:
    case SQLITE_RANGE:
    case SQLITE_MISMATCH: return absl::StatusCode::kInvalidArgument;
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB: return absl::StatusCode::kDataLoss;
    case SQLITE_PERM:
    case SQLITE_AUTH: return absl::StatusCode::kPermissionDenied;
    case SQLITE_INTERRUPT:
    case SQLITE_ABORT: return absl::StatusCode::kCancelled;
    default: return absl::StatusCode::kInternal;
  }
}

absl::Status SqliteStatus(sqlite3* db, int rc, absl::string_view op) {
  const absl::StatusCode code = SqliteCode(rc);
  if (code == absl::StatusCode::kOk) return absl::OkStatus();
  const char* message = sqlite3_errstr(rc);
  if (db != nullptr && (sqlite3_errcode(db) & 0xff) == (rc & 0xff)) message = sqlite3_errmsg(db);
  return absl::Status(code, absl::StrCat(op, ": ", message, " (", PrimaryCodeName(rc),
                                         ", extended code ", rc, ")"));
}

// ----------------------------------------------------------------------------
// Database

Database::~Database() {
  if (db_ != nullptr) sqlite3_close_v2(db_);
}

Database& Database::operator=(Database&& other) noexcept {
  if (this != &other) {
    if (db_ != nullptr) sqlite3_close_v2(db_);
    db_ = std::exchange(other.db_, nullptr);
  }
  return *this;
}

absl::StatusOr<Database> Database::Open(const std::string& path, const DatabaseOptions& options) {
  int flags = SQLITE_OPEN_NOMUTEX;
  if (options.read_only) {
    flags |= SQLITE_OPEN_READONLY;
  } else {
    flags |= SQLITE_OPEN_READWRITE;
    if (options.create) flags |= SQLITE_OPEN_CREATE;
  }
  sqlite3* raw = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &raw, flags, nullptr);
  Database db(raw);  // owns the handle even when the open failed
  if (rc != SQLITE_OK) {
    return SqliteStatus(raw, rc, absl::StrCat("opening database '", path, "'"));
  }
  sqlite3_extended_result_codes(raw, 1);
  const int busy_rc = sqlite3_busy_timeout(raw, options.busy_timeout_ms);
  if (busy_rc != SQLITE_OK) return SqliteStatus(raw, busy_rc, "setting busy_timeout");

  const bool in_memory = path.empty() || path == ":memory:";
  // Read the header now so a file that is not a database fails here, with
  // the file named, rather than on the first query.
  if (auto s = db.Exec("SELECT count(*) FROM sqlite_schema", "reading the schema"); !s.ok()) {
    return absl::Status(s.code(), absl::StrCat("opening database '", path, "': ", s.message()));
  }
  if (!db.read_only() && !in_memory) {
    // Switching a fresh file to WAL takes an exclusive lock that the busy
    // handler does not wait for: two processes opening the same new
    // database (tools/run-chapter3 --jobs 2) got SQLITE_BUSY here. Retry
    // for up to the busy timeout.
    absl::Status wal = db.Exec("PRAGMA journal_mode=WAL", "setting journal_mode=WAL");
    for (int waited_ms = 0; !wal.ok() && absl::StrContains(wal.message(), "SQLITE_BUSY") &&
                            waited_ms < options.busy_timeout_ms;
         waited_ms += 10) {
      absl::SleepFor(absl::Milliseconds(10));
      wal = db.Exec("PRAGMA journal_mode=WAL", "setting journal_mode=WAL");
    }
    COSAFE_RETURN_IF_ERROR(wal);
    auto mode = db.JournalMode();
    if (!mode.ok()) return mode.status();
    if (*mode != "wal") {
      return absl::FailedPreconditionError(absl::StrCat(
          "opening database '", path, "': journal_mode is '", *mode, "', WAL was requested"));
    }
  }
  COSAFE_RETURN_IF_ERROR(db.Exec("PRAGMA synchronous=NORMAL", "setting synchronous=NORMAL"));
  COSAFE_RETURN_IF_ERROR(db.Exec("PRAGMA foreign_keys=ON", "setting foreign_keys=ON"));
  return db;
}

absl::Status Database::Exec(const char* sql, absl::string_view op) {
  char* err = nullptr;
  const int rc = sqlite3_exec(db_, sql, nullptr, nullptr, &err);
  if (rc == SQLITE_OK) return absl::OkStatus();
  std::string message = err != nullptr ? err : sqlite3_errstr(rc);
  sqlite3_free(err);
  return absl::Status(SqliteCode(rc), absl::StrCat(op, ": ", message, " (", PrimaryCodeName(rc),
                                                   ", extended code ", rc, ")"));
}

bool Database::read_only() const { return sqlite3_db_readonly(db_, "main") == 1; }
int64_t Database::changes() const { return sqlite3_changes64(db_); }
int64_t Database::last_insert_rowid() const { return sqlite3_last_insert_rowid(db_); }
bool Database::autocommit() const { return sqlite3_get_autocommit(db_) != 0; }

absl::StatusOr<int64_t> Database::PragmaInt(const char* pragma) {
  COSAFE_ASSIGN_OR_RETURN(Statement stmt,
                          Statement::Prepare(*this, absl::StrCat("PRAGMA ", pragma), false));
  COSAFE_ASSIGN_OR_RETURN(bool row, stmt.Step());
  if (!row) return absl::InternalError(absl::StrCat("PRAGMA ", pragma, " returned no row"));
  return stmt.ColumnInt64(0);
}

absl::StatusOr<std::string> Database::JournalMode() {
  COSAFE_ASSIGN_OR_RETURN(Statement stmt, Statement::Prepare(*this, "PRAGMA journal_mode", false));
  COSAFE_ASSIGN_OR_RETURN(bool row, stmt.Step());
  if (!row) return absl::InternalError("PRAGMA journal_mode returned no row");
  return absl::AsciiStrToLower(stmt.ColumnText(0));
}

// ----------------------------------------------------------------------------
// Statement

Statement::~Statement() {
  if (stmt_ != nullptr) sqlite3_finalize(stmt_);
}

Statement& Statement::operator=(Statement&& other) noexcept {
  if (this != &other) {
    if (stmt_ != nullptr) sqlite3_finalize(stmt_);
    stmt_ = std::exchange(other.stmt_, nullptr);
    db_ = std::exchange(other.db_, nullptr);
  }
  return *this;
}

absl::StatusOr<Statement> Statement::Prepare(Database& db, absl::string_view sql, bool persistent) {
  if (db.get() == nullptr) return absl::FailedPreconditionError("preparing on a closed database");
  if (sql.size() > static_cast<size_t>(std::numeric_limits<int>::max())) {
    return absl::InvalidArgumentError("SQL text too long");
  }
  sqlite3_stmt* raw = nullptr;
  const char* tail = nullptr;
  const int rc = sqlite3_prepare_v3(db.get(), sql.data(), static_cast<int>(sql.size()),
                                    persistent ? SQLITE_PREPARE_PERSISTENT : 0U, &raw, &tail);
  Statement stmt(raw, db.get());
  if (rc != SQLITE_OK) {
    return SqliteStatus(db.get(), rc, absl::StrCat("preparing '", ShortSql(sql), "'"));
  }
  if (raw == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat("preparing '", ShortSql(sql), "': no statement"));
  }
  const absl::string_view rest(tail, static_cast<size_t>(sql.data() + sql.size() - tail));
  if (!absl::StripAsciiWhitespace(rest).empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("preparing '", ShortSql(sql), "': more than one statement"));
  }
  return stmt;
}

absl::Status Statement::BindResult(int rc, int index) {
  if (rc == SQLITE_OK) return absl::OkStatus();
  return SqliteStatus(db_, rc,
                      absl::StrCat("binding parameter ", index, " of '", ShortSql(sql()), "'"));
}

absl::Status Statement::BindInt64(int index, int64_t value) {
  return BindResult(sqlite3_bind_int64(stmt_, index, value), index);
}
absl::Status Statement::BindDouble(int index, double value) {
  return BindResult(sqlite3_bind_double(stmt_, index, value), index);
}
absl::Status Statement::BindNull(int index) {
  return BindResult(sqlite3_bind_null(stmt_, index), index);
}
// An empty string_view may have a null data(): SQLite would bind NULL, so
// bind the empty text "" instead.
absl::Status Statement::BindText(int index, absl::string_view text) {
  return BindResult(
      sqlite3_bind_text64(stmt_, index, text.data() != nullptr ? text.data() : "", text.size(),
                          SQLITE_TRANSIENT, SQLITE_UTF8),
      index);
}
absl::Status Statement::BindTextNoCopy(int index, absl::string_view text) {
  return BindResult(
      sqlite3_bind_text64(stmt_, index, text.data() != nullptr ? text.data() : "", text.size(),
                          SQLITE_STATIC, SQLITE_UTF8),
      index);
}
absl::Status Statement::BindBlob(int index, std::span<const uint8_t> bytes) {
  // A zero-length blob must still be a blob (not NULL): zeroblob(0).
  if (bytes.empty()) return BindResult(sqlite3_bind_zeroblob(stmt_, index, 0), index);
  return BindResult(sqlite3_bind_blob64(stmt_, index, bytes.data(), bytes.size(), SQLITE_TRANSIENT),
                    index);
}
absl::Status Statement::BindBlob(int index, absl::string_view bytes) {
  if (bytes.empty()) return BindResult(sqlite3_bind_zeroblob(stmt_, index, 0), index);
  return BindResult(sqlite3_bind_blob64(stmt_, index, bytes.data(), bytes.size(), SQLITE_TRANSIENT),
                    index);
}
absl::Status Statement::BindBlobNoCopy(int index, absl::string_view bytes) {
  if (bytes.empty()) return BindResult(sqlite3_bind_zeroblob(stmt_, index, 0), index);
  return BindResult(sqlite3_bind_blob64(stmt_, index, bytes.data(), bytes.size(), SQLITE_STATIC),
                    index);
}

absl::StatusOr<bool> Statement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  return SqliteStatus(db_, rc, absl::StrCat("executing '", ShortSql(sql()), "'"));
}

absl::Status Statement::Run() {
  COSAFE_ASSIGN_OR_RETURN(bool row, Step());
  if (row) {
    return absl::InternalError(absl::StrCat("'", ShortSql(sql()), "' returned a row unexpectedly"));
  }
  return absl::OkStatus();
}

void Statement::Reset() {
  if (stmt_ == nullptr) return;
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

void Statement::ResetKeepBindings() {
  if (stmt_ != nullptr) sqlite3_reset(stmt_);
}

int64_t Statement::ColumnInt64(int col) const { return sqlite3_column_int64(stmt_, col); }
double Statement::ColumnDouble(int col) const { return sqlite3_column_double(stmt_, col); }
bool Statement::ColumnIsNull(int col) const {
  return sqlite3_column_type(stmt_, col) == SQLITE_NULL;
}
absl::string_view Statement::ColumnText(int col) const {
  const unsigned char* text = sqlite3_column_text(stmt_, col);
  const int n = sqlite3_column_bytes(stmt_, col);
  if (text == nullptr || n <= 0) return {};
  return absl::string_view(reinterpret_cast<const char*>(text), static_cast<size_t>(n));
}
absl::string_view Statement::ColumnBlob(int col) const {
  const void* blob = sqlite3_column_blob(stmt_, col);
  const int n = sqlite3_column_bytes(stmt_, col);
  if (blob == nullptr || n <= 0) return {};
  return absl::string_view(static_cast<const char*>(blob), static_cast<size_t>(n));
}
absl::string_view Statement::sql() const {
  const char* text = stmt_ != nullptr ? sqlite3_sql(stmt_) : nullptr;
  return text != nullptr ? absl::string_view(text) : absl::string_view();
}

// ----------------------------------------------------------------------------
// Transaction

Transaction::~Transaction() { Rollback(); }

Transaction& Transaction::operator=(Transaction&& other) noexcept {
  if (this != &other) {
    Rollback();
    db_ = std::exchange(other.db_, nullptr);
  }
  return *this;
}

absl::StatusOr<Transaction> Transaction::Begin(Database& db, Mode mode) {
  if (!db.autocommit()) {
    return absl::FailedPreconditionError("beginning a transaction: one is already open");
  }
  COSAFE_RETURN_IF_ERROR(
      db.Exec(mode == Mode::kImmediate ? "BEGIN IMMEDIATE" : "BEGIN", "beginning a transaction"));
  return Transaction(&db);
}

absl::Status Transaction::Commit() {
  if (db_ == nullptr) return absl::FailedPreconditionError("committing: no transaction is open");
  absl::Status status = db_->Exec("COMMIT", "committing");
  // After a failed COMMIT SQLite may have rolled back by itself (FULL,
  // IOERR, ...); otherwise the transaction is still open and Rollback()
  // (here or in the destructor) ends it.
  if (status.ok() || db_->autocommit()) db_ = nullptr;
  return status;
}

void Transaction::Rollback() {
  if (db_ == nullptr) return;
  if (!db_->autocommit()) (void)db_->Exec("ROLLBACK", "rolling back");
  db_ = nullptr;
}

}  // namespace cosafe::store
