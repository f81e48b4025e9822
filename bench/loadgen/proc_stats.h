// Reading another process's CPU time and memory from /proc (Linux), and the
// machine's load average, for load reports on a shared machine.
#ifndef HANDLIFT_BENCH_LOADGEN_PROC_STATS_H_
#define HANDLIFT_BENCH_LOADGEN_PROC_STATS_H_

#include <cstdint>
#include <vector>

namespace handlift::loadgen {

struct ProcSample {
  bool ok = false;      // false if the process or its files could not be read
  double cpu_s = 0;     // utime + stime of /proc/PID/stat, seconds (all threads)
  double rss_mb = 0;    // VmRSS of /proc/PID/status, MiB
  double hwm_mb = 0;    // VmHWM (peak RSS), MiB
};
ProcSample SampleProcess(int pid);

// The process's anonymous memory on transparent huge pages (AnonHugePages of
// /proc/PID/smaps_rollup), MiB; -1 if unreadable. Reading it walks the
// process's page tables, so it is sampled once, at the window's end.
double AnonHugePagesMb(int pid);

// The 1-minute load average of /proc/loadavg (-1 if unreadable).
double LoadAverage1();

// The whole machine's CPU time since boot, from /proc/stat: idle (with
// iowait) and steal, seconds summed over all CPUs, the CPUs it lists, and
// when it was read (CLOCK_MONOTONIC). Busy time over a span is taken as
// cpus x span - idle: the kernel measures idle time on entry and exit (NOHZ
// idle accounting) but samples the busy fields at each tick, and a
// timer-paced load aliases with the tick (0.3 ms of work in every 1 ms for
// 1 s, 0.31 s of CPU, read as 0.000, 1.000 and 0.030 s busy in three tries).
struct MachineSample {
  bool ok = false;
  double idle_s = 0, steal_s = 0;
  int cpus = 0;
  int64_t monotonic_ns = 0;
};
MachineSample SampleMachine();
// The machine's average use between two samples, in cores; ok is false (and
// the rest 0) unless both samples are ok and in order.
struct MachineCores {
  bool ok = false;
  int cpus = 0;
  double busy = 0;  // 0..cpus
  double steal = 0;
};
MachineCores CoresBetween(const MachineSample& start, const MachineSample& end);

// The pids of the kernel's DAMON threads (comm "kdamond.N"), found once by
// scanning /proc; empty if DAMON does not run. Their CPU comes from
// SampleProcess.
std::vector<int> FindKdamondThreads();

}  // namespace handlift::loadgen

#endif  // HANDLIFT_BENCH_LOADGEN_PROC_STATS_H_
