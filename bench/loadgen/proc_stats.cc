#include "loadgen/proc_stats.h"

#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

namespace handlift::loadgen {

ProcSample SampleProcess(int pid) {
  ProcSample s;
  const std::string dir = "/proc/" + std::to_string(pid);
  std::ifstream stat(dir + "/stat");
  std::string line;
  if (!std::getline(stat, line)) return s;
  // The command name (field 2) is in parentheses and may hold spaces: parse
  // after the last ')'. Fields 14 and 15 are utime and stime, in ticks.
  const size_t close = line.rfind(')');
  if (close == std::string::npos) return s;
  std::istringstream rest(line.substr(close + 2));
  std::string field;
  long long utime = -1, stime = -1;
  for (int i = 3; i <= 15 && rest >> field; ++i) {
    if (i == 14) utime = std::strtoll(field.c_str(), nullptr, 10);
    if (i == 15) stime = std::strtoll(field.c_str(), nullptr, 10);
  }
  if (utime < 0 || stime < 0) return s;
  const long ticks = sysconf(_SC_CLK_TCK);
  s.cpu_s = static_cast<double>(utime + stime) / static_cast<double>(ticks > 0 ? ticks : 100);
  std::ifstream status(dir + "/status");
  while (std::getline(status, line)) {
    auto kb = [&line](const char* key, double* out) {
      if (line.rfind(key, 0) != 0) return;
      std::istringstream v(line.substr(std::string(key).size()));
      double k = 0;
      if (v >> k) *out = k / 1024.0;
    };
    kb("VmRSS:", &s.rss_mb);
    kb("VmHWM:", &s.hwm_mb);
  }
  s.ok = true;
  return s;
}

double LoadAverage1() {
  std::ifstream f("/proc/loadavg");
  double v = -1;
  if (!(f >> v)) return -1;
  return v;
}

}  // namespace handlift::loadgen
