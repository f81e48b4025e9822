// How late this machine runs a thread that nothing in the system can
// preempt: one real-time thread per CPU, pinned, waking on a fixed period.
//
// On a virtual machine the hypervisor may not run a vCPU for milliseconds
// (it was halted and the host was slow to wake it, or the whole VM was
// paused). The guest cannot see this as steal time unless the hypervisor
// reports it, and some do not; the load tests' tails then look like the
// server's. A SCHED_FIFO thread is not delayed by other tasks of the guest,
// only by its kernel's sections that cannot be preempted (interrupts off,
// or kernel code on a non-preemptible kernel: usually well under a
// millisecond), so a wake-up far past its deadline means the CPU was not
// running the guest.
// Linux only.
#ifndef HANDLIFT_BENCH_LOADGEN_HOST_PROBE_H_
#define HANDLIFT_BENCH_LOADGEN_HOST_PROBE_H_

#include <atomic>
#include <cstdint>
#include <memory>
#include <thread>
#include <vector>

#include "absl/status/statusor.h"
#include "loadgen/histogram.h"

namespace handlift::loadgen {

// CLOCK_MONOTONIC now, in ns: the clock of the probe's deadlines (on Linux
// also std::chrono::steady_clock's).
int64_t MonotonicNs();

// One wake-up at least the threshold late.
struct LateWakeup {
  int cpu = 0;
  int64_t deadline_ns = 0;  // CLOCK_MONOTONIC (std::chrono::steady_clock)
  int64_t late_ns = 0;
};

struct HostProbeResult {
  int cpus = 0;         // threads run, one per CPU probed
  int64_t wakeups = 0;  // all threads'
  int64_t max_late_ns = 0;
  int64_t late_count = 0;        // wake-ups at least the threshold late
  int64_t late_total_ns = 0;     // their lateness, summed
  std::vector<LateWakeup> late;  // the first kMaxRecorded of them, by deadline
  // After each counted wake-up the thread times a fixed piece of arithmetic
  // (~0.6 us on the project's machine): how fast the host runs the CPU (its other hyperthread,
  // clock, or preemption) against another window's.
  Histogram work;
};

// Runs from Start to Stop, counting from CountFrom until CountUntil: started
// before a load test's measured window (starting threads takes a while),
// counting over the window.
class HostProbe {
 public:
  static constexpr size_t kMaxRecorded = 100000;  // per CPU

  // Starts one thread per CPU of `cpus` (empty: of the calling thread's
  // affinity mask), each pinned there and waking every period_ns. FailedPrecondition
  // if the kernel refuses SCHED_FIFO or the pinning (SCHED_FIFO needs root or
  // CAP_SYS_NICE, and real-time budget in the cgroup): without it the
  // lateness would include the guest's own scheduling, which is what the load
  // test measures, so nothing runs. InvalidArgument unless 0 < period_ns and
  // 0 <= threshold_ns.
  static absl::StatusOr<std::unique_ptr<HostProbe>> Start(int64_t period_ns, int64_t threshold_ns,
                                                          const std::vector<int>& cpus = {});
  // Stops and joins the threads if Stop was not called.
  ~HostProbe();
  HostProbe(const HostProbe&) = delete;
  HostProbe& operator=(const HostProbe&) = delete;

  // Wake-ups due before monotonic_ns are not counted (none are until this
  // is called). Thread-safe, cheap: an atomic store.
  void CountFrom(int64_t monotonic_ns) { count_from_ns_.store(monotonic_ns); }
  // Nor are those due at or after monotonic_ns: the window's end, so the
  // counts stop with it, not at Stop(), which comes after the window's other
  // samples. Thread-safe, cheap.
  void CountUntil(int64_t monotonic_ns) { count_until_ns_.store(monotonic_ns); }

  // Stops and joins the threads; what they counted. Call once.
  HostProbeResult Stop();

  int64_t period_ns() const { return period_ns_; }
  int64_t threshold_ns() const { return threshold_ns_; }

 private:
  struct PerCpu {
    int cpu = 0;
    // Written by its thread only; read after the join.
    int64_t wakeups = 0, max_late_ns = 0, late_count = 0, late_total_ns = 0;
    std::vector<LateWakeup> late;
    Histogram work;
  };
  HostProbe(int64_t period_ns, int64_t threshold_ns)
      : period_ns_(period_ns), threshold_ns_(threshold_ns) {}
  void Run(PerCpu* slot);
  void Join();

  const int64_t period_ns_, threshold_ns_;
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> count_from_ns_{INT64_MAX};
  std::atomic<int64_t> count_until_ns_{INT64_MAX};
  std::atomic<double> sink_{0};  // keeps the work units' results alive
  std::atomic<int> ready_{0}, failed_{0};
  std::vector<std::unique_ptr<PerCpu>> slots_;
  std::vector<std::thread> threads_;
};

}  // namespace handlift::loadgen

#endif  // HANDLIFT_BENCH_LOADGEN_HOST_PROBE_H_
