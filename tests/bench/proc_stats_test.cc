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

// Forks a child that spins `cpu_s` of its own CPU, writes a byte to `done`,
// then, if `linger`, waits to be killed, else exits.
pid_t Spinner(double cpu_s, int done, bool linger) {
  const pid_t pid = fork();
  if (pid != 0) return pid;
  while (CpuSeconds(CLOCK_PROCESS_CPUTIME_ID) < cpu_s) {
  }
  const char byte = 1;
  if (write(done, &byte, 1) != 1) _exit(2);
  if (linger) pause();
  _exit(0);
}

TEST(OtherProcessesCpuTest, FindsAChildReapedBetweenTheSamples) {
  int done[2];
  ASSERT_EQ(pipe(done), 0);
  const ProcessesSample start = SampleAllProcesses();
  ASSERT_TRUE(start.ok);
  const pid_t child = Spinner(0.3, done[1], /*linger=*/false);
  ASSERT_GT(child, 0);
  char byte = 0;
  ASSERT_EQ(read(done[0], &byte, 1), 1);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  const ProcessesSample end = SampleAllProcesses();
  // The child is gone; its time is this process's children's time.
  // (Other processes on the machine only add to the sum.)
  EXPECT_GE(OtherProcessesCpuS(start, end, {}), 0.29);
  close(done[0]);
  close(done[1]);
}

TEST(OtherProcessesCpuTest, FindsAProcessStartedSinceTheFirstSample) {
  int done[2];
  ASSERT_EQ(pipe(done), 0);
  const ProcessesSample start = SampleAllProcesses();
  ASSERT_TRUE(start.ok);
  const pid_t child = Spinner(0.3, done[1], /*linger=*/true);
  ASSERT_GT(child, 0);
  char byte = 0;
  ASSERT_EQ(read(done[0], &byte, 1), 1);
  const ProcessesSample end = SampleAllProcesses();
  kill(child, SIGKILL);
  waitpid(child, nullptr, 0);
  // Still running at the end: all of its time is new. This process is
  // excluded, as the generator excludes itself.
  EXPECT_GE(OtherProcessesCpuS(start, end, {static_cast<int>(getpid())}), 0.29);
  close(done[0]);
  close(done[1]);
}

}  // namespace
}  // namespace handlift::loadgen
