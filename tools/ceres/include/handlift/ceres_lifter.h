// A classical reference lifter for the Fast Lifting comparison: the same
// two-triangle hand model (hand_model.h), the same inputs and profile, solved
// as one bounded nonlinear least-squares problem with Ceres — the
// "constrained trigonometric problems" the paper's lookup tables avoid.
//
// Unknowns: the handlift::HandPose (R_hand as an angle-axis vector, the wrist
// o, thumb tau/spread, gamma and theta per finger), 27 in all. Residuals:
// the reprojection error of every used joint in pixels (times sqrt of its
// confidence), plus a small Tikhonov prior on gamma and theta. With the
// paper's 11 input joints the fingers are under-determined (a tip fixes 2 of
// a finger's 4 angles), so some prior is needed; this one is the least-
// squares counterpart of Fast Lifting's "least bent" choice (prior_px pixels
// per radian, the same scale as LiftOptions::prior_px). Joint limits are
// parameter bounds (ModelLimits: theta, gamma, tau, spread).
//
// Initialisation (never from Fast Lifting's answer): the weak-perspective
// pose of the planar palm (wrist and the four finger MCPs), whose two mirror
// solutions are each refined by a palm-only Ceres solve. On each palm
// candidate (`full_starts` of them, best palm first) every digit is then
// fitted on its own with the palm held, from `finger_starts` bends (gamma 0,
// the thumb triangle at the profile's rest pose), keeping each digit's best;
// the full problem is solved from there, and the lowest final cost wins. A
// warm start, if given, is one more candidate (tried first, as is).
//
// Derivatives: by default automatic differentiation through a templated
// copy of the model's forward kinematics (ceres_lifter.cc; a test checks it
// against handlift::ForwardKinematics to 1e-12 m), as one residual block per
// part (palm, thumb, each finger) so that each is differentiated only by
// the blocks it depends on. With
// `numeric_derivatives` the residuals call handlift::ForwardKinematics itself
// and Ceres differentiates them numerically (central differences) — slower,
// kept as a cross-check.
#ifndef HANDLIFT_CERES_LIFTER_H_
#define HANDLIFT_CERES_LIFTER_H_

#include <memory>

#include "absl/status/statusor.h"
#include "handlift/core/camera.h"
#include "handlift/core/hand_model.h"
#include "handlift/core/hand_profile.h"
#include "handlift/core/lifter.h"

namespace handlift {

struct CeresLifterOptions {
  // Use PIP/DIP/CMC when present (false: only the paper's 11 joints).
  bool use_all_joints = true;
  // Weight of the angle prior: a gamma or theta of 1 rad costs as much as
  // prior_px pixels of reprojection error (0 disables it).
  double prior_px = 0.5;
  // How many palm candidates the full problem is solved from (1 or 2).
  int full_starts = 2;
  // Starts per digit in the finger initialisation (1..8): the first bends
  // every joint by initial_theta radians, the others by evenly spread
  // fractions of each joint's range.
  int finger_starts = 3;
  double initial_theta = 0.3;
  // Levenberg-Marquardt cap per solve and tolerances (Ceres'
  // Solver::Options defaults; a tighter function tolerance costs ~30% more
  // iterations for no measurable accuracy on STB).
  int max_iterations = 100;
  double function_tolerance = 1e-6;
  double gradient_tolerance = 1e-10;
  double parameter_tolerance = 1e-8;
  // Numeric (central-difference) derivatives through
  // handlift::ForwardKinematics instead of automatic ones.
  bool numeric_derivatives = false;
  // Two final costs within this ratio flag kPalmFlipAmbiguous.
  double flip_ratio = 1.5;
};

// Immutable after Create(); Lift() is const and thread-safe (every call
// builds its own ceres::Problem). Cheap to copy.
class CeresLifter {
 public:
  // Errors: InvalidArgument if the profile does not validate or the options
  // are out of range (the message names the field).
  static absl::StatusOr<CeresLifter> Create(std::shared_ptr<const HandProfile> profile,
                                            const CeresLifterOptions& options = {});

  // Lifts one frame. Same contract as handlift::Lifter::Lift: left hands are
  // lifted as the right hand of the mirrored image and mirrored back; the
  // result's `pose` is in right-hand model coordinates. `warm_start` (a
  // previous frame's LiftResult::pose) is an extra starting point.
  // Flags computed: kPalmFlipAmbiguous (the two palm starts end within
  // flip_ratio of each other) and kHitLimits (a bound is active and the
  // RMS residual exceeds 1 px); the other §2.4 flags are not (always 0).
  // `iterations` is the total of Ceres iterations over all solves.
  // Errors: InvalidArgument naming the joint when a required joint is
  // missing, a coordinate is not finite or a confidence is outside [0, 1],
  // or the camera is invalid; Internal if no start gives a solution.
  absl::StatusOr<LiftResult> Lift(const Keypoints2D& keypoints, const CameraIntrinsics& camera,
                                  const HandPose* warm_start = nullptr) const;

  const HandProfile& profile() const { return *profile_; }
  const CeresLifterOptions& options() const { return options_; }

 private:
  CeresLifter(std::shared_ptr<const HandProfile> profile, const CeresLifterOptions& options)
      : profile_(std::move(profile)), options_(options) {}
  std::shared_ptr<const HandProfile> profile_;
  CeresLifterOptions options_;
};

// The templated forward kinematics the automatic derivatives go through,
// evaluated in doubles (for the test that pins it to ForwardKinematics).
Joints3 CeresModelForwardKinematics(const HandProfile& profile, const HandPose& pose);

}  // namespace handlift

#endif  // HANDLIFT_CERES_LIFTER_H_
