#include "server/log.h"

#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdio>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"

namespace handlift::server {
namespace {

std::atomic<int> g_level{static_cast<int>(LogLevel::kInfo)};

const char* LevelName(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug:
      return "debug";
    case LogLevel::kInfo:
      return "info";
    case LogLevel::kWarn:
      return "warn";
    case LogLevel::kError:
      return "error";
    case LogLevel::kOff:
      return "off";
  }
  return "?";
}

void AppendJsonString(std::string* out, absl::string_view s) {
  out->push_back('"');
  for (unsigned char c : s) {
    switch (c) {
      case '"':
        out->append("\\\"");
        break;
      case '\\':
        out->append("\\\\");
        break;
      case '\n':
        out->append("\\n");
        break;
      case '\r':
        out->append("\\r");
        break;
      case '\t':
        out->append("\\t");
        break;
      default:
        if (c < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof(buf), "\\u%04x", c);
          out->append(buf);
        } else {
          out->push_back(static_cast<char>(c));
        }
    }
  }
  out->push_back('"');
}

struct ValueAppender {
  std::string* out;
  void operator()(const std::string& s) const { AppendJsonString(out, s); }
  void operator()(int64_t v) const { absl::StrAppend(out, v); }
  void operator()(double v) const {
    if (std::isfinite(v)) {
      absl::StrAppend(out, v);
    } else {
      out->append("null");  // JSON has no NaN/Inf
    }
  }
  void operator()(bool v) const { out->append(v ? "true" : "false"); }
};

}  // namespace

bool ParseLogLevel(absl::string_view s, LogLevel* out) {
  const std::string l = absl::AsciiStrToLower(s);
  if (l == "debug")
    *out = LogLevel::kDebug;
  else if (l == "info")
    *out = LogLevel::kInfo;
  else if (l == "warn" || l == "warning")
    *out = LogLevel::kWarn;
  else if (l == "error")
    *out = LogLevel::kError;
  else if (l == "off")
    *out = LogLevel::kOff;
  else
    return false;
  return true;
}

void SetLogLevel(LogLevel level) { g_level.store(static_cast<int>(level)); }

bool LogEnabled(LogLevel level) {
  return level != LogLevel::kOff &&
         static_cast<int>(level) >= g_level.load(std::memory_order_relaxed);
}

std::string FormatLogLine(LogLevel level, absl::string_view event,
                          std::initializer_list<LogField> fields) {
  std::string line = "{\"ts\":";
  AppendJsonString(&line,
                   absl::FormatTime("%Y-%m-%dT%H:%M:%E6SZ", absl::Now(), absl::UTCTimeZone()));
  absl::StrAppend(&line, ",\"level\":\"", LevelName(level), "\",\"event\":");
  AppendJsonString(&line, event);
  for (const LogField& f : fields) {
    line.push_back(',');
    AppendJsonString(&line, f.key);
    line.push_back(':');
    std::visit(ValueAppender{&line}, f.value);
  }
  line.push_back('}');
  return line;
}

void Log(LogLevel level, absl::string_view event, std::initializer_list<LogField> fields) {
  if (!LogEnabled(level)) return;
  std::string line = FormatLogLine(level, event, fields);
  line.push_back('\n');
  // One write(2) per line: concurrent lines never interleave (pipes/files
  // with O_APPEND, lines < PIPE_BUF in practice).
  ssize_t unused = ::write(STDERR_FILENO, line.data(), line.size());
  (void)unused;
}

}  // namespace handlift::server
