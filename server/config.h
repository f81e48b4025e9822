// handlift-server's command line and environment: every flag --name has an
// environment variable HANDLIFT_NAME (upper case, '-' -> '_'); flags win.
#ifndef HANDLIFT_SERVER_CONFIG_H_
#define HANDLIFT_SERVER_CONFIG_H_

#include <functional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "server/server.h"

namespace handlift::server {

struct ParsedConfig {
  ServerOptions options;
  bool help = false;
  // Process-wide, so not a ServerOptions (servers embedded in tests keep
  // the library's default, which checks). Debian's abseil is built without
  // NDEBUG, so detection is on unless turned off: it costs a global lock per
  // acquisition of every absl::Mutex, gRPC's included.
  bool mutex_deadlock_detection = false;
};

// `getenv` returns null for an unset variable. Errors name the flag (or the
// variable) and the bad value.
absl::StatusOr<ParsedConfig> ParseConfig(const std::vector<std::string>& args,
                                         const std::function<const char*(const char*)>& getenv);

std::string UsageText();

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_CONFIG_H_
