#include "rtt_stats.h"

#include <gtest/gtest.h>

namespace handlift::client::internal {
namespace {

TEST(RttWindowTest, EmptyWindowIsAllZero) {
  RttWindow w(16);
  const RttStats s = w.Snapshot();
  EXPECT_EQ(s.samples, 0u);
  EXPECT_EQ(s.p50_us, 0);
  EXPECT_EQ(s.max_us, 0);
}

TEST(RttWindowTest, NearestRankPercentiles) {
  RttWindow w(1000);
  // 1..100 us, shuffled order must not matter.
  for (int i = 0; i < 100; ++i) {
    const int us = 1 + (i * 37) % 100;
    w.Add(us * 1000, us * 100);
  }
  const RttStats s = w.Snapshot();
  EXPECT_EQ(s.samples, 100u);
  EXPECT_DOUBLE_EQ(s.p50_us, 50);
  EXPECT_DOUBLE_EQ(s.p90_us, 90);
  EXPECT_DOUBLE_EQ(s.p99_us, 99);
  EXPECT_DOUBLE_EQ(s.max_us, 100);
  EXPECT_DOUBLE_EQ(s.mean_us, 50.5);
  EXPECT_DOUBLE_EQ(s.mean_server_us, 5.05);
}

TEST(RttWindowTest, SingleSampleIsEveryPercentile) {
  RttWindow w(8);
  w.Add(1234567, 0);
  const RttStats s = w.Snapshot();
  EXPECT_DOUBLE_EQ(s.p50_us, 1234.567);
  EXPECT_DOUBLE_EQ(s.p99_us, 1234.567);
  EXPECT_DOUBLE_EQ(s.max_us, 1234.567);
}

TEST(RttWindowTest, OnlyTheLastCapacitySamplesCount) {
  RttWindow w(10);
  for (int us = 1; us <= 25; ++us) w.Add(us * 1000, 0);
  const RttStats s = w.Snapshot();
  EXPECT_EQ(s.samples, 10u);       // 16..25
  EXPECT_DOUBLE_EQ(s.p50_us, 20);  // rank ceil(0.5 * 10) = 5th
  EXPECT_DOUBLE_EQ(s.p90_us, 24);  // 9th
  EXPECT_DOUBLE_EQ(s.p99_us, 25);  // ceil(9.9) = 10th
  EXPECT_DOUBLE_EQ(s.max_us, 25);
  EXPECT_DOUBLE_EQ(s.mean_us, 20.5);
}

TEST(RttWindowTest, OneOutlierShowsInP99AndMaxOnly) {
  RttWindow w(1000);
  for (int i = 0; i < 999; ++i) w.Add(500'000, 0);  // 0.5 ms
  w.Add(80'000'000, 0);                             // one 80 ms stall
  const RttStats s = w.Snapshot();
  EXPECT_DOUBLE_EQ(s.p50_us, 500);
  EXPECT_DOUBLE_EQ(s.p99_us, 500);  // 1 of 1000 is above p99.9, not p99
  EXPECT_DOUBLE_EQ(s.max_us, 80000);
}

TEST(RttWindowTest, ZeroCapacityKeepsOneSample) {
  RttWindow w(0);
  w.Add(1000, 0);
  w.Add(2000, 0);
  EXPECT_EQ(w.Snapshot().samples, 1u);
  EXPECT_DOUBLE_EQ(w.Snapshot().max_us, 2);
}

}  // namespace
}  // namespace handlift::client::internal
