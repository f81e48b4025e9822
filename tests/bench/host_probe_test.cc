// The load generator's host probe (bench/loadgen/host_probe.h): what it
// counts, and that it sees a CPU taken from it. The CPU is taken by a
// higher-priority real-time thread here, standing in for a hypervisor.
#include "loadgen/host_probe.h"
#include "loadgen/proc_stats.h"

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <thread>
#include <vector>

#include "gtest/gtest.h"

namespace handlift::loadgen {
namespace {

// The CPUs this process may run on, found out independently of the probe.
std::vector<int> AllowedCpus() {
  cpu_set_t set;
  CPU_ZERO(&set);
  std::vector<int> cpus;
  if (sched_getaffinity(0, sizeof set, &set) != 0) return cpus;
  for (int cpu = 0; cpu < CPU_SETSIZE; ++cpu) {
    if (CPU_ISSET(cpu, &set)) cpus.push_back(cpu);
  }
  return cpus;
}

// Whether this process may run SCHED_FIFO threads at all, found out on a
// thread of its own, independently of the probe.
bool MayUseFifo() {
  bool ok = false;
  std::thread t([&ok] {
    sched_param p{};
    p.sched_priority = 1;
    ok = pthread_setschedparam(pthread_self(), SCHED_FIFO, &p) == 0;
  });
  t.join();
  return ok;
}

// The probe, or a skip when the process may not use SCHED_FIFO (then Start
// must have refused with FailedPrecondition, which is checked).
#define START_OR_SKIP(probe, period_ns, threshold_ns)                                \
  auto probe##_or = HostProbe::Start(period_ns, threshold_ns);                       \
  if (!MayUseFifo()) {                                                               \
    ASSERT_FALSE(probe##_or.ok());                                                   \
    EXPECT_EQ(probe##_or.status().code(), absl::StatusCode::kFailedPrecondition)     \
        << probe##_or.status();                                                      \
    GTEST_SKIP() << "no SCHED_FIFO for this process (not root): the probe refused, " \
                    "as it should";                                                  \
  }                                                                                  \
  ASSERT_TRUE(probe##_or.ok()) << probe##_or.status();                               \
  std::unique_ptr<HostProbe> probe = *std::move(probe##_or)

TEST(HostProbeTest, RejectsABadPeriodOrThreshold) {
  EXPECT_EQ(HostProbe::Start(0, 1'000'000).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(HostProbe::Start(-5, 1'000'000).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(HostProbe::Start(1'000'000, -1).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(HostProbeTest, ThresholdZeroRecordsEveryCountedWakeup) {
  START_OR_SKIP(probe, 1'000'000, 0);
  const int64_t from = MonotonicNs();
  probe->CountFrom(from);
  std::this_thread::sleep_for(std::chrono::milliseconds(60));
  const HostProbeResult r = probe->Stop();
  EXPECT_EQ(r.cpus, static_cast<int>(AllowedCpus().size()));
  // ~60 a CPU at 1 ms; far fewer only if the machine is badly overloaded.
  EXPECT_GE(r.wakeups, 10 * r.cpus);
  EXPECT_LE(r.wakeups, 70 * r.cpus);
  EXPECT_EQ(r.late_count, r.wakeups);
  ASSERT_EQ(static_cast<int64_t>(r.late.size()), r.wakeups);
  int64_t total = 0, max = 0;
  for (size_t i = 0; i < r.late.size(); ++i) {
    const LateWakeup& w = r.late[i];
    EXPECT_GE(w.deadline_ns, from);
    EXPECT_GE(w.late_ns, 0);
    EXPECT_GE(w.cpu, 0);
    if (i > 0) {
      EXPECT_LE(r.late[i - 1].deadline_ns, w.deadline_ns);
    }
    total += w.late_ns;
    max = std::max(max, w.late_ns);
  }
  EXPECT_EQ(r.late_total_ns, total);
  EXPECT_EQ(r.max_late_ns, max);
  // One work unit timed per counted wake-up; real work takes some time.
  EXPECT_EQ(r.work.count(), r.wakeups);
  EXPECT_GT(r.work.min_ns(), 0);
  EXPECT_LE(r.work.Quantile(0.5), r.work.max_ns());
}

TEST(HostProbeTest, CountsNothingBeforeCountFrom) {
  START_OR_SKIP(probe, 1'000'000, 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const HostProbeResult r = probe->Stop();
  EXPECT_EQ(r.wakeups, 0);
  EXPECT_EQ(r.late_count, 0);
  EXPECT_TRUE(r.late.empty());
  EXPECT_EQ(r.work.count(), 0);
}

TEST(HostProbeTest, CountsNothingDueFromCountUntilOn) {
  START_OR_SKIP(probe, 1'000'000, 0);
  const int64_t from = MonotonicNs();
  probe->CountFrom(from);
  std::this_thread::sleep_for(std::chrono::milliseconds(30));
  const int64_t until = MonotonicNs();
  probe->CountUntil(until);
  // Running on past the end, as the load generator does while it samples.
  std::this_thread::sleep_for(std::chrono::milliseconds(60));
  const HostProbeResult r = probe->Stop();
  // ~30 a CPU; 90 would mean the end was ignored.
  EXPECT_GE(r.wakeups, 5 * r.cpus);
  EXPECT_LE(r.wakeups, 35 * r.cpus);
  ASSERT_EQ(static_cast<int64_t>(r.late.size()), r.wakeups);
  for (const LateWakeup& w : r.late) {
    EXPECT_GE(w.deadline_ns, from);
    EXPECT_LT(w.deadline_ns, until);
  }
}

TEST(HostProbeTest, SeesACpuTakenFromIt) {
  const std::vector<int> cpus = AllowedCpus();
  ASSERT_FALSE(cpus.empty());
  const int cpu = cpus.front();
  START_OR_SKIP(probe, 1'000'000, 5'000'000);
  probe->CountFrom(MonotonicNs());
  std::this_thread::sleep_for(std::chrono::milliseconds(10));
  // A real-time thread one priority above the probe's holds `cpu` for 30 ms
  // without sleeping, as a hypervisor holding a vCPU would.
  constexpr int64_t kHoldNs = 30'000'000;
  std::atomic<int64_t> held_from{0}, held_to{0};
  std::atomic<bool> started{false};
  std::thread hog([&] {
    cpu_set_t one;
    CPU_ZERO(&one);
    CPU_SET(cpu, &one);
    sched_param p{};
    p.sched_priority = 2;
    const bool ok = pthread_setaffinity_np(pthread_self(), sizeof one, &one) == 0 &&
                    pthread_setschedparam(pthread_self(), SCHED_FIFO, &p) == 0;
    started.store(ok);
    if (!ok) return;
    const int64_t t0 = MonotonicNs();
    held_from.store(t0);
    while (MonotonicNs() - t0 < kHoldNs) {
    }
    held_to.store(MonotonicNs());
  });
  hog.join();
  if (!started.load()) {
    GTEST_SKIP() << "no thread may run above the probe's real-time priority here "
                    "(RLIMIT_RTPRIO?)";
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const HostProbeResult r = probe->Stop();
  // The probe's thread on that CPU was due within a period of the hold's
  // start (or during it) and woke only when the hold ended.
  bool seen = false;
  for (const LateWakeup& w : r.late) {
    EXPECT_GE(w.late_ns, 5'000'000);
    if (w.cpu == cpu && w.deadline_ns <= held_from.load() + 1'000'000 &&
        w.deadline_ns + w.late_ns >= held_to.load()) {
      EXPECT_GE(w.late_ns, kHoldNs - 2'000'000);
      seen = true;
    }
  }
  EXPECT_TRUE(seen) << r.late.size() << " late wake-ups, none on cpu " << cpu << " during the hold";
  EXPECT_GE(r.max_late_ns, kHoldNs - 2'000'000);
  EXPECT_GE(r.late_count, 1);
}

double ProcessCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// The load report's busy cores (proc_stats.h): a timer-paced load, as the
// generator's is, does its work between the kernel's ticks, which the busy
// fields of /proc/stat sample (they came out 11 % short for this pattern).
TEST(MachineSampleTest, BusyCoresCountWorkDoneBetweenTicks) {
  const MachineSample start = SampleMachine();
  ASSERT_TRUE(start.ok);
  EXPECT_EQ(start.cpus, static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN)));
  const double self_start = ProcessCpuSeconds();
  // 0.3 ms of work at the start of every millisecond, for 1 s.
  int64_t next = MonotonicNs();
  for (int i = 0; i < 1000; ++i) {
    next += 1'000'000;
    const int64_t work_end = MonotonicNs() + 300'000;
    while (MonotonicNs() < work_end) {
    }
    const timespec at{static_cast<time_t>(next / 1'000'000'000),
                      static_cast<long>(next % 1'000'000'000)};
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &at, nullptr);
  }
  const MachineSample end = SampleMachine();
  const double self = ProcessCpuSeconds() - self_start;
  const double span_s = 1e-9 * static_cast<double>(end.monotonic_ns - start.monotonic_ns);
  const MachineCores cores = CoresBetween(start, end);
  ASSERT_TRUE(cores.ok);
  const double busy = cores.busy;
  // At least this process's own work (other processes only add to it),
  // at most every CPU.
  EXPECT_GE(busy * span_s, 0.97 * self)
      << "busy " << busy << " cores over " << span_s << " s, this process alone " << self << " s";
  EXPECT_LE(busy, start.cpus);
  EXPECT_FALSE(CoresBetween(end, start).ok) << "samples out of order";
  EXPECT_EQ(CoresBetween(end, start).busy, 0);
}

}  // namespace
}  // namespace handlift::loadgen
