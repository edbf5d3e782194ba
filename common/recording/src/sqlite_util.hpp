// Private helpers around the SQLite C API.
#pragma once

#include <sqlite3.h>

#include <string>

#include "hasel/recording/schema.hpp"

namespace hasel::recording::detail {

inline std::string quote_ident(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

[[noreturn]] inline void fail(sqlite3* db, const std::string& path, const std::string& what) {
  throw RecordingError(path + ": " + what + ": " + (db ? sqlite3_errmsg(db) : "out of memory"));
}

inline void check(int rc, sqlite3* db, const std::string& path, const std::string& what) {
  if (rc != SQLITE_OK && rc != SQLITE_DONE && rc != SQLITE_ROW) fail(db, path, what);
}

struct Stmt {
  sqlite3_stmt* s = nullptr;
  Stmt(sqlite3* db, const std::string& sql, const std::string& path) {
    check(sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr), db, path, "prepare '" + sql + "'");
  }
  ~Stmt() { sqlite3_finalize(s); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  bool step(sqlite3* db, const std::string& path) {
    const int rc = sqlite3_step(s);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    fail(db, path, "step");
  }
  std::string text(int i) const {
    const unsigned char* t = sqlite3_column_text(s, i);
    return t ? reinterpret_cast<const char*>(t) : "";
  }
  int64_t i64(int i) const { return sqlite3_column_int64(s, i); }
  double real(int i) const { return sqlite3_column_double(s, i); }
  bool null(int i) const { return sqlite3_column_type(s, i) == SQLITE_NULL; }
};

}  // namespace hasel::recording::detail
