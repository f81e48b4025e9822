#include "server/session_registry.h"

#include <algorithm>

#include "absl/hash/hash.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "server/log.h"

namespace handlift::server {

SessionRegistry::SessionRegistry(int max_sessions, absl::Duration idle_timeout, Metrics* metrics)
    : max_sessions_(max_sessions), idle_timeout_(idle_timeout), metrics_(metrics) {
  reaper_ = std::thread([this] { ReaperLoop(); });
}

SessionRegistry::~SessionRegistry() {
  stop_.Notify();
  if (reaper_.joinable()) reaper_.join();
}

namespace {

// The server's ids are 24 characters; a longer one names no session, and
// quoted back in full it would be the reply's whole grpc-message trailer
// (a 60 KB id made a 60 KB trailer, more than clients accept).
constexpr size_t kMaxSessionIdBytes = 128;

absl::Status CheckIdLength(absl::string_view id) {
  if (id.size() <= kMaxSessionIdBytes) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("session_id: must be at most ", kMaxSessionIdBytes, " bytes, got ", id.size()));
}

}  // namespace

SessionRegistry::Shard& SessionRegistry::ShardFor(absl::string_view id) const {
  return shards_[absl::Hash<absl::string_view>{}(id) % kShards];
}

absl::Status SessionRegistry::Reserve() {
  int n = count_.load();
  while (true) {
    if (n >= max_sessions_) {
      return absl::ResourceExhaustedError(
          absl::StrCat("the server holds its maximum of ", max_sessions_,
                       " sessions (--max-sessions); close one or retry later"));
    }
    if (count_.compare_exchange_weak(n, n + 1)) return absl::OkStatus();
  }
}

void SessionRegistry::Release() { count_.fetch_sub(1); }

void SessionRegistry::Insert(std::shared_ptr<Session> session) {
  Shard& shard = ShardFor(session->id());
  absl::MutexLock lock(&shard.mu);
  shard.sessions[session->id()] = std::move(session);
  metrics_->SessionOpened();
}

absl::StatusOr<std::shared_ptr<Session>> SessionRegistry::Find(absl::string_view id,
                                                               absl::string_view token) const {
  if (absl::Status s = CheckIdLength(id); !s.ok()) return s;
  Shard& shard = ShardFor(id);
  absl::MutexLock lock(&shard.mu);
  auto it = shard.sessions.find(std::string(id));
  if (it == shard.sessions.end()) {
    return absl::NotFoundError(absl::StrCat("session_id: no session '", id,
                                            "' (never opened, closed, or expired after idle)"));
  }
  if (!it->second->CheckToken(token)) {
    return absl::PermissionDeniedError(
        absl::StrCat("resume_token: wrong token for session '", id, "'"));
  }
  return it->second;
}

absl::StatusOr<std::shared_ptr<Session>> SessionRegistry::Remove(absl::string_view id,
                                                                 absl::string_view token,
                                                                 const grpc::Status& stream_status,
                                                                 absl::string_view reason) {
  if (absl::Status s = CheckIdLength(id); !s.ok()) return s;
  std::shared_ptr<Session> session;
  {
    Shard& shard = ShardFor(id);
    absl::MutexLock lock(&shard.mu);
    auto it = shard.sessions.find(std::string(id));
    if (it == shard.sessions.end()) {
      return absl::NotFoundError(absl::StrCat("session_id: no session '", id, "'"));
    }
    if (!it->second->CheckToken(token)) {
      return absl::PermissionDeniedError(
          absl::StrCat("resume_token: wrong token for session '", id, "'"));
    }
    session = std::move(it->second);
    shard.sessions.erase(it);
  }
  count_.fetch_sub(1);
  metrics_->SessionClosed(reason);
  session->Close(stream_status);
  return session;
}

std::vector<std::shared_ptr<Session>> SessionRegistry::All() const {
  std::vector<std::shared_ptr<Session>> all;
  for (Shard& shard : shards_) {
    absl::MutexLock lock(&shard.mu);
    for (auto& [id, s] : shard.sessions) all.push_back(s);
  }
  return all;
}

void SessionRegistry::CloseAll(const grpc::Status& stream_status, absl::string_view reason) {
  std::vector<std::shared_ptr<Session>> closed;
  for (Shard& shard : shards_) {
    absl::MutexLock lock(&shard.mu);
    for (auto& [id, s] : shard.sessions) closed.push_back(std::move(s));
    shard.sessions.clear();
  }
  for (auto& s : closed) {
    count_.fetch_sub(1);
    metrics_->SessionClosed(reason);
    s->Close(stream_status);
  }
}

int SessionRegistry::ExpireIdle(int64_t now_ns) {
  const int64_t limit_ns = absl::ToInt64Nanoseconds(idle_timeout_);
  std::vector<std::shared_ptr<Session>> expired;
  for (Shard& shard : shards_) {
    absl::MutexLock lock(&shard.mu);
    for (auto it = shard.sessions.begin(); it != shard.sessions.end();) {
      if (now_ns - it->second->last_activity_ns() > limit_ns) {
        expired.push_back(std::move(it->second));
        it = shard.sessions.erase(it);
      } else {
        ++it;
      }
    }
  }
  for (auto& s : expired) {
    count_.fetch_sub(1);
    metrics_->SessionClosed("expired");
    Log(LogLevel::kInfo, "session_expired", {{"session", s->id()}, {"user", s->user_id()}});
    s->Close(grpc::Status(grpc::StatusCode::ABORTED,
                          absl::StrCat("session expired after ",
                                       absl::FormatDuration(idle_timeout_), " without frames")));
  }
  return static_cast<int>(expired.size());
}

void SessionRegistry::ReaperLoop() {
  // Scan often enough that a session outlives its timeout by at most ~25%.
  const absl::Duration period =
      std::clamp(idle_timeout_ / 4, absl::Milliseconds(10), absl::Seconds(1));
  while (!stop_.WaitForNotificationWithTimeout(period)) {
    ExpireIdle(absl::GetCurrentTimeNanos());
  }
}

}  // namespace handlift::server
