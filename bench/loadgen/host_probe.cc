#include "loadgen/host_probe.h"

#include <pthread.h>
#include <sched.h>
#include <time.h>

#include <algorithm>
#include <cerrno>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "loadgen/affinity.h"

namespace handlift::loadgen {

int64_t MonotonicNs() {
  timespec t{};
  clock_gettime(CLOCK_MONOTONIC, &t);
  return static_cast<int64_t>(t.tv_sec) * 1'000'000'000 + t.tv_nsec;
}

namespace {

void SleepUntil(int64_t deadline_ns) {
  const timespec d{static_cast<time_t>(deadline_ns / 1'000'000'000),
                   static_cast<long>(deadline_ns % 1'000'000'000)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &d, nullptr) == EINTR) {
  }
}

// Four independent multiply-add recurrences, 256 steps each: ~1000-2000
// cycles of floating-point work that no compiler may shorten (without -ffast-math
// the recurrences cannot be reassociated), and that touches no memory.
double WorkUnit(double seed) {
  double a = seed, b = seed + 1, c = seed + 2, d = seed + 3;
  for (int i = 0; i < 256; ++i) {
    a = a * 0.999999 + 1e-7;
    b = b * 0.999998 + 2e-7;
    c = c * 0.999997 + 3e-7;
    d = d * 0.999996 + 4e-7;
  }
  return a + b + c + d;
}

// The lowest real-time priority: above every normal task, below the
// kernel's own real-time threads (migration, watchdogs).
constexpr int kFifoPriority = 1;

}  // namespace

absl::StatusOr<std::unique_ptr<HostProbe>> HostProbe::Start(int64_t period_ns, int64_t threshold_ns,
                                                            const std::vector<int>& cpus) {
  if (period_ns <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("host probe: period must be > 0 ns, got ", period_ns));
  }
  if (threshold_ns < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("host probe: threshold must be >= 0 ns, got ", threshold_ns));
  }
  std::vector<int> probed = cpus;
  if (probed.empty()) {
    absl::StatusOr<std::vector<int>> allowed = AllowedCpus();
    if (!allowed.ok()) {
      return absl::FailedPreconditionError(
          absl::StrCat("host probe: ", allowed.status().message()));
    }
    probed = *std::move(allowed);
  }
  std::sort(probed.begin(), probed.end());
  probed.erase(std::unique(probed.begin(), probed.end()), probed.end());
  std::unique_ptr<HostProbe> probe(new HostProbe(period_ns, threshold_ns));
  for (int cpu : probed) {
    if (cpu < 0 || cpu >= CPU_SETSIZE) {
      return absl::InvalidArgumentError(absl::StrCat("host probe: no CPU ", cpu));
    }
    auto slot = std::make_unique<PerCpu>();
    slot->cpu = cpu;
    probe->slots_.push_back(std::move(slot));
  }
  for (auto& slot : probe->slots_) {
    probe->threads_.emplace_back([p = probe.get(), s = slot.get()] { p->Run(s); });
  }
  const int n = static_cast<int>(probe->threads_.size());
  while (probe->ready_.load() + probe->failed_.load() < n) SleepUntil(MonotonicNs() + 100'000);
  if (const int failed = probe->failed_.load(); failed > 0) {
    probe->Join();
    return absl::FailedPreconditionError(
        absl::StrCat("host probe: ", failed, " of ", n,
                     " CPUs refused a pinned SCHED_FIFO thread (needs root or CAP_SYS_NICE)"));
  }
  return probe;
}

void HostProbe::Run(PerCpu* slot) {
  cpu_set_t one;
  CPU_ZERO(&one);
  CPU_SET(slot->cpu, &one);
  sched_param param{};
  param.sched_priority = kFifoPriority;
  if (pthread_setaffinity_np(pthread_self(), sizeof one, &one) != 0 ||
      pthread_setschedparam(pthread_self(), SCHED_FIFO, &param) != 0) {
    failed_.fetch_add(1);
    return;
  }
  ready_.fetch_add(1);
  int64_t deadline = MonotonicNs();
  while (!stop_.load(std::memory_order_relaxed)) {
    deadline += period_ns_;
    SleepUntil(deadline);
    const int64_t now = MonotonicNs();
    const int64_t late = std::max<int64_t>(0, now - deadline);
    if (deadline >= count_from_ns_.load(std::memory_order_relaxed) &&
        deadline < count_until_ns_.load(std::memory_order_relaxed)) {
      ++slot->wakeups;
      slot->max_late_ns = std::max(slot->max_late_ns, late);
      if (late >= threshold_ns_) {
        ++slot->late_count;
        slot->late_total_ns += late;
        if (slot->late.size() < kMaxRecorded) slot->late.push_back({slot->cpu, deadline, late});
      }
      const int64_t work_start = MonotonicNs();
      sink_.store(WorkUnit(static_cast<double>(slot->wakeups & 7)), std::memory_order_relaxed);
      slot->work.Record(MonotonicNs() - work_start);
    }
    // After a long stall, resume on the period from now rather than wake
    // back to back for every deadline missed.
    if (late > period_ns_) deadline = now;
  }
}

void HostProbe::Join() {
  stop_.store(true);
  for (std::thread& t : threads_) {
    if (t.joinable()) t.join();
  }
}

HostProbe::~HostProbe() { Join(); }

HostProbeResult HostProbe::Stop() {
  Join();
  HostProbeResult r;
  r.cpus = static_cast<int>(slots_.size());
  for (const auto& slot : slots_) {
    r.wakeups += slot->wakeups;
    r.max_late_ns = std::max(r.max_late_ns, slot->max_late_ns);
    r.late_count += slot->late_count;
    r.late_total_ns += slot->late_total_ns;
    r.late.insert(r.late.end(), slot->late.begin(), slot->late.end());
    r.work.Merge(slot->work);
  }
  std::sort(r.late.begin(), r.late.end(), [](const LateWakeup& a, const LateWakeup& b) {
    return a.deadline_ns != b.deadline_ns ? a.deadline_ns < b.deadline_ns : a.cpu < b.cpu;
  });
  return r;
}

}  // namespace handlift::loadgen
