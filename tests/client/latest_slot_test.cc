#include "latest_slot.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <string>
#include <thread>
#include <vector>

namespace handlift::client::internal {
namespace {

TEST(LatestSlotTest, NewestValueWinsAndReplacementsAreDrops) {
  LatestSlot<int> slot;
  EXPECT_FALSE(slot.Put(1));
  EXPECT_TRUE(slot.Put(2));
  EXPECT_TRUE(slot.Put(3));
  EXPECT_EQ(slot.drops(), 2u);
  std::optional<int> v = slot.TryTake();
  ASSERT_TRUE(v.has_value());
  EXPECT_EQ(*v, 3);
  EXPECT_FALSE(slot.TryTake().has_value());
  EXPECT_FALSE(slot.Put(4));  // the slot was empty again: not a drop
  EXPECT_EQ(slot.drops(), 2u);
}

TEST(LatestSlotTest, PutNeverWaitsForTheConsumer) {
  // No consumer at all: every Put must still return (a blocking slot would
  // hang here and the test would time out).
  LatestSlot<std::string> slot;
  for (int i = 0; i < 100000; ++i) slot.Put(std::to_string(i));
  EXPECT_EQ(slot.drops(), 99999u);
  EXPECT_EQ(*slot.TryTake(), "99999");
}

TEST(LatestSlotTest, TakeWaitsForAValue) {
  LatestSlot<int> slot;
  std::atomic<bool> taken{false};
  std::thread consumer([&] {
    std::optional<int> v = slot.Take();
    EXPECT_EQ(v.value_or(-1), 42);
    taken = true;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_FALSE(taken.load());
  slot.Put(42);
  consumer.join();
  EXPECT_TRUE(taken.load());
}

TEST(LatestSlotTest, InterruptWakesTakeAndKeepsTheValue) {
  LatestSlot<int> slot;
  std::thread consumer([&] { EXPECT_FALSE(slot.Take().has_value()); });
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  slot.Interrupt();
  consumer.join();
  slot.Put(7);
  EXPECT_FALSE(slot.Take().has_value());      // still interrupted
  EXPECT_EQ(slot.TryTake().value_or(-1), 7);  // but the value is there
  slot.Resume();
  slot.Put(8);
  EXPECT_EQ(slot.Take().value_or(-1), 8);
}

TEST(LatestSlotTest, SlowConsumerSeesIncreasingValuesAndNothingIsLostUncounted) {
  LatestSlot<int> slot;
  constexpr int kPuts = 20000;
  std::vector<int> seen;
  std::thread consumer([&] {
    // The last value is never replaced, so it always arrives.
    while (std::optional<int> v = slot.Take()) {
      seen.push_back(*v);
      if (*v == kPuts) return;
      std::this_thread::sleep_for(std::chrono::microseconds(200));  // a slow network
    }
  });
  for (int i = 1; i <= kPuts; ++i) slot.Put(i);
  consumer.join();
  ASSERT_FALSE(seen.empty());
  EXPECT_EQ(seen.back(), kPuts);
  for (size_t i = 1; i < seen.size(); ++i) EXPECT_LT(seen[i - 1], seen[i]);
  // Every Put was either taken or counted as a drop.
  EXPECT_EQ(seen.size() + slot.drops(), static_cast<size_t>(kPuts));
  EXPECT_GT(slot.drops(), 0u);
}

}  // namespace
}  // namespace handlift::client::internal
