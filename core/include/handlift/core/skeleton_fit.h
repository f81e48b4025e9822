// Fitting the model to 3D keypoints: the denoising use of the paper (eq. 8
// per frame) and calibration of a profile from 3D frames (sum of eq. 8).
#ifndef HANDLIFT_CORE_SKELETON_FIT_H_
#define HANDLIFT_CORE_SKELETON_FIT_H_

#include <memory>

#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "handlift/core/hand_model.h"
#include "handlift/core/hand_profile.h"
#include "handlift/core/joints.h"
#include "handlift/core/lifter.h"

namespace handlift {

// 3D keypoints of one frame (camera frame, metres). Joints not in `present`
// are ignored; the paper's 11 are required.
struct Keypoints3D {
  Joints3 xyz;
  JointMask present = 0;
  Keypoints3D() { xyz.fill(Eigen::Vector3d::Zero()); }
  void Set(int joint, const Eigen::Vector3d& p) {
    xyz[joint] = p;
    present |= 1u << joint;
  }
  bool Has(int joint) const { return (present >> joint) & 1u; }
};

// The skeleton-compliant pose nearest to `observed` (eq. 8): joints obey
// the profile exactly. residual_px of the result holds the RMS 3D distance
// in metres instead. Thread-safe.
class SkeletonFitter {
 public:
  static absl::StatusOr<SkeletonFitter> Create(
      std::shared_ptr<const HandProfile> profile, const FingerTableOptions& tables = {});
  // Errors: InvalidArgument naming the joint if a required joint is missing
  // or not finite.
  absl::StatusOr<LiftResult> Fit(const Keypoints3D& observed) const;
  const HandProfile& profile() const { return *profile_; }

 private:
  SkeletonFitter(std::shared_ptr<const HandProfile> p,
                 std::shared_ptr<const HandTables> t)
      : profile_(std::move(p)), tables_(std::move(t)) {}
  std::shared_ptr<const HandProfile> profile_;
  std::shared_ptr<const HandTables> tables_;
};

struct CalibrationFrom3DReport {
  int frames_used = 0;
  double rms_fit_error_m = 0;  // RMS distance of the fitted skeletons
};

// Fits every user-specific parameter of the profile (all of HandProfile but
// handedness and limits, which come from `base`) to complete 3D frames
// (all 21 joints present). Errors: InvalidArgument if fewer than one usable
// frame or a coordinate is not finite.
absl::StatusOr<HandProfile> CalibrateFrom3D(absl::Span<const Keypoints3D> frames,
                                            Handedness handedness,
                                            const HandProfile& base,
                                            CalibrationFrom3DReport* report = nullptr);

}  // namespace handlift

#endif  // HANDLIFT_CORE_SKELETON_FIT_H_
