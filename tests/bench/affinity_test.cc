// The load generator's CPU confinement (bench/loadgen/affinity.h).
#include "loadgen/affinity.h"

#include <sched.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <atomic>
#include <thread>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace handlift::loadgen {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::vector<int> CpusOf(pid_t tid) {
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(tid, sizeof set, &set) != 0) return {};
  std::vector<int> cpus;
  for (int c = 0; c < CPU_SETSIZE; ++c) {
    if (CPU_ISSET(c, &set)) cpus.push_back(c);
  }
  return cpus;
}

TEST(CpuListTest, ParsesWhatTasksetWrites) {
  EXPECT_THAT(*ParseCpuList("1"), ElementsAre(1));
  EXPECT_THAT(*ParseCpuList("0,2"), ElementsAre(0, 2));
  EXPECT_THAT(*ParseCpuList("3-5,1"), ElementsAre(1, 3, 4, 5));
  EXPECT_THAT(*ParseCpuList("2,2,1-2"), ElementsAre(1, 2));
  EXPECT_EQ(FormatCpuList({0, 1, 2, 3, 6}), "0-3,6");
  EXPECT_EQ(FormatCpuList({1}), "1");
  EXPECT_EQ(FormatCpuList({}), "");
  EXPECT_EQ(FormatCpuList(*ParseCpuList("7,0-2,4")), "0-2,4,7");
}

TEST(CpuListTest, BadListsAreRefusedNamingThePart) {
  EXPECT_THAT(ParseCpuList("").status().message(), HasSubstr("empty"));
  EXPECT_THAT(ParseCpuList("1,x").status().message(), HasSubstr("'x'"));
  EXPECT_THAT(ParseCpuList("1,,2").status().message(), HasSubstr("''"));
  EXPECT_THAT(ParseCpuList("3-1").status().message(), HasSubstr("ends before it starts"));
  EXPECT_THAT(ParseCpuList("-1").status().message(), HasSubstr("'-1'"));
  EXPECT_THAT(ParseCpuList("99999").status().message(), HasSubstr("outside"));
}

TEST(ConfineProcessTest, MovesThreadsThatAlreadyRunAndTheOnesTheyStart) {
  const absl::StatusOr<std::vector<int>> all = AllowedCpus();
  ASSERT_TRUE(all.ok()) << all.status();
  ASSERT_FALSE(all->empty());
  if (all->size() < 2) GTEST_SKIP() << "one CPU: nothing to confine to";
  const std::vector<int> last = {all->back()};

  // A thread started before the confinement, which reports its own mask
  // when asked, and then starts a thread of its own.
  std::atomic<pid_t> early_tid{0};
  std::atomic<bool> go{false};
  std::vector<int> child_cpus;
  std::thread early([&] {
    early_tid = static_cast<pid_t>(syscall(SYS_gettid));
    while (!go.load()) std::this_thread::yield();
    std::thread child([&] { child_cpus = CpusOf(0); });
    child.join();
  });
  while (early_tid.load() == 0) std::this_thread::yield();
  ASSERT_EQ(CpusOf(early_tid), *all);

  ASSERT_TRUE(ConfineProcess(last).ok());
  EXPECT_EQ(CpusOf(0), last);
  EXPECT_EQ(CpusOf(early_tid), last);
  go = true;
  early.join();
  EXPECT_EQ(child_cpus, last);

  ASSERT_TRUE(ConfineProcess(*all).ok());
  EXPECT_EQ(CpusOf(0), *all);
}

TEST(ConfineProcessTest, RefusesNoCpuAndImpossibleOnes) {
  EXPECT_THAT(ConfineProcess({}).message(), HasSubstr("no CPU given"));
  EXPECT_THAT(ConfineProcess({-1}).message(), HasSubstr("no CPU -1"));
  // The mask is unchanged after a refusal.
  const absl::StatusOr<std::vector<int>> before = AllowedCpus();
  ASSERT_TRUE(before.ok());
  EXPECT_FALSE(ConfineProcess({CPU_SETSIZE}).ok());
  EXPECT_EQ(*AllowedCpus(), *before);
}

}  // namespace
}  // namespace handlift::loadgen
