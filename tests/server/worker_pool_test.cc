// WorkerPool: tasks run in order on its threads, and the threads take the
// priority asked for (server/worker_pool.h).
#include "server/worker_pool.h"

#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

#include "absl/synchronization/notification.h"
#include "absl/time/clock.h"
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

TEST(WorkerPoolTest, TryPostRunsTasksLikePostAndRefusesAfterShutdown) {
  WorkerPool pool("try", 1);
  std::vector<int> order;
  absl::Notification done;
  // One thread, so the tasks run in the order they were taken; a TryPost
  // that finds the lock held (the thread picking up a task) is refused, and
  // is retried here as a caller with another way to run it would not.
  for (int i = 0; i < 50; ++i) {
    while (!pool.TryPost([&order, i] { order.push_back(i); })) std::this_thread::yield();
  }
  while (!pool.TryPost([&done] { done.Notify(); })) std::this_thread::yield();
  done.WaitForNotification();
  pool.Shutdown();
  ASSERT_EQ(order.size(), 50u);
  for (int i = 0; i < 50; ++i) EXPECT_EQ(order[static_cast<size_t>(i)], i);
  EXPECT_FALSE(pool.TryPost([] {}));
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

// Whether this process may move a thread from SCHED_IDLE back to the
// normal policy (root, CAP_SYS_NICE or a permissive RLIMIT_NICE).
bool CanLeaveSchedIdle() {
  bool can = false;
  std::thread probe([&can] {
    sched_param param{};
    if (pthread_setschedparam(pthread_self(), SCHED_IDLE, &param) != 0) return;
    can = pthread_setschedparam(pthread_self(), SCHED_OTHER, &param) == 0;
  });
  probe.join();
  return can;
}

// From the kernel: glibc's pthread_getschedparam answers from a copy it
// keeps of what the thread last set itself, which the watchdog bypasses.
int OwnPolicy() { return ::sched_getscheduler(0); }

TEST(WorkerPoolTest, AnIdleTaskRunningTooLongIsPromotedAndTheNextStartsIdleAgain) {
  if (!CanLeaveSchedIdle()) GTEST_SKIP() << "this process may not leave SCHED_IDLE (not root)";
  const absl::Duration after = absl::Milliseconds(200);
  std::atomic<int> reported{0};
  WorkerPool pool(
      "promote", 1,
      WorkerPriority{.nice_increment = 10, .idle_policy = true, .idle_promote_after = after},
      [&reported] { reported.fetch_add(1); });
  int start_policy = -1, end_policy = -1, end_nice = 0;
  absl::Duration promoted_at = absl::InfiniteDuration();
  absl::Notification first;
  ASSERT_TRUE(pool.Post([&] {
    const absl::Time t0 = absl::Now();
    start_policy = OwnPolicy();
    // Waits (asleep: the promotion needs no CPU starvation to be seen) for
    // the watchdog to move this thread.
    while (absl::Now() - t0 < absl::Seconds(5)) {
      if (OwnPolicy() == SCHED_OTHER) {
        promoted_at = absl::Now() - t0;
        break;
      }
      absl::SleepFor(absl::Milliseconds(2));
    }
    end_policy = OwnPolicy();
    end_nice = ::getpriority(PRIO_PROCESS, static_cast<id_t>(::syscall(SYS_gettid)));
    first.Notify();
  }));
  first.WaitForNotification();
  EXPECT_EQ(start_policy, SCHED_IDLE);
  EXPECT_EQ(end_policy, SCHED_OTHER);
  EXPECT_GE(promoted_at, after - absl::Milliseconds(5));
  EXPECT_LE(promoted_at, after + absl::Seconds(2));
  EXPECT_EQ(end_nice, std::min(19, OwnNice() + 10)) << "the promotion keeps the nice increment";
  EXPECT_EQ(pool.promotions(), 1);
  // The watchdog reports it after releasing its lock, so it may come a
  // moment after the task saw it.
  for (int i = 0; i < 500 && reported.load() == 0; ++i) absl::SleepFor(absl::Milliseconds(2));
  EXPECT_EQ(reported.load(), 1);
  // The next task starts under SCHED_IDLE again, and a short one is left
  // there.
  int next_start = -1, next_end = -1;
  absl::Notification second;
  ASSERT_TRUE(pool.Post([&] {
    next_start = OwnPolicy();
    absl::SleepFor(after / 4);
    next_end = OwnPolicy();
    second.Notify();
  }));
  second.WaitForNotification();
  EXPECT_EQ(next_start, SCHED_IDLE);
  EXPECT_EQ(next_end, SCHED_IDLE);
  EXPECT_EQ(pool.promotions(), 1);
  EXPECT_EQ(reported.load(), 1);
}

TEST(WorkerPoolTest, WithoutAPromotionWaitIdleTasksStayIdle) {
  WorkerPool pool("stay", 1, WorkerPriority{.idle_policy = true});
  int end_policy = -1;
  absl::Notification done;
  ASSERT_TRUE(pool.Post([&] {
    absl::SleepFor(absl::Milliseconds(300));
    end_policy = OwnPolicy();
    done.Notify();
  }));
  done.WaitForNotification();
  EXPECT_EQ(end_policy, SCHED_IDLE);
  EXPECT_EQ(pool.promotions(), 0);
}

}  // namespace
}  // namespace handlift::server
