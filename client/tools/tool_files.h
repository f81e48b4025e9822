// The files handlift-client reads and writes (docs/formats.md): 2D keypoint
// and 3D joint CSVs, camera and profile JSON. The tool keeps its own small
// readers so that it, like the client library, needs no Eigen and no core:
// it builds wherever gRPC does. They follow handlift_io's rules (tests check
// that both read the same files to the same numbers); errors name
// "file:line: reason" and are INVALID_ARGUMENT (NOT_FOUND for a missing file).
#ifndef HANDLIFT_CLIENT_TOOLS_TOOL_FILES_H_
#define HANDLIFT_CLIENT_TOOLS_TOOL_FILES_H_

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <grpcpp/support/status.h>

#include "handlift/client/client.h"
#include "handlift/v1/handlift.pb.h"

namespace handlift::client::tool {

// The paper's 11 input joints: wrist, thumb MCP, the four finger MCPs, the
// five tips. `handlift lift` requires them in every frame; so does this tool.
inline constexpr std::array<int, 11> kRequiredJoints = {0, 2, 5, 9, 13, 17, 4, 8, 12, 16, 20};

struct KeypointFrame {
  int64_t frame = 0;                // the file's frame id
  int line = 0;                     // line of its first row
  std::vector<Keypoint> keypoints;  // sorted by joint
};

struct JointFrame {
  int64_t frame = 0;
  int line = 0;
  uint32_t mask = 0;                        // bit j: joint j present
  std::array<Vec3, kNumJoints> joints_m{};  // METRES (the file is mm)
};

// Frames sorted by id. `require_11`: every frame needs kRequiredJoints.
grpc::Status ParseKeypoints2DCsv(const std::string& content, const std::string& source,
                                 bool require_11, std::vector<KeypointFrame>* out);
grpc::Status ReadKeypoints2DCsv(const std::string& path, bool require_11,
                                std::vector<KeypointFrame>* out);

// `require_all`: every frame needs all 21 joints.
grpc::Status ParseJoints3DCsv(const std::string& content, const std::string& source,
                              bool require_all, std::vector<JointFrame>* out);
grpc::Status ReadJoints3DCsv(const std::string& path, bool require_all,
                             std::vector<JointFrame>* out);

// 3D CSV text, all present joints, mm with 4 decimals, as handlift_io writes.
std::string FormatJoints3DCsv(const std::vector<JointFrame>& frames);
// Writes via a temporary file and rename (no half-written output).
grpc::Status WriteFile(const std::string& path, const std::string& content);

grpc::Status ParseCameraJson(const std::string& content, const std::string& source,
                             CameraIntrinsics* out);
grpc::Status ReadCameraJson(const std::string& path, CameraIntrinsics* out);

// A handlift.profile v1 file (mm, degrees) as a handlift.v1.Profile (metres,
// radians). Structure and ranges are checked here; the server validates the
// model's constraints (INVALID_ARGUMENT naming the profile field).
grpc::Status ParseProfileJson(const std::string& content, const std::string& source,
                              v1::Profile* out);
grpc::Status ReadProfileJson(const std::string& path, v1::Profile* out);

}  // namespace handlift::client::tool

#endif  // HANDLIFT_CLIENT_TOOLS_TOOL_FILES_H_
