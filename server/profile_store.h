// Where users' hand profiles live between sessions. The service touches the
// store only when a session opens and after a calibration, never per frame.
//
// Implementations: in-memory (tests, --store memory) and SQLite (a file in
// WAL mode, the embedded default). A shared store (Redis) would be a third
// implementation of the same interface.
#ifndef HANDLIFT_SERVER_PROFILE_STORE_H_
#define HANDLIFT_SERVER_PROFILE_STORE_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/synchronization/mutex.h"
#include "handlift/core/hand_profile.h"

namespace handlift::server {

struct StoredProfile {
  HandProfile profile;
  int64_t updated_time_ns = 0;  // Unix epoch, when Put() stored it
};

// All methods are thread-safe. User ids are opaque byte strings (the service
// validates them before they get here).
class ProfileStore {
 public:
  virtual ~ProfileStore() = default;

  // NotFound if nothing is stored under `user_id`; Unavailable/Internal/
  // DataLoss for a store that cannot be read (the message says why).
  // DataLoss too, naming the user, for a stored profile that
  // HandProfile::Validate() refuses (stored before its plausibility bounds,
  // or written behind the server's back): callers get only usable profiles.
  virtual absl::StatusOr<StoredProfile> Get(absl::string_view user_id) = 0;
  // Replaces whatever is stored under `user_id`. Durable when it returns OK
  // (SQLite: committed to the WAL).
  virtual absl::Status Put(absl::string_view user_id, const HandProfile& profile) = 0;
  // True if something was stored (and is now gone).
  virtual absl::StatusOr<bool> Delete(absl::string_view user_id) = 0;
  // Makes everything Put so far durable in the store's main form (SQLite:
  // checkpoints the WAL into the database file). Called at shutdown.
  virtual absl::Status Flush() = 0;
  // "memory" or "sqlite:PATH", for logs.
  virtual std::string Describe() const = 0;
};

// Keeps DeleteProfile from being undone by a calibration that was running
// when it came (its session may be closed by then, and out of the
// registry): a calibration stores its user's profile only if that user was
// not deleted since its session opened, checked and stored in one step
// with the deletes. Thread-safe. Remembers a count per deleted user id.
class ProfileDeleteGuard {
 public:
  // How often `user_id` was deleted so far: a session takes it when it
  // opens.
  uint64_t Deletes(absl::string_view user_id) const;
  // store->Put(user_id, profile) unless `user_id` was deleted since
  // Deletes() returned `deletes_seen`; then FailedPrecondition, nothing
  // stored.
  absl::Status PutUnlessDeleted(ProfileStore* store, absl::string_view user_id,
                                uint64_t deletes_seen, const HandProfile& profile);
  // store->Delete(user_id), counted.
  absl::StatusOr<bool> Delete(ProfileStore* store, absl::string_view user_id);

 private:
  mutable absl::Mutex mu_;
  absl::flat_hash_map<std::string, uint64_t> deletes_ ABSL_GUARDED_BY(mu_);
};

std::unique_ptr<ProfileStore> NewMemoryProfileStore();

// Opens (creating if needed) a SQLite database at `path` in WAL mode.
// Errors name the path and SQLite's message.
absl::StatusOr<std::unique_ptr<ProfileStore>> OpenSqliteProfileStore(const std::string& path);

// From a --store spec: "memory" or "sqlite:PATH". InvalidArgument otherwise.
absl::StatusOr<std::unique_ptr<ProfileStore>> OpenProfileStore(absl::string_view spec);

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_PROFILE_STORE_H_
