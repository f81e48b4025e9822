// Where the load generator's threads may run. On a machine the generator
// shares with the server it measures, its threads preempt the server's
// whenever a reply or a scheduled send wakes them; confining them to some of
// the CPUs leaves the server the others undisturbed, as a remote client
// would (docs/performance.md, session 18).
#ifndef HANDLIFT_BENCH_LOADGEN_AFFINITY_H_
#define HANDLIFT_BENCH_LOADGEN_AFFINITY_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace handlift::loadgen {

// A CPU list as taskset(1) and /proc's Cpus_allowed_list write it: "1",
// "0,2", "0-3,6". Sorted, without repeats. InvalidArgument naming the bad
// element on anything else (empty lists included).
absl::StatusOr<std::vector<int>> ParseCpuList(absl::string_view text);

// The inverse: "0-3,6".
std::string FormatCpuList(const std::vector<int>& cpus);

// The CPUs the calling thread may run on, ascending. FailedPrecondition if
// the kernel does not say.
absl::StatusOr<std::vector<int>> AllowedCpus();

// Sets the affinity of every thread of this process to `cpus`; the threads
// they start later inherit it, and a thread may still set its own (the host
// probe pins one thread to each CPU). Threads that end meanwhile are
// skipped. InvalidArgument if `cpus` is empty or holds a number no CPU set
// can; FailedPrecondition, naming the thread, if the kernel refuses one (a
// CPU outside the process's cpuset). Callers check `cpus` against
// AllowedCpus() first. Not safe to call from two threads at once.
absl::Status ConfineProcess(const std::vector<int>& cpus);

}  // namespace handlift::loadgen

#endif  // HANDLIFT_BENCH_LOADGEN_AFFINITY_H_
