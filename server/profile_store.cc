#include "server/profile_store.h"

#include <map>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"

namespace handlift::server {
namespace {

class MemoryProfileStore final : public ProfileStore {
 public:
  absl::StatusOr<StoredProfile> Get(absl::string_view user_id) override {
    absl::MutexLock lock(&mu_);
    auto it = profiles_.find(user_id);
    if (it == profiles_.end()) {
      return absl::NotFoundError(absl::StrCat("no profile stored for user '", user_id, "'"));
    }
    if (absl::Status v = it->second.profile.Validate(); !v.ok()) {
      return absl::DataLossError(absl::StrCat("the profile stored for user '", user_id,
                                              "' cannot be used: ", v.message()));
    }
    return it->second;
  }
  absl::Status Put(absl::string_view user_id, const HandProfile& profile) override {
    absl::MutexLock lock(&mu_);
    profiles_[std::string(user_id)] = StoredProfile{profile, absl::GetCurrentTimeNanos()};
    return absl::OkStatus();
  }
  absl::StatusOr<bool> Delete(absl::string_view user_id) override {
    absl::MutexLock lock(&mu_);
    auto it = profiles_.find(user_id);
    if (it == profiles_.end()) return false;
    profiles_.erase(it);
    return true;
  }
  absl::Status Flush() override { return absl::OkStatus(); }
  std::string Describe() const override { return "memory"; }

 private:
  absl::Mutex mu_;
  std::map<std::string, StoredProfile, std::less<>> profiles_ ABSL_GUARDED_BY(mu_);
};

}  // namespace

uint64_t ProfileDeleteGuard::Deletes(absl::string_view user_id) const {
  absl::MutexLock lock(&mu_);
  auto it = deletes_.find(user_id);
  return it == deletes_.end() ? 0 : it->second;
}

absl::Status ProfileDeleteGuard::PutUnlessDeleted(ProfileStore* store, absl::string_view user_id,
                                                  uint64_t deletes_seen,
                                                  const HandProfile& profile) {
  absl::MutexLock lock(&mu_);  // across the Put: a Delete waits for it
  auto it = deletes_.find(user_id);
  if (it != deletes_.end() && it->second != deletes_seen) {
    return absl::FailedPreconditionError(
        absl::StrCat("the profile of user '", user_id,
                     "' was deleted (DeleteProfile) after this session opened"));
  }
  return store->Put(user_id, profile);
}

absl::StatusOr<bool> ProfileDeleteGuard::Delete(ProfileStore* store, absl::string_view user_id) {
  absl::MutexLock lock(&mu_);
  ++deletes_[user_id];
  return store->Delete(user_id);
}

std::unique_ptr<ProfileStore> NewMemoryProfileStore() {
  return std::make_unique<MemoryProfileStore>();
}

absl::StatusOr<std::unique_ptr<ProfileStore>> OpenProfileStore(absl::string_view spec) {
  if (spec == "memory") return NewMemoryProfileStore();
  if (absl::StartsWith(spec, "sqlite:")) {
    std::string path(spec.substr(7));
    if (path.empty())
      return absl::InvalidArgumentError("--store: sqlite: needs a path (sqlite:PATH)");
    return OpenSqliteProfileStore(path);
  }
  return absl::InvalidArgumentError(
      absl::StrCat("--store: '", spec, "' is neither 'memory' nor 'sqlite:PATH'"));
}

}  // namespace handlift::server
