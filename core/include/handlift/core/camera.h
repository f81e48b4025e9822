// Pinhole intrinsics and the pixel <-> normalised-ray conversions.
#ifndef HANDLIFT_CORE_CAMERA_H_
#define HANDLIFT_CORE_CAMERA_H_

#include <Eigen/Core>

#include "absl/status/status.h"

namespace handlift {

// Pinhole camera without distortion (undistort keypoints before lifting).
// Camera frame: OpenCV axes, x right, y down, z forward; metres.
struct CameraIntrinsics {
  double fx = 0, fy = 0;  // focal lengths, pixels
  double cx = 0, cy = 0;  // principal point, pixels
  int width = 0, height = 0;  // image size, pixels; 0 = unknown

  // Bounds that keep rays and projections far from overflow (a focal
  // length of 1e-310 passes "> 0" and makes every ray infinite). Keypoints
  // in normalised image coordinates (fx near 1) are within them.
  static constexpr double kMinFocalLength = 1e-3;     // pixels
  static constexpr double kMaxPixelCoordinate = 1e9;  // |fx|, |cx|, a keypoint's |x|...

  // OK iff fx, fy are finite and in [kMinFocalLength, kMaxPixelCoordinate],
  // |cx|, |cy| <= kMaxPixelCoordinate, width/height >= 0. The message names
  // the offending field.
  absl::Status Validate() const;

  // The ray through pixel `px`, scaled so that its z is 1.
  Eigen::Vector3d Ray(const Eigen::Vector2d& px) const {
    return {(px.x() - cx) / fx, (px.y() - cy) / fy, 1.0};
  }
  // Pixel of camera-frame point `p` (p.z() must be > 0 to be meaningful).
  Eigen::Vector2d Project(const Eigen::Vector3d& p) const {
    return {fx * p.x() / p.z() + cx, fy * p.y() / p.z() + cy};
  }
};

}  // namespace handlift

#endif  // HANDLIFT_CORE_CAMERA_H_
