#include "handlift/core/joints.h"

#include <array>

#include "absl/strings/ascii.h"

namespace handlift {
namespace {
constexpr std::array<absl::string_view, kNumJoints> kNames = {
    "wrist",      "thumb_cmc",  "thumb_mcp",  "thumb_ip",   "thumb_tip",
    "index_mcp",  "index_pip",  "index_dip",  "index_tip",  "middle_mcp",
    "middle_pip", "middle_dip", "middle_tip", "ring_mcp",   "ring_pip",
    "ring_dip",   "ring_tip",   "pinky_mcp",  "pinky_pip",  "pinky_dip",
    "pinky_tip"};
}  // namespace

absl::string_view JointName(int joint) {
  if (joint < 0 || joint >= kNumJoints) return "?";
  return kNames[joint];
}

absl::string_view HandednessName(Handedness h) {
  return h == Handedness::kLeft ? "left" : "right";
}

bool ParseHandedness(absl::string_view s, Handedness* out) {
  const std::string lower = absl::AsciiStrToLower(s);
  if (lower == "right") {
    *out = Handedness::kRight;
    return true;
  }
  if (lower == "left") {
    *out = Handedness::kLeft;
    return true;
  }
  return false;
}

}  // namespace handlift
