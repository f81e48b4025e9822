// Joint indices, fingers and handedness shared by every part of handlift.
//
// Keypoints are always in MediaPipe order: 0 wrist, 1-4 thumb cmc/mcp/ip/tip,
// 5-8 index mcp/pip/dip/tip, 9-12 middle, 13-16 ring, 17-20 pinky.
#ifndef HANDLIFT_CORE_JOINTS_H_
#define HANDLIFT_CORE_JOINTS_H_

#include <array>
#include <cstdint>

#include <Eigen/Core>

#include "absl/strings/string_view.h"

namespace handlift {

inline constexpr int kNumJoints = 21;
inline constexpr int kNumFingers = 5;

enum Joint : int {
  kWrist = 0,
  kThumbCmc = 1,
  kThumbMcp = 2,
  kThumbIp = 3,
  kThumbTip = 4,
  kIndexMcp = 5,
  kIndexPip = 6,
  kIndexDip = 7,
  kIndexTip = 8,
  kMiddleMcp = 9,
  kMiddlePip = 10,
  kMiddleDip = 11,
  kMiddleTip = 12,
  kRingMcp = 13,
  kRingPip = 14,
  kRingDip = 15,
  kRingTip = 16,
  kPinkyMcp = 17,
  kPinkyPip = 18,
  kPinkyDip = 19,
  kPinkyTip = 20,
};

// Finger j of the paper: 0 thumb, 1 index, 2 middle, 3 ring, 4 pinky.
enum Finger : int { kThumb = 0, kIndex = 1, kMiddle = 2, kRing = 3, kPinky = 4 };

enum class Handedness : uint8_t { kRight = 0, kLeft = 1 };

// Number of bones of finger `f` that the planar model of eq. (1) bends: the
// thumb has 2 (mcp->ip, ip->tip), the other fingers 3 (mcp->pip->dip->tip).
constexpr int NumBones(int f) { return f == kThumb ? 2 : 3; }

// The joint x_j on a triangle that finger `f` hangs from (thumb: MCP).
constexpr int BaseJoint(int f) { return f == kThumb ? kThumbMcp : 1 + 4 * f; }

// The k-th model keypoint f_{j,k} of finger `f`, k = 1..NumBones(f).
constexpr int ChainJoint(int f, int k) { return BaseJoint(f) + k; }

constexpr int TipJoint(int f) { return ChainJoint(f, NumBones(f)); }

// The finger whose chain joint j is, from its BaseJoint to its tip; -1 for
// the wrist and the thumb CMC.
constexpr int FingerOfJoint(int j) {
  return j < kThumbMcp ? -1 : j <= kThumbTip ? static_cast<int>(kThumb) : (j - 1) / 4;
}

// The paper's 11 input keypoints: wrist, thumb MCP, the four finger MCPs and
// the five tips. Every lift needs at least these.
inline constexpr std::array<int, 11> kRequiredJoints = {
    kWrist,   kThumbMcp, kIndexMcp, kMiddleMcp, kRingMcp, kPinkyMcp,
    kThumbTip, kIndexTip, kMiddleTip, kRingTip, kPinkyTip};

// A set of joints as a 21-bit mask.
using JointMask = uint32_t;
inline constexpr JointMask kAllJointsMask = (1u << kNumJoints) - 1;
constexpr JointMask RequiredJointsMask() {
  JointMask m = 0;
  for (int j : kRequiredJoints) m |= 1u << j;
  return m;
}

// 21 points in the camera frame (OpenCV axes), metres.
using Joints3 = std::array<Eigen::Vector3d, kNumJoints>;

// "wrist", "thumb_cmc", ... ; "?" for an out-of-range index.
absl::string_view JointName(int joint);
absl::string_view HandednessName(Handedness h);  // "right" / "left"
// Parses "right"/"left" (case-insensitive); false on anything else.
bool ParseHandedness(absl::string_view s, Handedness* out);

}  // namespace handlift

#endif  // HANDLIFT_CORE_JOINTS_H_
