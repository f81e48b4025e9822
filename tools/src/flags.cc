#include "flags.h"

#include <charconv>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"

namespace handlift::tools {

absl::StatusOr<Flags> Flags::Parse(const std::vector<std::string>& args,
                                   const std::vector<FlagSpec>& spec) {
  Flags flags;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (arg == "--help" || arg == "-h") {
      flags.help_ = true;
      continue;
    }
    if (arg.size() < 3 || arg.compare(0, 2, "--") != 0) {
      return absl::InvalidArgumentError(absl::StrCat("unexpected argument '", arg, "'"));
    }
    std::string name = arg.substr(2);
    std::optional<std::string> value;
    if (const size_t eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name.resize(eq);
    }
    const FlagSpec* s = nullptr;
    for (const FlagSpec& f : spec) {
      if (f.name == name) s = &f;
    }
    if (s == nullptr) return absl::InvalidArgumentError(absl::StrCat("unknown flag --", name));
    if (flags.values_.count(name)) {
      return absl::InvalidArgumentError(absl::StrCat("flag --", name, " given twice"));
    }
    if (s->takes_value) {
      if (!value) {
        if (i + 1 >= args.size() || (args[i + 1].size() > 2 && args[i + 1].rfind("--", 0) == 0)) {
          return absl::InvalidArgumentError(absl::StrCat("flag --", name, " needs a value"));
        }
        value = args[++i];
      }
      if (value->empty()) {
        return absl::InvalidArgumentError(absl::StrCat("flag --", name, " needs a value"));
      }
    } else if (value) {
      return absl::InvalidArgumentError(absl::StrCat("flag --", name, " takes no value"));
    }
    flags.values_[name] = value.value_or("");
  }
  return flags;
}

bool Flags::Has(absl::string_view name) const { return values_.find(name) != values_.end(); }

std::string Flags::Get(absl::string_view name, absl::string_view fallback) const {
  auto it = values_.find(name);
  return it == values_.end() ? std::string(fallback) : it->second;
}

absl::StatusOr<std::string> Flags::Required(absl::string_view name) const {
  auto it = values_.find(name);
  if (it == values_.end()) {
    return absl::InvalidArgumentError(absl::StrCat("missing required flag --", name));
  }
  return it->second;
}

absl::StatusOr<int64_t> Flags::Int(absl::string_view name, int64_t fallback, int64_t min,
                                   int64_t max) const {
  if (!Has(name)) return fallback;
  const std::string v = Get(name);
  int64_t out = 0;
  const auto [ptr, ec] = std::from_chars(v.data(), v.data() + v.size(), out);
  if (ec != std::errc() || ptr != v.data() + v.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--", name, " must be an integer, got '", v, "'"));
  }
  if (out < min || out > max) {
    return absl::InvalidArgumentError(
        absl::StrCat("--", name, " must be in [", min, ", ", max, "], got ", out));
  }
  return out;
}

namespace {
bool ParseNumber(absl::string_view s, double* out) {
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), *out);
  return ec == std::errc() && ptr == s.data() + s.size() && std::isfinite(*out);
}
}  // namespace

absl::StatusOr<double> Flags::Double(absl::string_view name, double fallback, double min,
                                     double max) const {
  if (!Has(name)) return fallback;
  const std::string v = Get(name);
  double out = 0;
  if (!ParseNumber(v, &out)) {
    return absl::InvalidArgumentError(absl::StrCat("--", name, " must be a number, got '", v, "'"));
  }
  if (out < min || out > max) {
    return absl::InvalidArgumentError(
        absl::StrCat("--", name, " must be in [", min, ", ", max, "], got ", v));
  }
  return out;
}

absl::StatusOr<std::vector<double>> Flags::DoubleList(absl::string_view name,
                                                      absl::string_view fallback, double min,
                                                      double max) const {
  const std::string v = Get(name, fallback);
  std::vector<double> out;
  for (absl::string_view part : absl::StrSplit(v, ',')) {
    double d = 0;
    if (!ParseNumber(part, &d) || d < min || d > max) {
      return absl::InvalidArgumentError(absl::StrCat("--", name, " must be a comma-separated list ",
                                                     "of numbers in [", min, ", ", max, "], got '",
                                                     v, "'"));
    }
    out.push_back(d);
  }
  return out;
}

absl::StatusOr<std::vector<std::string>> Flags::WordList(
    absl::string_view name, absl::string_view fallback,
    const std::vector<std::string>& allowed) const {
  const std::string v = Get(name, fallback);
  std::vector<std::string> out;
  for (absl::string_view part : absl::StrSplit(v, ',')) {
    bool ok = false;
    for (const std::string& a : allowed) ok = ok || a == part;
    if (!ok) {
      return absl::InvalidArgumentError(
          absl::StrCat("--", name, " takes a comma-separated list of ", absl::StrJoin(allowed, "|"),
                       ", got '", v, "'"));
    }
    out.emplace_back(part);
  }
  return out;
}

absl::StatusOr<std::string> Flags::Choice(absl::string_view name, absl::string_view fallback,
                                          const std::vector<std::string>& allowed) const {
  const std::string v = Get(name, fallback);
  for (const std::string& a : allowed) {
    if (a == v) return v;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("--", name, " must be ", absl::StrJoin(allowed, " or "), ", got '", v, "'"));
}

}  // namespace handlift::tools
