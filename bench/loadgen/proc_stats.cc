#include "loadgen/proc_stats.h"

#include <dirent.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "loadgen/host_probe.h"

namespace handlift::loadgen {
namespace {

// If `line` is "<key> <n> kB" (a /proc status or smaps line), its n in MiB
// into *mib.
bool MibOfKbLine(const std::string& line, const std::string& key, double* mib) {
  if (line.rfind(key, 0) != 0) return false;
  std::istringstream v(line.substr(key.size()));
  double kb = 0;
  if (!(v >> kb)) return false;
  *mib = kb / 1024.0;
  return true;
}

// Seconds per clock tick of /proc/PID/stat and /proc/stat.
double TickSeconds() {
  const long ticks = sysconf(_SC_CLK_TCK);
  return 1.0 / static_cast<double>(ticks > 0 ? ticks : 100);
}

// Fields 14-17 of /proc/PID/stat, in ticks: utime, stime, cutime, cstime.
struct StatTimes {
  long long utime = 0, stime = 0, cutime = 0, cstime = 0;
};
bool ReadStatTimes(const std::string& pid_dir, StatTimes* out) {
  std::ifstream stat(pid_dir + "/stat");
  std::string line;
  if (!std::getline(stat, line)) return false;
  // The command name (field 2) is in parentheses and may hold spaces: parse
  // after the last ')'.
  const size_t close = line.rfind(')');
  if (close == std::string::npos || close + 2 > line.size()) return false;
  std::istringstream rest(line.substr(close + 2));
  std::string field;
  long long* const wanted[4] = {&out->utime, &out->stime, &out->cutime, &out->cstime};
  int read = 0;
  for (int i = 3; i <= 17 && rest >> field; ++i) {
    if (i >= 14) *wanted[read++] = std::strtoll(field.c_str(), nullptr, 10);
  }
  return read == 4;
}

// Calls f(pid, "/proc/PID") for every process listed in /proc; false if
// /proc cannot be read.
template <typename F>
bool ForEachProcess(F f) {
  DIR* proc = opendir("/proc");
  if (proc == nullptr) return false;
  while (const dirent* e = readdir(proc)) {
    char* end = nullptr;
    const long pid = std::strtol(e->d_name, &end, 10);
    if (end == e->d_name || *end != '\0') continue;
    f(static_cast<int>(pid), std::string("/proc/") + e->d_name);
  }
  closedir(proc);
  return true;
}

}  // namespace

ProcSample SampleProcess(int pid) {
  ProcSample s;
  const std::string dir = "/proc/" + std::to_string(pid);
  StatTimes t;
  if (!ReadStatTimes(dir, &t)) return s;
  s.cpu_s = static_cast<double>(t.utime + t.stime) * TickSeconds();
  std::ifstream status(dir + "/status");
  std::string line;
  while (std::getline(status, line)) {
    if (!MibOfKbLine(line, "VmRSS:", &s.rss_mb)) MibOfKbLine(line, "VmHWM:", &s.hwm_mb);
  }
  s.ok = true;
  return s;
}

double AnonHugePagesMb(int pid) {
  std::ifstream rollup("/proc/" + std::to_string(pid) + "/smaps_rollup");
  std::string line;
  double mib = -1;
  while (std::getline(rollup, line)) {
    if (MibOfKbLine(line, "AnonHugePages:", &mib)) return mib;
  }
  return -1;
}

double LoadAverage1() {
  std::ifstream f("/proc/loadavg");
  double v = -1;
  if (!(f >> v)) return -1;
  return v;
}

MachineSample SampleMachine() {
  MachineSample s;
  std::ifstream f("/proc/stat");
  std::string line;
  // user nice system idle iowait irq softirq steal (guest time is already
  // in user and nice).
  long long v[8] = {};
  bool have_total = false;
  while (std::getline(f, line)) {
    if (line.rfind("cpu", 0) != 0) break;  // the cpu lines come first
    if (line.size() > 3 && std::isdigit(static_cast<unsigned char>(line[3]))) {
      ++s.cpus;
    } else {
      std::istringstream fields(line.substr(3));
      have_total = true;
      for (long long& x : v) {
        if (!(fields >> x)) have_total = false;
      }
    }
  }
  if (!have_total || s.cpus == 0) return s;
  s.monotonic_ns = MonotonicNs();
  const double tick_s = TickSeconds();
  s.idle_s = static_cast<double>(v[3] + v[4]) * tick_s;
  s.steal_s = static_cast<double>(v[7]) * tick_s;
  s.ok = true;
  return s;
}

MachineCores CoresBetween(const MachineSample& start, const MachineSample& end) {
  MachineCores c;
  if (!start.ok || !end.ok || end.monotonic_ns <= start.monotonic_ns) return c;
  const double span_s = 1e-9 * static_cast<double>(end.monotonic_ns - start.monotonic_ns);
  c.ok = true;
  c.cpus = end.cpus;
  c.busy = std::clamp(c.cpus - (end.idle_s - start.idle_s) / span_s, 0.0,
                      static_cast<double>(c.cpus));
  c.steal = (end.steal_s - start.steal_s) / span_s;
  return c;
}

ProcessesSample SampleAllProcesses() {
  ProcessesSample out;
  const double tick_s = TickSeconds();
  const bool listed = ForEachProcess([&out, tick_s](int pid, const std::string& dir) {
    StatTimes t;
    if (!ReadStatTimes(dir, &t)) return;  // gone meanwhile
    out.processes.push_back(
        {pid, static_cast<double>(t.utime + t.stime + t.cutime + t.cstime) * tick_s});
  });
  std::sort(out.processes.begin(), out.processes.end(),
            [](const auto& a, const auto& b) { return a.pid < b.pid; });
  out.ok = listed && !out.processes.empty();
  return out;
}

double OtherProcessesCpuS(const ProcessesSample& start, const ProcessesSample& end,
                          const std::vector<int>& excluded) {
  if (!start.ok || !end.ok) return -1;
  auto counted = [&excluded](int pid) {
    return std::find(excluded.begin(), excluded.end(), pid) == excluded.end();
  };
  // Both lists are sorted by pid: walk them together.
  double sum = 0;
  size_t i = 0, j = 0;
  const auto& a = start.processes;
  const auto& b = end.processes;
  while (i < a.size() || j < b.size()) {
    if (j == b.size() || (i < a.size() && a[i].pid < b[j].pid)) {
      if (counted(a[i].pid)) sum -= a[i].cpu_s;  // gone: its time is now its reaper's
      ++i;
    } else if (i == a.size() || b[j].pid < a[i].pid) {
      if (counted(b[j].pid)) sum += b[j].cpu_s;  // new
      ++j;
    } else {
      // The same process, or a reused pid (one gone, one new): either way
      // the end's time less the start's.
      if (counted(a[i].pid)) sum += b[j].cpu_s - a[i].cpu_s;
      ++i;
      ++j;
    }
  }
  return std::max(0.0, sum);
}

std::vector<int> FindKdamondThreads() {
  std::vector<int> pids;
  ForEachProcess([&pids](int pid, const std::string& dir) {
    std::ifstream comm(dir + "/comm");
    std::string name;
    if (std::getline(comm, name) && name.rfind("kdamond", 0) == 0) pids.push_back(pid);
  });
  return pids;
}

}  // namespace handlift::loadgen
