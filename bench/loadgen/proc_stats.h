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

// Every process's CPU time, its own and its reaped children's (utime +
// stime + cutime + cstime of /proc/PID/stat), to measure what other processes
// ran from their own accounts rather than from /proc/stat's idle time, which
// counts much of the busy time of rapidly sleeping and waking tasks as idle
// on some kernels (docs/performance.md, sessions 23-24). Reads every
// /proc/PID/stat: about a millisecond with a hundred processes.
struct ProcessesSample {
  struct Entry {
    int pid = 0;
    double cpu_s = 0;  // own and reaped children's CPU, seconds
  };
  bool ok = false;
  std::vector<Entry> processes;  // sorted by pid
};
ProcessesSample SampleAllProcesses();

// The CPU seconds that processes other than `excluded` used between two
// samples. A process in both counts its difference; one started since, all
// of its time; one gone by `end` counts through whoever reaped it (its time
// moves into the reaper's children's time), so its time at `start` is taken
// off. (A reused pid is one process gone and one new: the same difference.)
// (Unreaped, a process is still listed, with its times.) Lost: the time of
// a process reaped by an excluded one (the servers and the generator start
// none) or by a parent ignoring SIGCHLD. -1 unless both samples are ok.
double OtherProcessesCpuS(const ProcessesSample& start, const ProcessesSample& end,
                          const std::vector<int>& excluded);

// The pids of the kernel's DAMON threads (comm "kdamond.N"), found once by
// scanning /proc; empty if DAMON does not run. Their CPU comes from
// SampleProcess.
std::vector<int> FindKdamondThreads();

}  // namespace handlift::loadgen

#endif  // HANDLIFT_BENCH_LOADGEN_PROC_STATS_H_
