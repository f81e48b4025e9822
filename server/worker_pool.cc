#include "server/worker_pool.h"

#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include "absl/strings/str_cat.h"

namespace handlift::server {

WorkerPool::WorkerPool(std::string name, int threads, WorkerPriority priority)
    : name_(std::move(name)), priority_(priority) {
  if (threads < 1) threads = 1;
  threads_.reserve(threads);
  for (int i = 0; i < threads; ++i) threads_.emplace_back([this, i] { Run(i); });
}

WorkerPool::~WorkerPool() { Shutdown(); }

bool WorkerPool::Post(absl::AnyInvocable<void() &&> task) {
  absl::MutexLock lock(&mu_);
  if (stopping_) return false;
  queue_.push_back(std::move(task));
  return true;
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
}

size_t WorkerPool::QueueLength() const {
  absl::MutexLock lock(&mu_);
  return queue_.size();
}

void WorkerPool::Run(int index) {
  // Thread names show up in top -H, perf and gdb (15 chars max).
  std::string tname = absl::StrCat(name_.substr(0, 11), "-", index);
  pthread_setname_np(pthread_self(), tname.substr(0, 15).c_str());
  if (priority_.nice_increment > 0) {
    // On Linux, nice is per thread when addressed by tid.
    const pid_t tid = static_cast<pid_t>(::syscall(SYS_gettid));
    const int current = ::getpriority(PRIO_PROCESS, static_cast<id_t>(tid));
    ::setpriority(PRIO_PROCESS, static_cast<id_t>(tid), current + priority_.nice_increment);
  }
  if (priority_.idle_policy) {
    sched_param param{};
    param.sched_priority = 0;
    // Best effort, as the nice: a pool that cannot yield still works.
    pthread_setschedparam(pthread_self(), SCHED_IDLE, &param);
  }
  while (true) {
    absl::AnyInvocable<void() &&> task;
    {
      absl::MutexLock lock(&mu_);
      auto ready = [this]()
                       ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return stopping_ || !queue_.empty(); };
      mu_.Await(absl::Condition(&ready));
      if (queue_.empty()) return;  // stopping and drained
      task = std::move(queue_.front());
      queue_.pop_front();
    }
    std::move(task)();
  }
}

}  // namespace handlift::server
