// WorkerPool: tasks run in order on its threads, and the threads take the
// priority asked for (server/worker_pool.h).
#include "server/worker_pool.h"

#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <vector>

#include "absl/synchronization/notification.h"
#include "gtest/gtest.h"

namespace handlift::server {
namespace {

struct ThreadPolicy {
  int policy = -1;
  int nice = 0;
};

// The policy and nice of the pool thread that runs a task.
ThreadPolicy PolicyOnPool(WorkerPool* pool) {
  ThreadPolicy seen;
  absl::Notification done;
  EXPECT_TRUE(pool->Post([&] {
    sched_param param{};
    pthread_getschedparam(pthread_self(), &seen.policy, &param);
    const pid_t tid = static_cast<pid_t>(::syscall(SYS_gettid));
    seen.nice = ::getpriority(PRIO_PROCESS, static_cast<id_t>(tid));
    done.Notify();
  }));
  done.WaitForNotification();
  return seen;
}

int OwnNice() { return ::getpriority(PRIO_PROCESS, 0); }

TEST(WorkerPoolTest, RunsTasksInOrderThenStops) {
  WorkerPool pool("order", 1);
  std::vector<int> ran;
  for (int i = 0; i < 100; ++i) ASSERT_TRUE(pool.Post([&ran, i] { ran.push_back(i); }));
  pool.Shutdown();
  ASSERT_EQ(ran.size(), 100u);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(ran[static_cast<size_t>(i)], i);
  EXPECT_FALSE(pool.Post([] {}));
}

TEST(WorkerPoolTest, DefaultThreadsKeepTheProcessPriority) {
  WorkerPool pool("normal", 1);
  const ThreadPolicy p = PolicyOnPool(&pool);
  EXPECT_EQ(p.policy, SCHED_OTHER);
  EXPECT_EQ(p.nice, OwnNice());
}

TEST(WorkerPoolTest, NiceIncrementLowersTheThreads) {
  WorkerPool pool("nice", 2, WorkerPriority{.nice_increment = 5});
  const ThreadPolicy p = PolicyOnPool(&pool);
  EXPECT_EQ(p.policy, SCHED_OTHER);
  EXPECT_EQ(p.nice, std::min(19, OwnNice() + 5));
}

TEST(WorkerPoolTest, IdlePolicyRunsTheThreadsUnderSchedIdle) {
  // Any thread may lower itself to SCHED_IDLE, so this holds without root.
  WorkerPool pool("idle", 1, WorkerPriority{.nice_increment = 10, .idle_policy = true});
  const ThreadPolicy p = PolicyOnPool(&pool);
  EXPECT_EQ(p.policy, SCHED_IDLE);
  EXPECT_EQ(p.nice, std::min(19, OwnNice() + 10));
}

}  // namespace
}  // namespace handlift::server
