// The one place where proto messages (handlift.v1) and core types meet, and
// where absl::Status becomes grpc::Status. Every conversion from the wire
// validates: errors are InvalidArgument and name the proto field, prefixed by
// `field` (e.g. "camera.fx: must be finite and > 0, got 0").
//
// All functions are pure and thread-safe.
#ifndef HANDLIFT_SERVER_CONVERT_H_
#define HANDLIFT_SERVER_CONVERT_H_

#include <grpcpp/support/status.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "handlift/core/camera.h"
#include "handlift/core/hand_profile.h"
#include "handlift/core/joints.h"
#include "handlift/core/lifter.h"
#include "handlift/v1/handlift.pb.h"

namespace handlift::server {

namespace v1 = ::handlift::v1;

// absl and gRPC share the canonical code numbering.
grpc::Status ToGrpcStatus(const absl::Status& status);
void ToFrameStatus(const absl::Status& status, v1::FrameStatus* out);

// HANDEDNESS_UNSPECIFIED (or an unknown value) is an error.
absl::StatusOr<Handedness> HandednessFromProto(int value, absl::string_view field);
v1::Handedness HandednessToProto(Handedness h);

// UNSPECIFIED means MediaPipe 21; the only layout supported so far.
absl::Status CheckLayout(int value, absl::string_view field);

absl::StatusOr<CameraIntrinsics> CameraFromProto(const v1::CameraIntrinsics& in,
                                                 absl::string_view field);
void CameraToProto(const CameraIntrinsics& in, v1::CameraIntrinsics* out);

// Checks array sizes, then HandProfile::Validate(). A profile whose
// handedness is UNSPECIFIED takes `default_handedness`.
absl::StatusOr<HandProfile> ProfileFromProto(const v1::Profile& in, Handedness default_handedness,
                                             absl::string_view field);
void ProfileToProto(const HandProfile& in, v1::Profile* out);

// A frame's keypoints (MediaPipe 21): every listed joint in range and listed
// once, coordinates finite, confidence in [0, 1] (0 = treat as absent), and
// the paper's 11 required joints present. Errors name
// "keypoints[i].<field>" or the missing joint.
absl::StatusOr<Keypoints2D> KeypointsFromProto(const v1::FrameIn& frame);

void LiftResultToProto(const LiftResult& in, v1::Pose* out);

// The echo baseline's stand-in for a lift: a pose message of the same shape
// and size as a real one (each joint on its pixel's ray at 0.5 m, fixed
// stand-ins for the rotations, angles, flags and counts), at a fraction of
// the cost. Not a hand.
void EchoPoseToProto(const Keypoints2D& keypoints, const CameraIntrinsics& camera, v1::Pose* out);

// Unit quaternion (w >= 0) of a rotation matrix.
void RotationToProto(const Eigen::Matrix3d& r, v1::Quaternion* out);

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_CONVERT_H_
