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
