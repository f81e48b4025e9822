// Structured logs: one JSON object per line on stderr, e.g.
//   {"ts":"2026-12-13T11:20:01.123456Z","level":"info","event":"session_open",
//    "session":"3f2a...","user":"alice"}
// Thread-safe; a line is written with one write() so lines never interleave.
#ifndef HANDLIFT_SERVER_LOG_H_
#define HANDLIFT_SERVER_LOG_H_

#include <cstdint>
#include <initializer_list>
#include <string>
#include <variant>

#include "absl/strings/string_view.h"

namespace handlift::server {

enum class LogLevel : int { kDebug = 0, kInfo = 1, kWarn = 2, kError = 3, kOff = 4 };

// Parses "debug", "info", "warn", "error", "off"; false on anything else.
bool ParseLogLevel(absl::string_view s, LogLevel* out);

// Process-wide minimum level (default kInfo).
void SetLogLevel(LogLevel level);
bool LogEnabled(LogLevel level);

struct LogField {
  using Value = std::variant<std::string, int64_t, double, bool>;
  LogField(absl::string_view k, absl::string_view v) : key(k), value(std::string(v)) {}
  LogField(absl::string_view k, const char* v) : key(k), value(std::string(v)) {}
  LogField(absl::string_view k, const std::string& v) : key(k), value(v) {}
  LogField(absl::string_view k, int v) : key(k), value(int64_t{v}) {}
  LogField(absl::string_view k, int64_t v) : key(k), value(v) {}
  LogField(absl::string_view k, uint64_t v) : key(k), value(static_cast<int64_t>(v)) {}
  LogField(absl::string_view k, uint32_t v) : key(k), value(int64_t{v}) {}
  LogField(absl::string_view k, double v) : key(k), value(v) {}
  LogField(absl::string_view k, bool v) : key(k), value(v) {}
  absl::string_view key;
  Value value;
};

// Writes one line if `level` is enabled.
void Log(LogLevel level, absl::string_view event, std::initializer_list<LogField> fields = {});

// The JSON line Log() would write, without the trailing newline (for tests).
std::string FormatLogLine(LogLevel level, absl::string_view event,
                          std::initializer_list<LogField> fields);

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_LOG_H_
