// handlift synth: a synthetic sequence with its ground truth.
#include <cstdio>
#include <filesystem>
#include <random>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "commands.h"
#include "common.h"
#include "handlift/core/synth.h"
#include "handlift/io/camera_json.h"
#include "handlift/io/csv.h"
#include "handlift/io/profile_json.h"

namespace handlift::tools {
namespace {

constexpr char kUsage[] =
    R"(usage: handlift synth --output-dir DIR [--frames N] [--seed S] [--hand right|left]
                      [--camera egocentric|frontal] [--variation V] [--sigma PX]

Makes a synthetic sequence of one random user: varied hand proportions,
anatomically limited joint angles, smooth motion. Writes into DIR:
  joints3d.csv     ground-truth 3D joints, frame,joint,x_mm,y_mm,z_mm
  keypoints2d.csv  their projections, frame,joint,u_px,v_px (+ noise if --sigma)
  camera.json      the camera intrinsics
  profile.json     the user's true hand profile
  --frames N       number of frames (default 300)
  --seed S         random seed: the same seed gives the same files (default 1)
  --hand right|left  (default right)
  --camera egocentric|frontal  head-mounted or facing the user (default egocentric)
  --variation V    every proportion varies by up to +-V around the default adult
                   (default 0.15)
  --sigma PX       Gaussian noise added to the 2D keypoints, pixels (default 0)
DIR is created if needed. Exit codes: 0 ok, 1 cannot write, 2 usage error.
)";

int Run(const std::vector<std::string>& args);
const Command kCommand = {"synth", "synthetic sequence with ground truth", kUsage, &Run};

int Run(const std::vector<std::string>& args) {
  int exit_code = 0;
  const std::optional<Flags> flags = ParseFlagsOrExit(
      kCommand, args,
      {{"output-dir"}, {"frames"}, {"seed"}, {"hand"}, {"camera"}, {"variation"}, {"sigma"}},
      &exit_code);
  if (!flags) return exit_code;
  absl::StatusOr<std::string> dir = flags->Required("output-dir");
  absl::StatusOr<int64_t> frames = flags->Int("frames", 300, 1, 10000000);
  absl::StatusOr<int64_t> seed = flags->Int("seed", 1, 0, INT64_MAX);
  absl::StatusOr<Handedness> hand = HandFlag(*flags, "right");
  absl::StatusOr<std::string> camera =
      flags->Choice("camera", "egocentric", {"egocentric", "frontal"});
  absl::StatusOr<double> variation = flags->Double("variation", 0.15, 0, 0.5);
  absl::StatusOr<double> sigma = flags->Double("sigma", 0, 0, 100);
  for (const absl::Status& s : {dir.status(), frames.status(), seed.status(), hand.status(),
                                camera.status(), variation.status(), sigma.status()}) {
    if (!s.ok()) return UsageError(kCommand, s.message());
  }

  SynthOptions options;
  options.seed = static_cast<uint64_t>(*seed);
  options.frames = static_cast<int>(*frames);
  options.handedness = *hand;
  options.camera = *camera == "frontal" ? SynthCamera::kFrontal : SynthCamera::kEgocentric;
  options.proportion_variation = *variation;
  absl::StatusOr<SynthSequence> seq = MakeSequence(options);
  if (!seq.ok()) return DataError(kCommand, seq.status());

  std::error_code ec;
  std::filesystem::create_directories(*dir, ec);
  if (ec) {
    return DataError(kCommand, absl::InvalidArgumentError(
                                   absl::StrCat(*dir, ": cannot create: ", ec.message())));
  }
  // Noise has its own stream, so --sigma does not change the motion.
  std::mt19937_64 rng(options.seed ^ 0x9e3779b97f4a7c15ull);
  std::normal_distribution<double> noise(0.0, *sigma);
  std::vector<io::Frame3D> f3(seq->joints.size());
  std::vector<io::Frame2D> f2(seq->joints.size());
  for (size_t i = 0; i < seq->joints.size(); ++i) {
    f3[i].frame = f2[i].frame = static_cast<int64_t>(i);
    for (int j = 0; j < kNumJoints; ++j) {
      const Eigen::Vector3d& p = seq->joints[i][j];
      f3[i].keypoints.Set(j, p);
      Eigen::Vector2d px = seq->camera.Project(p);
      if (*sigma > 0) px += Eigen::Vector2d(noise(rng), noise(rng));
      f2[i].keypoints.Set(j, px);
    }
  }
  const std::string base = std::filesystem::path(*dir).string();
  auto path = [&](const char* name) { return (std::filesystem::path(base) / name).string(); };
  const std::string comment = absl::StrCat(
      "true profile of the synthetic user of handlift synth "
      "--seed ",
      *seed, " --variation ", *variation);
  for (const absl::Status& s :
       {io::WriteJoints3DCsv(path("joints3d.csv"), f3),
        io::WriteKeypoints2DCsv(path("keypoints2d.csv"), f2),
        io::WriteCameraJson(path("camera.json"), seq->camera),
        io::WriteProfileJson(path("profile.json"), seq->profile, comment)}) {
    if (!s.ok()) return DataError(kCommand, s);
  }
  std::printf(
      "wrote %zu frames of a synthetic %s hand (seed %lld, %s camera, sigma %.2f px) to "
      "%s\n%s",
      f3.size(), std::string(HandednessName(*hand)).c_str(), static_cast<long long>(*seed),
      camera->c_str(), *sigma, base.c_str(), DescribeProfile(seq->profile).c_str());
  return kExitOk;
}

}  // namespace

const Command& SynthCommand() { return kCommand; }

}  // namespace handlift::tools
