// Hand profile files: {"format": "handlift.profile", "version": 1, ...},
// lengths in MILLIMETRES and angles in DEGREES; every HandProfile field,
// limits and handedness included. Field by field in docs/formats.md.
//
// Nothing throws; errors are InvalidArgument (NotFound for a missing file)
// with "<source>:<line>: <reason>".
#ifndef HANDLIFT_IO_PROFILE_JSON_H_
#define HANDLIFT_IO_PROFILE_JSON_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "handlift/core/hand_profile.h"

namespace handlift::io {

inline constexpr absl::string_view kProfileFormat = "handlift.profile";
inline constexpr int kProfileVersion = 1;

// Every field is required (an optional "comment" string is allowed and
// ignored); unknown fields are errors, so a typo cannot silently fall back to
// a default. The result has passed HandProfile::Validate().
absl::StatusOr<HandProfile> ParseProfileJson(absl::string_view content, absl::string_view source);
absl::StatusOr<HandProfile> ReadProfileJson(const std::string& path);

// The JSON text of `profile`; `comment`, if not empty, is stored alongside
// (e.g. where the profile came from; bytes of it that are not valid UTF-8,
// as a file path may hold, are written as U+FFFD). Reading it back gives
// `profile` to within 1e-12 relative (12 significant digits).
std::string FormatProfileJson(const HandProfile& profile, absl::string_view comment = "");
// Atomic replace (see WriteFile).
absl::Status WriteProfileJson(const std::string& path, const HandProfile& profile,
                              absl::string_view comment = "");

}  // namespace handlift::io

#endif  // HANDLIFT_IO_PROFILE_JSON_H_
