// A fixed set of threads running posted tasks in FIFO order. The service
// runs lifting on one pool and calibration solves (and offline batches) on a
// second pool whose threads have a lower OS priority (nice, or SCHED_IDLE),
// so solves yield to frames on a loaded machine. How far nice 10 yields,
// and what SCHED_IDLE trades for more: docs/operations.md.
#ifndef HANDLIFT_SERVER_WORKER_POOL_H_
#define HANDLIFT_SERVER_WORKER_POOL_H_

#include <sys/types.h>

#include <cstdint>
#include <deque>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "absl/functional/any_invocable.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"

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
  // With idle_policy: a task still running this long (wall time) after it
  // started is moved to the normal policy (keeping the nice increment) until
  // it ends, so a saturated machine delays it by at most this, rather than
  // for as long as the saturation lasts. The thread's next task starts under
  // SCHED_IDLE again. Infinite: never.
  absl::Duration idle_promote_after = absl::InfiniteDuration();
};

class WorkerPool {
 public:
  // `threads` >= 1. `on_promotion`, if set, is called (from the pool's
  // watchdog thread, no lock held) for each task idle_promote_after moved.
  WorkerPool(std::string name, int threads, WorkerPriority priority = {},
             std::function<void()> on_promotion = nullptr);
  // Shutdown().
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  // Queues `task`; false (task not run, destroyed) after Shutdown() began.
  // Thread-safe; tasks may post further tasks.
  bool Post(absl::AnyInvocable<void() &&> task);
  // As Post(), but false (task not run) rather than wait when another thread
  // holds the pool's lock: for a frame's thread posting to a low-priority
  // pool, whose thread, preempted while holding the lock, could hold the
  // frame up for as long as the machine is busy.
  bool TryPost(absl::AnyInvocable<void() &&> task);

  // Stops accepting tasks (Post from then on, even by a running task,
  // returns false), runs every task already queued, joins the threads.
  // Idempotent; must not be called from a pool thread.
  void Shutdown();

  // Tasks queued and not yet started.
  size_t QueueLength() const;
  int threads() const { return static_cast<int>(threads_.size()); }
  // Tasks moved off SCHED_IDLE by WorkerPriority::idle_promote_after so far.
  int64_t promotions() const;

 private:
  // What the watchdog needs to know of each thread.
  struct Worker {
    pid_t tid = 0;                                   // 0 until the thread has started
    absl::Time task_start = absl::InfiniteFuture();  // while running a task
    bool promoted = false;                           // off SCHED_IDLE for this task
  };

  void Run(int index);
  // Promotes the tasks that have run longer than idle_promote_after, until
  // Shutdown().
  void Watch();

  const std::string name_;
  const WorkerPriority priority_;
  const std::function<void()> on_promotion_;
  mutable absl::Mutex mu_;
  std::deque<absl::AnyInvocable<void() &&>> queue_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<Worker> workers_ ABSL_GUARDED_BY(mu_);
  int64_t promotions_ ABSL_GUARDED_BY(mu_) = 0;
  bool watch_stop_ ABSL_GUARDED_BY(mu_) = false;  // set once the threads are joined
  std::vector<std::thread> threads_;
  std::thread watchdog_;
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_WORKER_POOL_H_
