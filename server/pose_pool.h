// Reused Pose messages for the stream replies. A reply carries 21 Vec3
// joints, each its own heap object; a Pose put back here keeps them
// allocated (protobuf's repeated fields clear in place), so a lift's reply
// costs no allocation per joint. Under load the allocations and frees were
// 8 % of the server's CPU (perf, 256 closed-loop sessions).
#ifndef HANDLIFT_SERVER_POSE_POOL_H_
#define HANDLIFT_SERVER_POSE_POOL_H_

#include <memory>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "handlift/v1/handlift.pb.h"

namespace handlift::server {

class PosePool {
 public:
  // Holds at most `capacity` idle Poses; more are deleted when put back.
  explicit PosePool(size_t capacity) : capacity_(capacity) {}
  PosePool(const PosePool&) = delete;
  PosePool& operator=(const PosePool&) = delete;

  // A Pose, owned by the caller: a returned one (contents stale: overwrite
  // it, as LiftResultToProto does) or a new one. Thread-safe.
  std::unique_ptr<v1::Pose> Get();
  // Gives `pose` back for reuse (nullptr is ignored). Thread-safe.
  void Put(std::unique_ptr<v1::Pose> pose);

 private:
  const size_t capacity_;
  absl::Mutex mu_;
  std::vector<std::unique_ptr<v1::Pose>> idle_ ABSL_GUARDED_BY(mu_);
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_POSE_POOL_H_
