// The load generator's account of other processes' CPU
// (bench/loadgen/proc_stats.h): the arithmetic over two samples, and that real
// processes' time is found, whether they were reaped between the samples or
// were still running.
#include "loadgen/proc_stats.h"

#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <ctime>
#include <vector>

#include "gtest/gtest.h"

namespace handlift::loadgen {
namespace {

ProcessesSample Sample(std::vector<ProcessesSample::Entry> entries) {
  ProcessesSample s;
  s.ok = true;
  s.processes = std::move(entries);
  return s;
}

TEST(OtherProcessesCpuTest, DifferencesNewcomersAndTheReapedAreCounted) {
  // 10 runs throughout; 20 ends and is reaped by 10 (whose children's time
  // takes its 3 s, 2 of them from before the start); 30 starts; 40 is
  // excluded (the server).
  const ProcessesSample start = Sample({{10, 5.0}, {20, 2.0}, {40, 100.0}});
  const ProcessesSample end = Sample({{10, 5.5 + 3.0}, {30, 0.7}, {40, 160.0}});
  EXPECT_DOUBLE_EQ(OtherProcessesCpuS(start, end, {40}), 0.5 + 1.0 + 0.7);
  // Not excluded, the server's minute counts too.
  EXPECT_DOUBLE_EQ(OtherProcessesCpuS(start, end, {}), 0.5 + 1.0 + 0.7 + 60.0);
  // A reused pid is one process gone and one new.
  EXPECT_DOUBLE_EQ(
      OtherProcessesCpuS(Sample({{7, 9.0}, {10, 1.0}}), Sample({{7, 0.25}, {10, 1.0 + 9.5}}), {}),
      0.25 + 0.5);
  // Never below zero (a process reaped by an excluded one is lost).
  EXPECT_DOUBLE_EQ(OtherProcessesCpuS(Sample({{10, 5.0}, {20, 2.0}}), Sample({{10, 5.0}}), {}),
                   0.0);
  EXPECT_EQ(OtherProcessesCpuS(ProcessesSample(), end, {}), -1);
  EXPECT_EQ(OtherProcessesCpuS(start, ProcessesSample(), {}), -1);
}

double CpuSeconds(clockid_t clock) {
  timespec ts{};
  clock_gettime(clock, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// Samples every process, then forks a child that spins kSpinS of its own
// CPU and returns once it has (spun), with the sample and the child. If
// `linger`, the child then waits to be killed, else it exits.
constexpr double kSpinS = 0.3;
struct Spun {
  ProcessesSample start;
  pid_t child = -1;
  bool spun = false;
};
Spun SampleThenSpin(bool linger) {
  Spun s;
  int done[2];
  if (pipe(done) != 0) return s;
  s.start = SampleAllProcesses();
  s.child = fork();
  if (s.child == 0) {
    while (CpuSeconds(CLOCK_PROCESS_CPUTIME_ID) < kSpinS) {
    }
    const char byte = 1;
    if (write(done[1], &byte, 1) != 1) _exit(2);
    if (linger) pause();
    _exit(0);
  }
  char byte = 0;
  s.spun = s.child > 0 && read(done[0], &byte, 1) == 1;
  close(done[0]);
  close(done[1]);
  return s;
}

TEST(OtherProcessesCpuTest, FindsAChildReapedBetweenTheSamples) {
  const Spun s = SampleThenSpin(/*linger=*/false);
  ASSERT_TRUE(s.start.ok);
  ASSERT_GT(s.child, 0);
  int status = 0;
  ASSERT_EQ(waitpid(s.child, &status, 0), s.child);
  ASSERT_TRUE(s.spun);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  const ProcessesSample end = SampleAllProcesses();
  // The child is gone; its time is this process's children's time.
  // (Other processes on the machine only add to the sum.)
  EXPECT_GE(OtherProcessesCpuS(s.start, end, {}), kSpinS - 0.01);
}

TEST(OtherProcessesCpuTest, FindsAProcessStartedSinceTheFirstSample) {
  const Spun s = SampleThenSpin(/*linger=*/true);
  ASSERT_TRUE(s.start.ok);
  ASSERT_GT(s.child, 0);
  const ProcessesSample end = SampleAllProcesses();
  kill(s.child, SIGKILL);
  waitpid(s.child, nullptr, 0);
  ASSERT_TRUE(s.spun);
  // Still running at the end: all of its time is new. This process is
  // excluded, as the generator excludes itself.
  EXPECT_GE(OtherProcessesCpuS(s.start, end, {static_cast<int>(getpid())}), kSpinS - 0.01);
}

}  // namespace
}  // namespace handlift::loadgen
