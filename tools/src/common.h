// Shared plumbing of the handlift subcommands: exit codes, error printing,
// profile loading, progress on a terminal.
#ifndef HANDLIFT_TOOLS_SRC_COMMON_H_
#define HANDLIFT_TOOLS_SRC_COMMON_H_

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "flags.h"
#include "handlift/core/hand_profile.h"
#include "handlift/core/joints.h"

namespace handlift::tools {

inline constexpr int kExitOk = 0;
inline constexpr int kExitDataError = 1;  // bad or unreadable input, failed frames with --strict
inline constexpr int kExitUsage = 2;      // bad command line

// A subcommand: its name, one-line summary, full usage text and entry point.
struct Command {
  const char* name;
  const char* summary;
  const char* usage;
  int (*run)(const std::vector<std::string>& args);
};
const std::vector<Command>& Commands();

// Prints "handlift <cmd>: <message>" and the usage to stderr; returns 2.
int UsageError(const Command& cmd, absl::string_view message);
// Prints "handlift <cmd>: error: <status message>" to stderr; returns 1.
int DataError(const Command& cmd, const absl::Status& status);

// Parses the flags of `cmd`, handling --help. Returns the flags, or sets
// *exit_code (0 after --help, 2 on a usage error) and returns nullopt.
std::optional<Flags> ParseFlagsOrExit(const Command& cmd, const std::vector<std::string>& args,
                                      const std::vector<FlagSpec>& spec, int* exit_code);

// --hand right|left (required unless `fallback` is given).
absl::StatusOr<Handedness> HandFlag(const Flags& flags, const char* fallback = nullptr);

// The profile to use: --profile FILE if given (which must be for `hand`),
// else HandProfile::DefaultAdult(hand). *source describes where it came from.
absl::StatusOr<HandProfile> LoadProfile(const Flags& flags, Handedness hand, std::string* source);

// A few lines describing a profile's lengths and angles (mm, degrees), for
// the calibrate and eval reports.
std::string DescribeProfile(const HandProfile& p);

// "1234 frames in 0.52 s (2373 frames/s)".
std::string Rate(int64_t frames, double seconds);

// A progress line on stderr, only when stderr is a terminal and the job is
// long; rate-limited, erased when done. Update() may be called from one
// thread at a time.
class Progress {
 public:
  Progress(absl::string_view what, int64_t total);
  ~Progress() { Finish(); }
  void Update(int64_t done);
  void Finish();

 private:
  std::string what_;
  int64_t total_;
  bool enabled_;
  bool shown_ = false;
  std::chrono::steady_clock::time_point start_, last_;
};

}  // namespace handlift::tools

#endif  // HANDLIFT_TOOLS_SRC_COMMON_H_
