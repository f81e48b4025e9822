#include "server/pose_pool.h"

#include <utility>

namespace handlift::server {

std::unique_ptr<v1::Pose> PosePool::Get() {
  {
    absl::MutexLock lock(&mu_);
    if (!idle_.empty()) {
      std::unique_ptr<v1::Pose> pose = std::move(idle_.back());
      idle_.pop_back();
      return pose;
    }
  }
  return std::make_unique<v1::Pose>();
}

void PosePool::Put(std::unique_ptr<v1::Pose> pose) {
  if (pose == nullptr) return;
  absl::MutexLock lock(&mu_);
  if (idle_.size() < capacity_) idle_.push_back(std::move(pose));
}

}  // namespace handlift::server
