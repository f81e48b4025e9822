// A small command-line parser for the handlift subcommands: `--name value`,
// `--name=value` and boolean `--name`. Unknown, repeated or valueless flags
// and positional arguments are usage errors (exit code 2).
#ifndef HANDLIFT_TOOLS_SRC_FLAGS_H_
#define HANDLIFT_TOOLS_SRC_FLAGS_H_

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace handlift::tools {

struct FlagSpec {
  std::string name;  // without the leading "--"
  bool takes_value = true;
};

class Flags {
 public:
  // Parses args (the words after the subcommand). InvalidArgument with a
  // message fit for the user on any usage error. "--help" / "-h" set help().
  static absl::StatusOr<Flags> Parse(const std::vector<std::string>& args,
                                     const std::vector<FlagSpec>& spec);

  bool help() const { return help_; }
  bool Has(absl::string_view name) const;
  // The flag's value, or `fallback` if it was not given.
  std::string Get(absl::string_view name, absl::string_view fallback = "") const;
  // InvalidArgument "missing required flag --name" if absent.
  absl::StatusOr<std::string> Required(absl::string_view name) const;
  // Typed values with range checks; `fallback` when absent.
  absl::StatusOr<int64_t> Int(absl::string_view name, int64_t fallback, int64_t min,
                              int64_t max) const;
  absl::StatusOr<double> Double(absl::string_view name, double fallback, double min,
                                double max) const;
  // A comma-separated list of numbers, e.g. "0,3,5".
  absl::StatusOr<std::vector<double>> DoubleList(absl::string_view name, absl::string_view fallback,
                                                 double min, double max) const;
  // A comma-separated list of words, each one of `allowed`.
  absl::StatusOr<std::vector<std::string>> WordList(absl::string_view name,
                                                    absl::string_view fallback,
                                                    const std::vector<std::string>& allowed) const;
  // One word of `allowed`.
  absl::StatusOr<std::string> Choice(absl::string_view name, absl::string_view fallback,
                                     const std::vector<std::string>& allowed) const;

 private:
  std::map<std::string, std::string, std::less<>> values_;
  bool help_ = false;
};

}  // namespace handlift::tools

#endif  // HANDLIFT_TOOLS_SRC_FLAGS_H_
