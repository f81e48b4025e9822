// handlift project: the 2D keypoints a camera sees of 3D joints, with
// optional detector-like noise. Turns a 3D dataset (STB) into a 2D stream for
// lift, calibrate --from-2d and the service demo.
#include <cstdio>
#include <random>

#include "absl/strings/str_cat.h"
#include "commands.h"
#include "common.h"
#include "handlift/io/camera_json.h"
#include "handlift/io/csv.h"

namespace handlift::tools {
namespace {

constexpr char kUsage[] =
    R"(usage: handlift project --camera CAM.json --input IN3D.csv --output OUT2D.csv
                        [--sigma PX] [--seed S]

Projects every joint of IN3D.csv (frame,joint,x_mm,y_mm,z_mm; camera frame)
with the intrinsics of CAM.json and writes frame,joint,u_px,v_px.
  --sigma PX  Gaussian noise added to each coordinate, pixels (default 0)
  --seed S    noise seed: the same seed gives the same file (default 1)
A joint at or behind the camera (z <= 0), or one whose projection is not a
finite pixel (z tiny against x, y), has no projection: an error naming its
frame's line. Exit codes: 0 ok, 1 bad input, 2 usage error.
)";

int Run(const std::vector<std::string>& args);
const Command kCommand = {"project", "2D keypoints of 3D joints (+ noise)", kUsage, &Run};

int Run(const std::vector<std::string>& args) {
  int exit_code = 0;
  const std::optional<Flags> flags = ParseFlagsOrExit(
      kCommand, args, {{"camera"}, {"input"}, {"output"}, {"sigma"}, {"seed"}}, &exit_code);
  if (!flags) return exit_code;
  absl::StatusOr<std::string> camera_path = flags->Required("camera");
  absl::StatusOr<std::string> input = flags->Required("input");
  absl::StatusOr<std::string> output = flags->Required("output");
  absl::StatusOr<double> sigma = flags->Double("sigma", 0, 0, 100);
  absl::StatusOr<int64_t> seed = flags->Int("seed", 1, 0, INT64_MAX);
  for (const absl::Status& s : {camera_path.status(), input.status(), output.status(),
                                sigma.status(), seed.status()}) {
    if (!s.ok()) return UsageError(kCommand, s.message());
  }
  absl::StatusOr<CameraIntrinsics> camera = io::ReadCameraJson(*camera_path);
  if (!camera.ok()) return DataError(kCommand, camera.status());
  absl::StatusOr<std::vector<io::Frame3D>> frames = io::ReadJoints3DCsv(*input);
  if (!frames.ok()) return DataError(kCommand, frames.status());

  std::mt19937_64 rng(static_cast<uint64_t>(*seed));
  std::normal_distribution<double> noise(0.0, *sigma);
  std::vector<io::Frame2D> out(frames->size());
  for (size_t i = 0; i < frames->size(); ++i) {
    const io::Frame3D& f = (*frames)[i];
    out[i].frame = f.frame;
    for (int j = 0; j < kNumJoints; ++j) {
      if (!f.keypoints.Has(j)) continue;
      const Eigen::Vector3d& p = f.keypoints.xyz[j];
      if (!(p.z() > 0)) {
        return DataError(kCommand,
                         absl::InvalidArgumentError(absl::StrCat(
                             *input, ": frame ", f.frame, " (from line ", f.line, "): joint ",
                             JointName(j), " is at or behind the camera (z = ", p.z() * 1000,
                             " mm); it has no projection")));
      }
      Eigen::Vector2d px = camera->Project(p);
      // A joint just in front of the camera (or far off its axis) can
      // project beyond double's range: no pixel to write either.
      if (!px.allFinite()) {
        return DataError(kCommand,
                         absl::InvalidArgumentError(absl::StrCat(
                             *input, ": frame ", f.frame, " (from line ", f.line, "): joint ",
                             JointName(j), " at (", p.x() * 1000, ", ", p.y() * 1000, ", ",
                             p.z() * 1000, ") mm projects to a pixel that is not finite")));
      }
      if (*sigma > 0) px += Eigen::Vector2d(noise(rng), noise(rng));
      out[i].keypoints.Set(j, px);
    }
  }
  if (absl::Status s = io::WriteKeypoints2DCsv(*output, out); !s.ok()) {
    return DataError(kCommand, s);
  }
  std::printf("projected %zu frames to %s (sigma %.2f px)\n", out.size(), output->c_str(), *sigma);
  return kExitOk;
}

}  // namespace

const Command& ProjectCommand() { return kCommand; }

}  // namespace handlift::tools
