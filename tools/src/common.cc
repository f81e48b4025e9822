#include "common.h"

#include <unistd.h>

#include <cstdio>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "handlift/io/profile_json.h"

namespace handlift::tools {

int UsageError(const Command& cmd, absl::string_view message) {
  std::fprintf(stderr, "handlift %s: %.*s\n\n%s", cmd.name, static_cast<int>(message.size()),
               message.data(), cmd.usage);
  return kExitUsage;
}

int DataError(const Command& cmd, const absl::Status& status) {
  std::fprintf(stderr, "handlift %s: error: %.*s\n", cmd.name,
               static_cast<int>(status.message().size()), status.message().data());
  return kExitDataError;
}

std::optional<Flags> ParseFlagsOrExit(const Command& cmd, const std::vector<std::string>& args,
                                      const std::vector<FlagSpec>& spec, int* exit_code) {
  absl::StatusOr<Flags> flags = Flags::Parse(args, spec);
  if (!flags.ok()) {
    *exit_code = UsageError(cmd, flags.status().message());
    return std::nullopt;
  }
  if (flags->help()) {
    std::fputs(cmd.usage, stdout);
    *exit_code = kExitOk;
    return std::nullopt;
  }
  return *std::move(flags);
}

absl::StatusOr<Handedness> HandFlag(const Flags& flags, const char* fallback) {
  std::string value;
  if (fallback != nullptr) {
    value = flags.Get("hand", fallback);
  } else {
    absl::StatusOr<std::string> v = flags.Required("hand");
    if (!v.ok()) return v.status();
    value = *v;
  }
  Handedness h;
  if (value != "right" && value != "left") {
    return absl::InvalidArgumentError(
        absl::StrCat("--hand must be right or left, got '", value, "'"));
  }
  ParseHandedness(value, &h);
  return h;
}

absl::StatusOr<HandProfile> LoadProfile(const Flags& flags, Handedness hand, std::string* source) {
  if (!flags.Has("profile")) {
    *source = absl::StrCat("the default adult ", HandednessName(hand), " hand");
    return HandProfile::DefaultAdult(hand);
  }
  const std::string path = flags.Get("profile");
  absl::StatusOr<HandProfile> p = io::ReadProfileJson(path);
  if (!p.ok()) return p.status();
  if (p->handedness != hand) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": the profile is for a ",
                                                   HandednessName(p->handedness),
                                                   " hand, but --hand is ", HandednessName(hand)));
  }
  *source = path;
  return p;
}

std::string DescribeProfile(const HandProfile& p) {
  constexpr double kDeg = 180 / 3.14159265358979323846;
  std::string s = absl::StrFormat(
      "  hand %s; kappa thumb/index/little %.1f/%.1f/%.1f mm; lambda %.3f, rho %.3f; "
      "palm angle %.1f deg\n  bones (mm):",
      HandednessName(p.handedness), 1000 * p.kappa_thumb, 1000 * p.kappa_index,
      1000 * p.kappa_little, p.lambda, p.rho, p.palm_angle * kDeg);
  static constexpr const char* kFinger[] = {"thumb", "index", "middle", "ring", "pinky"};
  for (int f = 0; f < kNumFingers; ++f) {
    absl::StrAppendFormat(&s, " %s", kFinger[f]);
    for (int k = 0; k < NumBones(f); ++k) {
      absl::StrAppendFormat(&s, "%s%.1f", k ? "/" : " ", 1000 * p.bone_length[f][k]);
    }
    if (f + 1 < kNumFingers) s += ";";
  }
  absl::StrAppendFormat(&s, "\n  thumb CMC (mm): %.1f %.1f %.1f\n", 1000 * p.thumb_cmc.x(),
                        1000 * p.thumb_cmc.y(), 1000 * p.thumb_cmc.z());
  return s;
}

std::string Rate(int64_t frames, double seconds) {
  return absl::StrFormat("%d frames in %.3f s (%.0f frames/s)", frames, seconds,
                         seconds > 0 ? static_cast<double>(frames) / seconds : 0.0);
}

Progress::Progress(absl::string_view what, int64_t total)
    : what_(what),
      total_(total),
      enabled_(total >= 2000 && ::isatty(STDERR_FILENO) == 1),
      start_(std::chrono::steady_clock::now()),
      last_(start_) {}

void Progress::Update(int64_t done) {
  if (!enabled_) return;
  const auto now = std::chrono::steady_clock::now();
  if (now - last_ < std::chrono::milliseconds(200) && done < total_) return;
  last_ = now;
  const double s = std::chrono::duration<double>(now - start_).count();
  std::fprintf(stderr, "\r%s: %lld/%lld frames (%.0f%%), %.1f s ", what_.c_str(),
               static_cast<long long>(done), static_cast<long long>(total_),
               100.0 * static_cast<double>(done) / static_cast<double>(total_), s);
  std::fflush(stderr);
  shown_ = true;
}

void Progress::Finish() {
  if (shown_) {
    std::fputs("\r\033[K", stderr);  // erase the progress line
    std::fflush(stderr);
    shown_ = false;
  }
}

}  // namespace handlift::tools
