// A fixed set of threads running posted tasks in FIFO order. The service
// runs lifting on one pool and calibration solves (and offline batches) on a
// second pool whose threads have a lower OS priority (nice, or SCHED_IDLE),
// so solves yield to frames on a loaded machine. How far nice 10 yields,
// and what SCHED_IDLE trades for more: docs/operations.md.
#ifndef HANDLIFT_SERVER_WORKER_POOL_H_
#define HANDLIFT_SERVER_WORKER_POOL_H_

#include <deque>
#include <string>
#include <thread>
#include <vector>

#include "absl/functional/any_invocable.h"
#include "absl/synchronization/mutex.h"

namespace handlift::server {

// How a pool's threads yield to the rest of the process.
struct WorkerPriority {
  // > 0 lowers the threads' priority (Linux per-thread nice; ignored where
  // not permitted).
  int nice_increment = 0;
  // Linux SCHED_IDLE: the threads run only on a CPU no normal thread wants,
  // and a normal thread waking preempts them at once (nice alone lets them
  // finish their slice first). Any process may lower a thread to it; where
  // refused the nice increment still applies.
  bool idle_policy = false;
};

class WorkerPool {
 public:
  // `threads` >= 1.
  WorkerPool(std::string name, int threads, WorkerPriority priority = {});
  // Shutdown().
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  // Queues `task`; false (task not run, destroyed) after Shutdown() began.
  // Thread-safe; tasks may post further tasks.
  bool Post(absl::AnyInvocable<void() &&> task);

  // Stops accepting tasks (Post from then on, even by a running task,
  // returns false), runs every task already queued, joins the threads.
  // Idempotent; must not be called from a pool thread.
  void Shutdown();

  // Tasks queued and not yet started.
  size_t QueueLength() const;
  int threads() const { return static_cast<int>(threads_.size()); }

 private:
  void Run(int index);

  const std::string name_;
  const WorkerPriority priority_;
  mutable absl::Mutex mu_;
  std::deque<absl::AnyInvocable<void() &&>> queue_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<std::thread> threads_;
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_WORKER_POOL_H_
