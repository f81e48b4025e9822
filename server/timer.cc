#include "server/timer.h"

#include <vector>

namespace handlift::server {

Timer::Timer() : thread_([this] { Run(); }) {}

Timer::~Timer() { Shutdown(); }

Timer::Id Timer::Schedule(absl::Time when, absl::AnyInvocable<void() &&> fn) {
  {
    absl::MutexLock lock(&mu_);
    if (!stopping_) {
      const Id id = next_id_++;
      queue_.emplace(std::make_pair(when, id), std::move(fn));
      when_.emplace(id, when);
      return id;
    }
  }
  std::move(fn)();
  return 0;
}

bool Timer::Cancel(Id id) {
  absl::AnyInvocable<void() &&> cancelled;  // destroyed outside the lock
  {
    absl::MutexLock lock(&mu_);
    auto it = when_.find(id);
    if (it == when_.end()) return false;
    auto entry = queue_.find(std::make_pair(it->second, id));
    cancelled = std::move(entry->second);
    queue_.erase(entry);
    when_.erase(it);
  }
  return true;
}

void Timer::Run() {
  absl::MutexLock lock(&mu_);
  while (!stopping_) {
    const absl::Time next = queue_.empty() ? absl::InfiniteFuture() : queue_.begin()->first.first;
    if (next > absl::Now()) {
      // Until then, unless an earlier entry or Shutdown() comes first.
      auto woken = [this, next]() ABSL_SHARED_LOCKS_REQUIRED(mu_) {
        return stopping_ || (!queue_.empty() && queue_.begin()->first.first < next);
      };
      mu_.AwaitWithDeadline(absl::Condition(&woken), next);
      continue;
    }
    auto entry = queue_.begin();
    absl::AnyInvocable<void()&&> fn = std::move(entry->second);
    when_.erase(entry->first.second);
    queue_.erase(entry);
    mu_.Unlock();
    std::move(fn)();
    fn = nullptr;  // what it holds is released outside the lock too
    mu_.Lock();
  }
}

void Timer::Shutdown() {
  std::vector<absl::AnyInvocable<void() &&>> left;
  {
    absl::MutexLock lock(&mu_);
    if (stopping_) return;
    stopping_ = true;
  }
  if (thread_.joinable()) thread_.join();
  {
    absl::MutexLock lock(&mu_);
    for (auto& [key, fn] : queue_) left.push_back(std::move(fn));
    queue_.clear();
    when_.clear();
  }
  for (auto& fn : left) std::move(fn)();
}

size_t Timer::pending() const {
  absl::MutexLock lock(&mu_);
  return queue_.size();
}

}  // namespace handlift::server
