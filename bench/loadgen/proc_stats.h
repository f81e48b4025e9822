// Reading another process's CPU time and memory from /proc (Linux), and the
// machine's load average, for load reports on a shared machine.
#ifndef HANDLIFT_BENCH_LOADGEN_PROC_STATS_H_
#define HANDLIFT_BENCH_LOADGEN_PROC_STATS_H_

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

// The whole machine's CPU time since boot, from the "cpu" line of
// /proc/stat, seconds summed over all CPUs: busy (everything but idle and
// iowait), of which steal, and the total.
struct MachineSample {
  bool ok = false;
  double busy_s = 0, steal_s = 0, total_s = 0;
};
MachineSample SampleMachine();

// The pids of the kernel's DAMON threads (comm "kdamond.N"), found once by
// scanning /proc; empty if DAMON does not run. Their CPU comes from
// SampleProcess.
std::vector<int> FindKdamondThreads();

}  // namespace handlift::loadgen

#endif  // HANDLIFT_BENCH_LOADGEN_PROC_STATS_H_
