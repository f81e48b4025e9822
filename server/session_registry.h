// Owns the live sessions: a sharded map from session id to Session, a
// session limit, and idle expiry.
#ifndef HANDLIFT_SERVER_SESSION_REGISTRY_H_
#define HANDLIFT_SERVER_SESSION_REGISTRY_H_

#include <array>
#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/synchronization/notification.h"
#include "absl/time/time.h"
#include "server/metrics.h"
#include "server/session.h"

namespace handlift::server {

// Thread-safe. Sessions are shared_ptr: a session removed from the registry
// lives on until its last frame or calibration task lets go of it.
class SessionRegistry {
 public:
  // `idle_timeout`: a session without frames, attach or detach for this
  // long is closed (an attached stream is finished with ABORTED).
  SessionRegistry(int max_sessions, absl::Duration idle_timeout, Metrics* metrics);
  // Stops the reaper; closes nothing (Shutdown paths call CloseAll first).
  ~SessionRegistry();

  // Reserves a slot: ResourceExhausted beyond max_sessions. A successful
  // reservation must be followed by Insert() or Release().
  absl::Status Reserve();
  void Release();
  // Adds a session for a reserved slot.
  void Insert(std::shared_ptr<Session> session);

  // NotFound for an unknown (or expired) id, PermissionDenied for a wrong
  // token, InvalidArgument for an id over 128 bytes (no session has one;
  // quoted back, it would overflow the reply's trailer). Remove() too.
  absl::StatusOr<std::shared_ptr<Session>> Find(absl::string_view id,
                                                absl::string_view token) const;
  // Removes and closes. Returns the session (for its final info).
  absl::StatusOr<std::shared_ptr<Session>> Remove(absl::string_view id, absl::string_view token,
                                                  const grpc::Status& stream_status,
                                                  absl::string_view reason);

  // Every session (a snapshot).
  std::vector<std::shared_ptr<Session>> All() const;
  // Closes and removes every session.
  void CloseAll(const grpc::Status& stream_status, absl::string_view reason);
  // Closes sessions idle for longer than the timeout; returns how many.
  // The reaper thread calls this; tests may too.
  int ExpireIdle(int64_t now_ns);

  int size() const { return count_.load(); }
  absl::Duration idle_timeout() const { return idle_timeout_; }

 private:
  static constexpr int kShards = 16;
  struct Shard {
    mutable absl::Mutex mu;
    std::unordered_map<std::string, std::shared_ptr<Session>> sessions ABSL_GUARDED_BY(mu);
  };
  Shard& ShardFor(absl::string_view id) const;
  void ReaperLoop();

  const int max_sessions_;
  const absl::Duration idle_timeout_;
  Metrics* const metrics_;
  std::atomic<int> count_{0};  // reserved + inserted
  mutable std::array<Shard, kShards> shards_;
  absl::Notification stop_;
  std::thread reaper_;
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_SESSION_REGISTRY_H_
