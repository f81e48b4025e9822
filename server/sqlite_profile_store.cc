// SQLite profile store: one table, one row per user, the profile as the JSON
// form of handlift.v1.Profile (metres, radians; readable with the sqlite3
// shell). WAL mode so readers never wait for the rare writer; one connection
// behind a mutex because the store is touched only on session open and after
// a calibration.
#include <sqlite3.h>

#include <string>

#include <google/protobuf/util/json_util.h>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "server/convert.h"
#include "server/profile_store.h"

namespace handlift::server {
namespace {

constexpr int kSchemaVersion = 1;

class SqliteProfileStore final : public ProfileStore {
 public:
  SqliteProfileStore(std::string path, sqlite3* db) : path_(std::move(path)), db_(db) {}
  ~SqliteProfileStore() override {
    absl::MutexLock lock(&mu_);
    sqlite3_finalize(get_);
    sqlite3_finalize(put_);
    sqlite3_finalize(del_);
    sqlite3_close_v2(db_);
  }

  absl::Status Init() {
    absl::MutexLock lock(&mu_);
    // FULL: a calibrated profile is rare and precious; each Put is fsynced.
    const char* kSetup =
        "PRAGMA journal_mode=WAL;"
        "PRAGMA synchronous=FULL;"
        "CREATE TABLE IF NOT EXISTS profiles ("
        "  user_id TEXT PRIMARY KEY NOT NULL,"
        "  profile_json TEXT NOT NULL,"
        "  schema_version INTEGER NOT NULL,"
        "  updated_ns INTEGER NOT NULL);";
    if (auto s = Exec(kSetup); !s.ok()) return s;
    if (auto s = Prepare(
            "SELECT profile_json, schema_version, updated_ns FROM profiles WHERE user_id = ?1",
            &get_);
        !s.ok()) {
      return s;
    }
    if (auto s =
            Prepare("INSERT INTO profiles(user_id, profile_json, schema_version, updated_ns) "
                    "VALUES(?1, ?2, ?3, ?4) "
                    "ON CONFLICT(user_id) DO UPDATE SET profile_json = excluded.profile_json, "
                    "schema_version = excluded.schema_version, updated_ns = excluded.updated_ns",
                    &put_);
        !s.ok()) {
      return s;
    }
    return Prepare("DELETE FROM profiles WHERE user_id = ?1", &del_);
  }

  absl::StatusOr<StoredProfile> Get(absl::string_view user_id) override {
    std::string json;
    int64_t updated = 0;
    int schema = 0;
    {
      absl::MutexLock lock(&mu_);
      sqlite3_reset(get_);
      sqlite3_bind_text(get_, 1, user_id.data(), static_cast<int>(user_id.size()),
                        SQLITE_TRANSIENT);
      const int rc = sqlite3_step(get_);
      if (rc == SQLITE_DONE) {
        sqlite3_reset(get_);
        return absl::NotFoundError(absl::StrCat("no profile stored for user '", user_id, "'"));
      }
      if (rc != SQLITE_ROW) {
        auto s = Error("read", rc);
        sqlite3_reset(get_);
        return s;
      }
      const unsigned char* text = sqlite3_column_text(get_, 0);
      json.assign(text ? reinterpret_cast<const char*>(text) : "",
                  static_cast<size_t>(sqlite3_column_bytes(get_, 0)));
      schema = sqlite3_column_int(get_, 1);
      updated = sqlite3_column_int64(get_, 2);
      sqlite3_reset(get_);
    }
    const std::string where = absl::StrCat(path_, ": profile of user '", user_id, "'");
    if (schema != kSchemaVersion) {
      return absl::DataLossError(
          absl::StrCat(where, " has schema version ", schema, ", expected ", kSchemaVersion));
    }
    v1::Profile proto;
    if (auto s = google::protobuf::util::JsonStringToMessage(json, &proto); !s.ok()) {
      return absl::DataLossError(
          absl::StrCat(where, " is not valid JSON: ", s.message().as_string()));
    }
    auto profile = ProfileFromProto(proto, Handedness::kRight, "profile");
    if (!profile.ok()) {
      return absl::DataLossError(absl::StrCat(where, " is invalid: ", profile.status().message()));
    }
    return StoredProfile{*std::move(profile), updated};
  }

  absl::Status Put(absl::string_view user_id, const HandProfile& profile) override {
    v1::Profile proto;
    ProfileToProto(profile, &proto);
    std::string json;
    if (auto s = google::protobuf::util::MessageToJsonString(proto, &json); !s.ok()) {
      return absl::InternalError(absl::StrCat("profile to JSON: ", s.message().as_string()));
    }
    absl::MutexLock lock(&mu_);
    sqlite3_reset(put_);
    sqlite3_bind_text(put_, 1, user_id.data(), static_cast<int>(user_id.size()), SQLITE_TRANSIENT);
    sqlite3_bind_text(put_, 2, json.data(), static_cast<int>(json.size()), SQLITE_TRANSIENT);
    sqlite3_bind_int(put_, 3, kSchemaVersion);
    sqlite3_bind_int64(put_, 4, absl::GetCurrentTimeNanos());
    const int rc = sqlite3_step(put_);
    sqlite3_reset(put_);
    if (rc != SQLITE_DONE) return Error("write", rc);
    return absl::OkStatus();
  }

  absl::StatusOr<bool> Delete(absl::string_view user_id) override {
    absl::MutexLock lock(&mu_);
    sqlite3_reset(del_);
    sqlite3_bind_text(del_, 1, user_id.data(), static_cast<int>(user_id.size()), SQLITE_TRANSIENT);
    const int rc = sqlite3_step(del_);
    sqlite3_reset(del_);
    if (rc != SQLITE_DONE) return Error("delete", rc);
    return sqlite3_changes(db_) > 0;
  }

  absl::Status Flush() override {
    absl::MutexLock lock(&mu_);
    return Exec("PRAGMA wal_checkpoint(TRUNCATE);");
  }

  std::string Describe() const override { return absl::StrCat("sqlite:", path_); }

 private:
  absl::Status Error(absl::string_view what, int rc) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return absl::UnavailableError(absl::StrCat(
        path_, ": sqlite ", what, " failed: ", sqlite3_errstr(rc), " (", sqlite3_errmsg(db_), ")"));
  }
  absl::Status Exec(const char* sql) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    char* err = nullptr;
    const int rc = sqlite3_exec(db_, sql, nullptr, nullptr, &err);
    if (rc != SQLITE_OK) {
      absl::Status s =
          absl::UnavailableError(absl::StrCat(path_, ": sqlite: ", err ? err : sqlite3_errstr(rc)));
      sqlite3_free(err);
      return s;
    }
    return absl::OkStatus();
  }
  absl::Status Prepare(const char* sql, sqlite3_stmt** stmt) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    const int rc = sqlite3_prepare_v2(db_, sql, -1, stmt, nullptr);
    if (rc != SQLITE_OK) return Error("prepare", rc);
    return absl::OkStatus();
  }

  const std::string path_;
  absl::Mutex mu_;
  sqlite3* db_ ABSL_GUARDED_BY(mu_);
  sqlite3_stmt* get_ ABSL_GUARDED_BY(mu_) = nullptr;
  sqlite3_stmt* put_ ABSL_GUARDED_BY(mu_) = nullptr;
  sqlite3_stmt* del_ ABSL_GUARDED_BY(mu_) = nullptr;
};

}  // namespace

absl::StatusOr<std::unique_ptr<ProfileStore>> OpenSqliteProfileStore(const std::string& path) {
  sqlite3* db = nullptr;
  const int rc =
      sqlite3_open_v2(path.c_str(), &db,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX, nullptr);
  if (rc != SQLITE_OK) {
    std::string msg = db ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
    sqlite3_close_v2(db);
    return absl::UnavailableError(absl::StrCat(path, ": cannot open SQLite database: ", msg));
  }
  sqlite3_busy_timeout(db, 5000);
  auto store = std::make_unique<SqliteProfileStore>(path, db);
  if (auto s = store->Init(); !s.ok()) return s;
  return store;
}

}  // namespace handlift::server
