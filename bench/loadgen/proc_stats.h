// Reading another process's CPU time and memory from /proc (Linux), and the
// machine's load average, for load reports on a shared machine.
#ifndef HANDLIFT_BENCH_LOADGEN_PROC_STATS_H_
#define HANDLIFT_BENCH_LOADGEN_PROC_STATS_H_

namespace handlift::loadgen {

struct ProcSample {
  bool ok = false;      // false if the process or its files could not be read
  double cpu_s = 0;     // utime + stime of /proc/PID/stat, seconds (all threads)
  double rss_mb = 0;    // VmRSS of /proc/PID/status, MiB
  double hwm_mb = 0;    // VmHWM (peak RSS), MiB
};
ProcSample SampleProcess(int pid);

// The 1-minute load average of /proc/loadavg (-1 if unreadable).
double LoadAverage1();

}  // namespace handlift::loadgen

#endif  // HANDLIFT_BENCH_LOADGEN_PROC_STATS_H_
