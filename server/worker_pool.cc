#include "server/worker_pool.h"

#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "server/log.h"

namespace handlift::server {

WorkerPool::WorkerPool(std::string name, int threads, WorkerPriority priority,
                       std::function<void()> on_promotion)
    : name_(std::move(name)), priority_(priority), on_promotion_(std::move(on_promotion)) {
  if (threads < 1) threads = 1;
  {
    absl::MutexLock lock(&mu_);
    workers_.resize(static_cast<size_t>(threads));
  }
  threads_.reserve(threads);
  for (int i = 0; i < threads; ++i) threads_.emplace_back([this, i] { Run(i); });
  if (priority_.idle_policy && priority_.idle_promote_after < absl::InfiniteDuration()) {
    watchdog_ = std::thread([this] { Watch(); });
  }
}

WorkerPool::~WorkerPool() { Shutdown(); }

bool WorkerPool::Post(absl::AnyInvocable<void() &&> task) {
  absl::MutexLock lock(&mu_);
  if (stopping_) return false;
  queue_.push_back(std::move(task));
  return true;
}

bool WorkerPool::TryPost(absl::AnyInvocable<void() &&> task) {
  if (!mu_.TryLock()) return false;
  const bool accepted = !stopping_;
  if (accepted) queue_.push_back(std::move(task));
  mu_.Unlock();
  return accepted;
}

void WorkerPool::Shutdown() {
  {
    absl::MutexLock lock(&mu_);
    if (stopping_ && threads_.empty()) return;
    stopping_ = true;
  }
  for (std::thread& t : threads_) {
    if (t.joinable()) t.join();
  }
  threads_.clear();
  {
    absl::MutexLock lock(&mu_);
    watch_stop_ = true;
  }
  if (watchdog_.joinable()) watchdog_.join();
}

int64_t WorkerPool::promotions() const {
  absl::MutexLock lock(&mu_);
  return promotions_;
}

void WorkerPool::Watch() {
  pthread_setname_np(pthread_self(), absl::StrCat(name_.substr(0, 9), "-watch").c_str());
  const absl::Duration after = priority_.idle_promote_after;
  // Promotes within a quarter of the wait, and wakes at most once a second.
  const absl::Duration period = std::clamp(after / 4, absl::Milliseconds(10), absl::Seconds(1));
  bool warned = false;
  // What to log, gathered under the lock and written after it: a slow log
  // sink must not hold up the pool's threads.
  std::vector<double> promoted_running_s;
  int refused_errno = 0;
  absl::MutexLock lock(&mu_);
  while (!mu_.AwaitWithTimeout(absl::Condition(&watch_stop_), period)) {
    const absl::Time now = absl::Now();
    for (Worker& w : workers_) {
      if (w.tid == 0 || w.promoted || now - w.task_start < after) continue;
      // Marked even if refused, so a refusal is not retried every period.
      w.promoted = true;
      sched_param param{};
      param.sched_priority = 0;
      // Leaving SCHED_IDLE needs CAP_SYS_NICE, or an RLIMIT_NICE that
      // allows the thread's nice value (sched(7)).
      if (::sched_setscheduler(w.tid, SCHED_OTHER, &param) == 0) {
        ++promotions_;
        promoted_running_s.push_back(absl::ToDoubleSeconds(now - w.task_start));
      } else if (!warned) {
        warned = true;
        refused_errno = errno;
      }
    }
    if (promoted_running_s.empty() && refused_errno == 0) continue;
    mu_.Unlock();
    for (double running_s : promoted_running_s) {
      Log(LogLevel::kInfo, "worker_promoted", {{"pool", name_}, {"task_running_s", running_s}});
      if (on_promotion_) on_promotion_();
    }
    if (refused_errno != 0) {
      Log(LogLevel::kWarn, "worker_promotion_refused",
          {{"pool", name_},
           {"error", refused_errno == EPERM ? std::string("not permitted (needs CAP_SYS_NICE)")
                                            : absl::StrCat("errno ", refused_errno)}});
    }
    promoted_running_s.clear();
    refused_errno = 0;
    mu_.Lock();
  }
}

size_t WorkerPool::QueueLength() const {
  absl::MutexLock lock(&mu_);
  return queue_.size();
}

void WorkerPool::Run(int index) {
  // Thread names show up in top -H, perf and gdb (15 chars max).
  std::string tname = absl::StrCat(name_.substr(0, 11), "-", index);
  pthread_setname_np(pthread_self(), tname.substr(0, 15).c_str());
  const pid_t tid = static_cast<pid_t>(::syscall(SYS_gettid));
  if (priority_.nice_increment > 0) {
    // On Linux, nice is per thread when addressed by tid.
    const int current = ::getpriority(PRIO_PROCESS, static_cast<id_t>(tid));
    ::setpriority(PRIO_PROCESS, static_cast<id_t>(tid), current + priority_.nice_increment);
  }
  if (priority_.idle_policy) {
    sched_param param{};
    param.sched_priority = 0;
    // Best effort, as the nice: a pool that cannot yield still works.
    pthread_setschedparam(pthread_self(), SCHED_IDLE, &param);
  }
  {
    absl::MutexLock lock(&mu_);
    workers_[static_cast<size_t>(index)].tid = tid;
  }
  while (true) {
    absl::AnyInvocable<void() &&> task;
    bool demote = false;
    {
      absl::MutexLock lock(&mu_);
      Worker& w = workers_[static_cast<size_t>(index)];
      w.task_start = absl::InfiniteFuture();
      auto ready = [this]()
                       ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return stopping_ || !queue_.empty(); };
      mu_.Await(absl::Condition(&ready));
      if (queue_.empty()) return;  // stopping and drained
      task = std::move(queue_.front());
      queue_.pop_front();
      demote = w.promoted;
      w.promoted = false;
      w.task_start = absl::Now();
    }
    if (demote) {
      sched_param param{};
      param.sched_priority = 0;
      pthread_setschedparam(pthread_self(), SCHED_IDLE, &param);
    }
    std::move(task)();
  }
}

}  // namespace handlift::server
