#include "backoff.h"

#include <gtest/gtest.h>

#include <set>

namespace handlift::client::internal {
namespace {

using std::chrono::milliseconds;
using std::chrono::nanoseconds;

BackoffPolicy Policy(int initial_ms, double multiplier, int max_ms, double jitter,
                     int max_attempts = 0) {
  BackoffPolicy p;
  p.initial = milliseconds(initial_ms);
  p.multiplier = multiplier;
  p.max = milliseconds(max_ms);
  p.jitter = jitter;
  p.max_attempts = max_attempts;
  return p;
}

TEST(BackoffTest, ExponentialThenCapped) {
  Backoff b(Policy(50, 2.0, 2000, 0.0), 1);
  const int expected_ms[] = {50, 100, 200, 400, 800, 1600, 2000, 2000, 2000};
  for (int ms : expected_ms) EXPECT_EQ(b.Next(), nanoseconds(milliseconds(ms)));
  EXPECT_EQ(b.attempts(), 9);
}

TEST(BackoffTest, ResetStartsOver) {
  Backoff b(Policy(50, 2.0, 2000, 0.0), 1);
  b.Next();
  b.Next();
  b.Next();
  b.Reset();
  EXPECT_EQ(b.attempts(), 0);
  EXPECT_EQ(b.Next(), nanoseconds(milliseconds(50)));
}

TEST(BackoffTest, JitterStaysWithinItsBandAndVaries) {
  Backoff b(Policy(100, 1.0, 100, 0.2), 12345);
  std::set<int64_t> seen;
  for (int i = 0; i < 200; ++i) {
    const int64_t d = b.Next().count();
    EXPECT_GE(d, 80'000'000);
    EXPECT_LE(d, 120'000'000);
    seen.insert(d);
  }
  EXPECT_GT(seen.size(), 100u);  // not one fixed value
}

TEST(BackoffTest, SameSeedSameSchedule) {
  Backoff a(Policy(50, 2.0, 2000, 0.3), 7), b(Policy(50, 2.0, 2000, 0.3), 7);
  for (int i = 0; i < 20; ++i) EXPECT_EQ(a.Next(), b.Next());
}

TEST(BackoffTest, HugeAttemptCountsDoNotOverflow) {
  Backoff b(Policy(50, 10.0, 3000, 0.0), 1);
  EXPECT_EQ(b.BaseDelay(1000), nanoseconds(milliseconds(3000)));
  EXPECT_EQ(b.BaseDelay(-5), nanoseconds(milliseconds(50)));
}

TEST(BackoffTest, MaxAttemptsExhausts) {
  Backoff b(Policy(10, 2.0, 100, 0.0, 3), 1);
  EXPECT_FALSE(b.Exhausted());
  b.Next();
  b.Next();
  EXPECT_FALSE(b.Exhausted());
  b.Next();
  EXPECT_TRUE(b.Exhausted());
  b.Reset();
  EXPECT_FALSE(b.Exhausted());
  Backoff unlimited(Policy(10, 2.0, 100, 0.0, 0), 1);
  for (int i = 0; i < 1000; ++i) unlimited.Next();
  EXPECT_FALSE(unlimited.Exhausted());
}

TEST(BackoffTest, BadPoliciesAreNamed) {
  EXPECT_EQ(CheckBackoffPolicy(BackoffPolicy{}), "");
  EXPECT_NE(CheckBackoffPolicy(Policy(0, 2, 100, 0)).find("initial"), std::string::npos);
  EXPECT_NE(CheckBackoffPolicy(Policy(100, 2, 50, 0)).find("max"), std::string::npos);
  BackoffPolicy years = Policy(10, 2, 100, 0.5);
  years.max = std::chrono::hours(24 * 365 * 400);  // 1.3e19 ns: beyond int64
  EXPECT_NE(CheckBackoffPolicy(years).find("reconnect.max must be at most 24 h"),
            std::string::npos);
  years.max = std::chrono::hours(24);
  EXPECT_EQ(CheckBackoffPolicy(years), "");
  EXPECT_NE(CheckBackoffPolicy(Policy(10, 0.5, 100, 0)).find("multiplier"), std::string::npos);
  EXPECT_NE(CheckBackoffPolicy(Policy(10, 2, 100, 1.0)).find("jitter"), std::string::npos);
  EXPECT_NE(CheckBackoffPolicy(Policy(10, 2, 100, 0, -1)).find("max_attempts"), std::string::npos);
}

}  // namespace
}  // namespace handlift::client::internal
