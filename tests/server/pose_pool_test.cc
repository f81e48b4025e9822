#include "server/pose_pool.h"

#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace handlift::server {
namespace {

TEST(PosePoolTest, APoseGivenBackIsHandedOutAgainWithItsJointsStillAllocated) {
  PosePool pool(4);
  std::unique_ptr<v1::Pose> pose = pool.Get();
  ASSERT_TRUE(pose != nullptr);
  for (int j = 0; j < 21; ++j) pose->add_joints()->set_x(j);
  const v1::Pose* const first = pose.get();
  const v1::Vec3* const joint = &pose->joints(0);
  pool.Put(std::move(pose));
  std::unique_ptr<v1::Pose> again = pool.Get();
  EXPECT_EQ(again.get(), first);
  // What makes reuse pay: Clear() keeps the repeated field's elements, so
  // the next Add() returns the same Vec3 rather than allocating one.
  again->Clear();
  EXPECT_EQ(again->joints_size(), 0);
  EXPECT_EQ(again->add_joints(), joint);
  // Empty pool: a fresh Pose.
  std::unique_ptr<v1::Pose> fresh = pool.Get();
  EXPECT_NE(fresh.get(), first);
  EXPECT_EQ(fresh->joints_size(), 0);
}

TEST(PosePoolTest, HoldsAtMostItsCapacity) {
  PosePool pool(2);
  std::vector<std::unique_ptr<v1::Pose>> poses;
  std::vector<const v1::Pose*> given;
  for (int i = 0; i < 3; ++i) {
    poses.push_back(pool.Get());
    given.push_back(poses.back().get());
  }
  for (auto& p : poses) pool.Put(std::move(p));  // the third is deleted
  pool.Put(nullptr);                             // ignored
  std::unique_ptr<v1::Pose> a = pool.Get(), b = pool.Get(), c = pool.Get();
  EXPECT_EQ(a.get(), given[1]);  // last in, first out
  EXPECT_EQ(b.get(), given[0]);
  EXPECT_TRUE(c != nullptr);
}

TEST(PosePoolTest, ThreadsShareItSafely) {
  PosePool pool(8);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&pool] {
      for (int i = 0; i < 2000; ++i) {
        std::unique_ptr<v1::Pose> p = pool.Get();
        p->Clear();
        p->add_joints()->set_z(i);
        pool.Put(std::move(p));
      }
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_TRUE(pool.Get() != nullptr);
}

}  // namespace
}  // namespace handlift::server
