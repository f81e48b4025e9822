// Synthetic hands and sequences: varied proportions, anatomically limited
// joint angles, smooth motion, egocentric and frontal cameras. Used by the
// tests, the demo and the load generator. Deterministic for a given seed.
// Every function here is pure (no shared state), so safe to call from any
// thread. Algorithm, ranges and measured figures: docs/synth.md.
#ifndef HANDLIFT_CORE_SYNTH_H_
#define HANDLIFT_CORE_SYNTH_H_

#include <array>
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
  // Overall size factor range (applied on top of the proportions), within
  // [0.2, 3]: every length then stays inside HandProfile's plausibility
  // bounds.
  double scale_min = 0.9, scale_max = 1.1;
  // Keep poses away from the ambiguous configurations of §2.4.
  bool avoid_ambiguous = true;

  // Pinhole camera of the sequence: fx = fy = focal_px, principal point at
  // the image centre (so mirroring a left hand maps the image onto itself).
  int image_width = 640;
  int image_height = 480;
  double focal_px = 600;
  // Every joint is at least min_depth_m in front of the camera and at least
  // image_margin_px inside the image border, in every frame.
  double min_depth_m = 0.1;
  double image_margin_px = 4;
  // No joint moves faster than this between consecutive frames, m/s.
  double max_joint_speed = 1.5;
  // Thresholds of avoid_ambiguous, compared with AmbiguityMeasures: a frame
  // is kept only if every measure is at least its threshold. Angles in
  // radians (10 and 8 degrees).
  double min_palm_extent_px = 25;
  double min_wrist_plane_angle = 0.17453292519943295;
  double min_finger_plane_angle = 0.13962634015954636;
};

// A random user's profile (right or left per options.handedness).
HandProfile RandomProfile(uint64_t seed, double proportion_variation,
                          double scale_min, double scale_max,
                          Handedness handedness);

// How the generator got there: motion segments (keyframe to keyframe),
// candidate segments rejected by a frame check, and segments that fell back
// to holding the last pose because no candidate passed.
struct SynthStats {
  int segments = 0;
  int rejected_candidates = 0;
  int held_segments = 0;
};

struct SynthSequence {
  HandProfile profile;
  CameraIntrinsics camera;
  std::vector<HandPose> poses;    // right-hand model poses
  std::vector<Joints3> joints;    // camera frame, metres (mirrored if left)
  std::vector<double> timestamps_s;
  SynthStats stats;
};

// A smooth sequence of compliant poses of one random user, all joints in
// front of the camera and inside the image. The user's profile is
// RandomProfile(options.seed, ...), so the same seed gives the same user for
// either handedness, and a left sequence is the mirror of the right one.
// Errors: InvalidArgument on bad options (the message names the field), or
// when the options leave no valid starting pose (image too small, thresholds
// too strict).
absl::StatusOr<SynthSequence> MakeSequence(const SynthOptions& options);

// `users` sequences, user i made with seed options.seed + i (so each is
// reproducible on its own with MakeSequence). Errors as MakeSequence, and
// InvalidArgument if users < 0.
absl::StatusOr<std::vector<SynthSequence>> MakeSequences(const SynthOptions& options, int users);

// How close a right-hand model pose is to the ambiguous cases of paper §2.4,
// seen by `camera`. Meaningful only when every joint is in front of the
// camera. Mirror-invariant, so it holds for the left hand the pose shows too.
struct AmbiguityMeasures {
  // Case (i): largest image distance, pixels, between the projections of
  // the four MCPs x2..x5 (the palm line of Prop. 2.2).
  double palm_extent_px = 0;
  // Case (iii): angle, radians, between the wrist's camera ray and the plane
  // perpendicular to the x2->x5 line (the plane of the circle o lies on).
  double wrist_plane_angle = 0;
  // Case (v): per finger, angle between the tip's camera ray and the
  // finger's embedding plane (spanned by v_j and v_P / v_T).
  std::array<double, kNumFingers> finger_plane_angle{};
};
AmbiguityMeasures MeasureAmbiguity(const HandProfile& profile, const HandPose& pose,
                                   const CameraIntrinsics& camera);

// True iff any measure is below its threshold in `options`.
bool IsNearAmbiguous(const AmbiguityMeasures& m, const SynthOptions& options);

}  // namespace handlift

#endif  // HANDLIFT_CORE_SYNTH_H_
