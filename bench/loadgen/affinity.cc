#include "loadgen/affinity.h"

#include <dirent.h>
#include <sched.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace handlift::loadgen {

absl::StatusOr<std::vector<int>> ParseCpuList(absl::string_view text) {
  auto bad = [&text](absl::string_view why) {
    return absl::InvalidArgumentError(absl::StrCat("CPU list '", text, "': ", why));
  };
  if (text.empty()) return bad("empty");
  std::vector<int> cpus;
  for (absl::string_view part : absl::StrSplit(text, ',')) {
    const std::vector<absl::string_view> ends = absl::StrSplit(part, absl::MaxSplits('-', 1));
    int lo = 0, hi = 0;
    if (!absl::SimpleAtoi(ends[0], &lo) || (ends.size() == 2 && !absl::SimpleAtoi(ends[1], &hi))) {
      return bad(absl::StrCat("'", part, "' is not a CPU number or a range N-M"));
    }
    if (ends.size() == 1) hi = lo;
    if (lo < 0 || hi >= CPU_SETSIZE) {
      return bad(absl::StrCat("'", part, "' is outside 0..", CPU_SETSIZE - 1));
    }
    if (hi < lo) return bad(absl::StrCat("'", part, "' is a range that ends before it starts"));
    for (int c = lo; c <= hi; ++c) cpus.push_back(c);
  }
  std::sort(cpus.begin(), cpus.end());
  cpus.erase(std::unique(cpus.begin(), cpus.end()), cpus.end());
  return cpus;
}

std::string FormatCpuList(const std::vector<int>& cpus) {
  std::string out;
  for (size_t i = 0; i < cpus.size();) {
    size_t j = i;
    while (j + 1 < cpus.size() && cpus[j + 1] == cpus[j] + 1) ++j;
    if (!out.empty()) out += ',';
    absl::StrAppend(&out, cpus[i]);
    if (j > i) absl::StrAppend(&out, "-", cpus[j]);
    i = j + 1;
  }
  return out;
}

absl::StatusOr<std::vector<int>> AllowedCpus() {
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof set, &set) != 0) {
    return absl::FailedPreconditionError(absl::StrCat("sched_getaffinity: ", std::strerror(errno)));
  }
  std::vector<int> cpus;
  for (int c = 0; c < CPU_SETSIZE; ++c) {
    if (CPU_ISSET(c, &set)) cpus.push_back(c);
  }
  return cpus;
}

absl::Status ConfineProcess(const std::vector<int>& cpus) {
  if (cpus.empty()) return absl::InvalidArgumentError("confine: no CPU given");
  cpu_set_t set;
  CPU_ZERO(&set);
  for (int c : cpus) {
    if (c < 0 || c >= CPU_SETSIZE) {
      return absl::InvalidArgumentError(absl::StrCat("confine: no CPU ", c));
    }
    CPU_SET(c, &set);
  }
  // Every thread, not only this one: gRPC may have started its own before.
  // Two passes, so a thread started by one set during the first is caught
  // by the second (it inherited its creator's mask, old or new).
  for (int pass = 0; pass < 2; ++pass) {
    DIR* dir = opendir("/proc/self/task");
    if (dir == nullptr) {
      return absl::FailedPreconditionError(
          absl::StrCat("confine: /proc/self/task: ", std::strerror(errno)));
    }
    absl::Status status;
    while (const dirent* e = readdir(dir)) {
      int tid = 0;
      if (!absl::SimpleAtoi(e->d_name, &tid)) continue;  // "." and ".."
      if (sched_setaffinity(tid, sizeof set, &set) != 0 && errno != ESRCH) {
        status = absl::FailedPreconditionError(absl::StrCat(
            "confine: thread ", tid, " to CPUs ", FormatCpuList(cpus), ": ", std::strerror(errno)));
        break;
      }
    }
    closedir(dir);
    if (!status.ok()) return status;
  }
  return absl::OkStatus();
}

}  // namespace handlift::loadgen
