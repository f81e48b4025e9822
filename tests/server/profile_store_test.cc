// Profile stores: the in-memory one and SQLite (WAL, persistence, bad rows).
#include "server/profile_store.h"

#include <sqlite3.h>
#include <unistd.h>

#include <filesystem>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "scoped_temp_dir.h"

namespace handlift::server {
namespace {

using ::testing::HasSubstr;

// In one directory for the test binary, removed at its exit.
std::string TempDbPath(const std::string& name) {
  static const ScopedTempDir dir("handlift_store_test");
  const std::string path = dir.File(name);
  std::filesystem::remove(path);
  std::filesystem::remove(path + "-wal");
  std::filesystem::remove(path + "-shm");
  return path;
}

void ExerciseStore(ProfileStore* store) {
  EXPECT_EQ(store->Get("u1").status().code(), absl::StatusCode::kNotFound);
  HandProfile p = HandProfile::DefaultAdult();
  p.kappa_index = 0.0912;
  ASSERT_TRUE(store->Put("u1", p).ok());
  auto got = store->Get("u1");
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->profile, p);
  EXPECT_GT(got->updated_time_ns, 0);
  p.kappa_index = 0.0801;
  ASSERT_TRUE(store->Put("u1", p).ok());  // replaces
  EXPECT_DOUBLE_EQ(store->Get("u1")->profile.kappa_index, 0.0801);
  EXPECT_EQ(store->Delete("u1").value_or(false), true);
  EXPECT_EQ(store->Delete("u1").value_or(true), false);
  EXPECT_EQ(store->Get("u1").status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(store->Flush().ok());
}

TEST(ProfileStoreTest, Memory) {
  auto store = NewMemoryProfileStore();
  ExerciseStore(store.get());
  EXPECT_EQ(store->Describe(), "memory");
}

TEST(ProfileStoreTest, SqliteBasicsPersistenceAndWal) {
  const std::string path = TempDbPath("basic.sqlite");
  {
    auto store = OpenSqliteProfileStore(path);
    ASSERT_TRUE(store.ok()) << store.status();
    ExerciseStore(store->get());
    HandProfile p = HandProfile::DefaultAdult(Handedness::kLeft);
    p.bone_length[1][0] = 0.051;
    ASSERT_TRUE((*store)->Put("keeper", p).ok());
  }
  {
    auto store = OpenSqliteProfileStore(path);
    ASSERT_TRUE(store.ok()) << store.status();
    auto got = (*store)->Get("keeper");
    ASSERT_TRUE(got.ok()) << got.status();
    EXPECT_DOUBLE_EQ(got->profile.bone_length[1][0], 0.051);
    EXPECT_EQ(got->profile.handedness, Handedness::kLeft);
  }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* stmt = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(db, "PRAGMA journal_mode", -1, &stmt, nullptr), SQLITE_OK);
  ASSERT_EQ(sqlite3_step(stmt), SQLITE_ROW);
  EXPECT_STREQ(reinterpret_cast<const char*>(sqlite3_column_text(stmt, 0)), "wal");
  sqlite3_finalize(stmt);
  // A corrupted row is reported as data loss naming the user, not a crash.
  ASSERT_EQ(
      sqlite3_exec(db, "UPDATE profiles SET profile_json = '{not json' WHERE user_id = 'keeper'",
                   nullptr, nullptr, nullptr),
      SQLITE_OK);
  sqlite3_close(db);
  auto store = OpenSqliteProfileStore(path);
  ASSERT_TRUE(store.ok());
  auto got = (*store)->Get("keeper");
  EXPECT_EQ(got.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(got.status().message(), HasSubstr("keeper"));
}

TEST(ProfileStoreTest, SpecsAndUnopenablePaths) {
  EXPECT_TRUE(OpenProfileStore("memory").ok());
  EXPECT_THAT(OpenProfileStore("redis://x").status().message(), HasSubstr("--store"));
  EXPECT_THAT(OpenProfileStore("sqlite:").status().message(), HasSubstr("needs a path"));
  auto bad = OpenProfileStore("sqlite:/nonexistent-dir/x/profiles.sqlite");
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(bad.status().message(), HasSubstr("/nonexistent-dir/x/profiles.sqlite"));
}

}  // namespace
}  // namespace handlift::server
