// Camera intrinsics files: {"fx","fy","cx","cy","width","height"}, pixels
// (docs/formats.md). Nothing throws; errors are InvalidArgument (NotFound for
// a missing file) with "<source>:<line>: <reason>".
#ifndef HANDLIFT_IO_CAMERA_JSON_H_
#define HANDLIFT_IO_CAMERA_JSON_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "handlift/core/camera.h"

namespace handlift::io {

// fx, fy, cx, cy are required numbers (fx, fy > 0); width and height are
// optional non-negative integers (0 or absent: unknown). Other fields are
// ignored, so files from other tools with extra fields still read.
absl::StatusOr<CameraIntrinsics> ParseCameraJson(absl::string_view content,
                                                 absl::string_view source);
absl::StatusOr<CameraIntrinsics> ReadCameraJson(const std::string& path);

std::string FormatCameraJson(const CameraIntrinsics& camera);
// Atomic replace (see WriteFile).
absl::Status WriteCameraJson(const std::string& path, const CameraIntrinsics& camera);

}  // namespace handlift::io

#endif  // HANDLIFT_IO_CAMERA_JSON_H_
