// Synthetic hands and sequences: varied proportions, anatomically limited
// joint angles, smooth motion, egocentric and frontal cameras. Used by the
// tests, the demo and the load generator. Deterministic for a given seed.
#ifndef HANDLIFT_CORE_SYNTH_H_
#define HANDLIFT_CORE_SYNTH_H_

#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "handlift/core/camera.h"
#include "handlift/core/hand_model.h"
#include "handlift/core/hand_profile.h"

namespace handlift {

enum class SynthCamera : uint8_t {
  kEgocentric,  // head-mounted: hand 25-55 cm ahead, seen from behind/above
  kFrontal,     // camera facing the user: hand 40-80 cm away, palm or back
};

struct SynthOptions {
  uint64_t seed = 1;
  int frames = 300;
  double fps = 30;
  Handedness handedness = Handedness::kRight;
  SynthCamera camera = SynthCamera::kEgocentric;
  // Every proportion of the default adult is scaled by a factor drawn
  // uniformly in [1 - variation, 1 + variation] (0 = the default hand).
  double proportion_variation = 0.15;
  // Overall size factor range (applied on top of the proportions).
  double scale_min = 0.9, scale_max = 1.1;
  // Keep poses away from the ambiguous configurations of §2.4.
  bool avoid_ambiguous = true;
};

// A random user's profile (right or left per options.handedness).
HandProfile RandomProfile(uint64_t seed, double proportion_variation,
                          double scale_min, double scale_max,
                          Handedness handedness);

struct SynthSequence {
  HandProfile profile;
  CameraIntrinsics camera;
  std::vector<HandPose> poses;    // right-hand model poses
  std::vector<Joints3> joints;    // camera frame, metres (mirrored if left)
  std::vector<double> timestamps_s;
};

// A smooth sequence of compliant poses of one random user, all joints in
// front of the camera and inside the image. Errors: InvalidArgument on bad
// options.
absl::StatusOr<SynthSequence> MakeSequence(const SynthOptions& options);

}  // namespace handlift

#endif  // HANDLIFT_CORE_SYNTH_H_
