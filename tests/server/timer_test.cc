// Timer: callbacks run at their times, in order, once; Cancel() and
// Shutdown() keep their promises (server/timer.h).
#include "server/timer.h"

#include <atomic>
#include <memory>
#include <thread>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "absl/synchronization/notification.h"
#include "absl/time/clock.h"
#include "gtest/gtest.h"

namespace handlift::server {
namespace {

TEST(TimerTest, RunsACallbackNoEarlierThanItsTime) {
  Timer timer;
  absl::Notification done;
  absl::Time ran;
  const absl::Time when = absl::Now() + absl::Milliseconds(50);
  EXPECT_NE(timer.Schedule(when,
                           [&] {
                             ran = absl::Now();
                             done.Notify();
                           }),
            0u);
  ASSERT_TRUE(done.WaitForNotificationWithTimeout(absl::Seconds(30)));
  EXPECT_GE(ran, when);
  EXPECT_EQ(timer.pending(), 0u);
}

TEST(TimerTest, RunsCallbacksInTimeOrderThenSchedulingOrder) {
  Timer timer;
  absl::Mutex mu;
  std::vector<int> order;
  absl::Notification done;
  auto note = [&](int i) {
    absl::MutexLock lock(&mu);
    order.push_back(i);
    if (order.size() == 4) done.Notify();
  };
  const absl::Time t = absl::Now() + absl::Milliseconds(100);
  // Scheduled out of order; 2 and 3 share a time.
  timer.Schedule(t + absl::Milliseconds(40), [&] { note(4); });
  timer.Schedule(t + absl::Milliseconds(20), [&] { note(2); });
  timer.Schedule(t + absl::Milliseconds(20), [&] { note(3); });
  timer.Schedule(t, [&] { note(1); });
  ASSERT_TRUE(done.WaitForNotificationWithTimeout(absl::Seconds(30)));
  absl::MutexLock lock(&mu);
  EXPECT_EQ(order, (std::vector<int>{1, 2, 3, 4}));
}

// A new entry earlier than the one the thread sleeps towards wakes it.
TEST(TimerTest, AnEarlierEntryIsNotHeldBehindALaterOne) {
  Timer timer;
  timer.Schedule(absl::Now() + absl::Hours(1), [] {});
  absl::Notification done;
  timer.Schedule(absl::Now(), [&] { done.Notify(); });
  EXPECT_TRUE(done.WaitForNotificationWithTimeout(absl::Seconds(30)));
  EXPECT_EQ(timer.pending(), 1u);
}

TEST(TimerTest, ACancelledCallbackNeverRunsAndIsReleased) {
  Timer timer;
  auto held = std::make_shared<int>(7);
  std::weak_ptr<int> watch = held;
  std::atomic<bool> ran{false};
  const Timer::Id id = timer.Schedule(absl::Now() + absl::Milliseconds(50),
                                      [&ran, held = std::move(held)] { ran = true; });
  EXPECT_TRUE(timer.Cancel(id));
  EXPECT_TRUE(watch.expired()) << "the cancelled callback still holds what it captured";
  EXPECT_FALSE(timer.Cancel(id));
  EXPECT_EQ(timer.pending(), 0u);
  absl::SleepFor(absl::Milliseconds(100));
  EXPECT_FALSE(ran);
}

TEST(TimerTest, CancelAfterTheCallbackRanSaysSo) {
  Timer timer;
  absl::Notification done;
  const Timer::Id id = timer.Schedule(absl::Now(), [&] { done.Notify(); });
  ASSERT_TRUE(done.WaitForNotificationWithTimeout(absl::Seconds(30)));
  EXPECT_FALSE(timer.Cancel(id));
  EXPECT_FALSE(timer.Cancel(12345));
}

// What waits on the timer is answered at shutdown, not left hanging.
TEST(TimerTest, ShutdownRunsWhatIsPendingAtOnceAndLaterSchedulesRunInline) {
  Timer timer;
  int ran = 0;
  timer.Schedule(absl::Now() + absl::Hours(2), [&] { ran = ran * 10 + 2; });
  timer.Schedule(absl::Now() + absl::Hours(1), [&] { ran = ran * 10 + 1; });
  const absl::Time t0 = absl::Now();
  timer.Shutdown();
  EXPECT_LT(absl::Now() - t0, absl::Seconds(10));
  EXPECT_EQ(ran, 12) << "in time order";
  EXPECT_EQ(timer.pending(), 0u);
  const std::thread::id caller = std::this_thread::get_id();
  std::thread::id ran_on;
  EXPECT_EQ(
      timer.Schedule(absl::Now() + absl::Hours(1), [&] { ran_on = std::this_thread::get_id(); }),
      0u);
  EXPECT_EQ(ran_on, caller);
  timer.Shutdown();  // idempotent
}

TEST(TimerTest, ACallbackMayScheduleAndCancelOthers) {
  Timer timer;
  absl::Notification done;
  std::atomic<bool> cancelled_ran{false};
  const Timer::Id later =
      timer.Schedule(absl::Now() + absl::Milliseconds(200), [&] { cancelled_ran = true; });
  timer.Schedule(absl::Now(), [&] {
    EXPECT_TRUE(timer.Cancel(later));
    timer.Schedule(absl::Now(), [&] { done.Notify(); });
  });
  ASSERT_TRUE(done.WaitForNotificationWithTimeout(absl::Seconds(30)));
  absl::SleepFor(absl::Milliseconds(300));
  EXPECT_FALSE(cancelled_ran);
}

}  // namespace
}  // namespace handlift::server
