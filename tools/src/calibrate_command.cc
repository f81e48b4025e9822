// handlift calibrate: a user's hand profile from 3D frames or from 2D alone.
#include <chrono>
#include <cstdio>
#include <memory>

#include "absl/strings/str_cat.h"
#include "commands.h"
#include "common.h"
#include "handlift/core/calibrator.h"
#include "handlift/core/skeleton_fit.h"
#include "handlift/io/camera_json.h"
#include "handlift/io/csv.h"
#include "handlift/io/profile_json.h"

namespace handlift::tools {
namespace {

constexpr char kUsage[] =
    R"(usage: handlift calibrate --from-3d IN3D.csv --hand right|left --output P.json
       handlift calibrate --from-2d IN.csv --camera CAM.json --hand right|left
                          [--scale-mm K] --output P.json

Estimates a user's hand profile (every length and angle of the hand model).
  --from-3d IN3D.csv  complete 3D frames (all 21 joints): fits the profile to all
                      of them (the sum of the paper's eq. 8 over frames)
  --from-2d IN.csv    2D keypoints only (paper §2.3); frames with missing joints
                      or ambiguous poses are skipped by the calibrator
  --camera CAM.json   intrinsics of the 2D keypoints (with --from-2d)
  --scale-mm K        the known wrist -> index MCP distance (kappa_I) in mm; 2D
                      fixes the hand's shape, not its size, so without it the
                      default adult's kappa_I sets the scale
  --hand right|left   which hand
  --output P.json     the profile (docs/formats.md)
Prints what it estimated and how sure it is. Exit codes: 0 ok, 1 bad input or
no usable estimate, 2 usage error.
)";

int Run(const std::vector<std::string>& args);
const Command kCommand = {"calibrate", "estimate a hand profile from 3D or 2D frames", kUsage,
                          &Run};

double Since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

int From3D(const std::string& input, Handedness hand, const std::string& output) {
  absl::StatusOr<std::vector<io::Frame3D>> frames =
      io::ReadJoints3DCsv(input, {.required = kAllJointsMask});
  if (!frames.ok()) return DataError(kCommand, frames.status());
  std::vector<Keypoints3D> kp;
  kp.reserve(frames->size());
  for (const io::Frame3D& f : *frames) kp.push_back(f.keypoints);
  const auto t0 = std::chrono::steady_clock::now();
  CalibrationFrom3DReport report;
  absl::StatusOr<HandProfile> p =
      CalibrateFrom3D(kp, hand, HandProfile::DefaultAdult(hand), &report);
  if (!p.ok()) {
    return DataError(kCommand,
                     absl::InvalidArgumentError(absl::StrCat(input, ": ", p.status().message())));
  }
  const double seconds = Since(t0);
  const std::string comment =
      absl::StrCat("handlift calibrate --from-3d ", input, ": ", report.frames_used, " frames");
  if (absl::Status s = io::WriteProfileJson(output, *p, comment); !s.ok()) {
    return DataError(kCommand, s);
  }
  std::printf(
      "calibrated from %d of %zu 3D frames in %.2f s; RMS distance of the fitted "
      "skeletons %.2f mm\n%swrote %s\n",
      report.frames_used, frames->size(), seconds, 1000 * report.rms_fit_error_m,
      DescribeProfile(*p).c_str(), output.c_str());
  return kExitOk;
}

int From2D(const std::string& input, const std::string& camera_path, Handedness hand,
           double scale_mm, const std::string& output) {
  absl::StatusOr<CameraIntrinsics> camera = io::ReadCameraJson(camera_path);
  if (!camera.ok()) return DataError(kCommand, camera.status());
  absl::StatusOr<std::vector<io::Frame2D>> frames = io::ReadKeypoints2DCsv(input);
  if (!frames.ok()) return DataError(kCommand, frames.status());
  CalibratorOptions options;
  options.known_kappa_index_m = scale_mm / 1000;
  absl::StatusOr<std::unique_ptr<Calibrator>> cal =
      Calibrator::Create(*camera, hand, HandProfile::DefaultAdult(hand), options);
  if (!cal.ok()) return DataError(kCommand, cal.status());
  const auto t0 = std::chrono::steady_clock::now();
  int refused = 0;
  for (const io::Frame2D& f : *frames) {
    if (absl::Status s = (*cal)->AddFrame(f.keypoints); !s.ok()) {
      std::fprintf(stderr, "%s:%d: frame %lld: refused by the calibrator: %s\n", input.c_str(),
                   f.line, static_cast<long long>(f.frame), std::string(s.message()).c_str());
      ++refused;
    }
  }
  const CalibrationProgress progress = (*cal)->Progress();
  absl::StatusOr<CalibrationResult> result = (*cal)->Solve();
  const double seconds = Since(t0);
  std::printf(
      "frames: %zu read, %d seen by the calibrator, %d kept, %d rejected, %d refused; "
      "pose diversity %.2f\n",
      frames->size(), progress.frames_seen, progress.frames_used, progress.frames_rejected, refused,
      progress.diversity);
  if (!result.ok()) {
    return DataError(kCommand, absl::FailedPreconditionError(absl::StrCat(
                                   input, ": no profile estimated: ", result.status().message())));
  }
  const std::string comment = absl::StrCat(
      "handlift calibrate --from-2d ", input, ": ", result->frames_used, " frames, confidence ",
      result->confidence,
      result->scale_from_default ? ", scale from the default kappa_I" : ", scale from --scale-mm");
  if (absl::Status s = io::WriteProfileJson(output, result->profile, comment); !s.ok()) {
    return DataError(kCommand, s);
  }
  std::printf(
      "calibrated from %d frames in %.2f s: confidence %.2f, RMS reprojection residual "
      "%.2f px\nscale: %s\n%s%s%swrote %s\n",
      result->frames_used, seconds, result->confidence, result->rms_residual_px,
      result->scale_from_default
          ? "NOT KNOWN - the default adult's kappa_I was used (give --scale-mm)"
          : absl::StrCat("kappa_I = ", scale_mm, " mm (given)").c_str(),
      DescribeProfile(result->profile).c_str(), result->summary.c_str(),
      result->summary.empty() || result->summary.back() == '\n' ? "" : "\n", output.c_str());
  return kExitOk;
}

int Run(const std::vector<std::string>& args) {
  int exit_code = 0;
  const std::optional<Flags> flags = ParseFlagsOrExit(
      kCommand, args, {{"from-3d"}, {"from-2d"}, {"camera"}, {"hand"}, {"scale-mm"}, {"output"}},
      &exit_code);
  if (!flags) return exit_code;
  absl::StatusOr<Handedness> hand = HandFlag(*flags);
  absl::StatusOr<std::string> output = flags->Required("output");
  for (const absl::Status& s : {hand.status(), output.status()}) {
    if (!s.ok()) return UsageError(kCommand, s.message());
  }
  const bool from3d = flags->Has("from-3d"), from2d = flags->Has("from-2d");
  if (from3d == from2d) return UsageError(kCommand, "give exactly one of --from-3d and --from-2d");
  if (from3d) {
    if (flags->Has("camera") || flags->Has("scale-mm")) {
      return UsageError(kCommand, "--camera and --scale-mm go with --from-2d only");
    }
    return From3D(flags->Get("from-3d"), *hand, *output);
  }
  absl::StatusOr<std::string> camera = flags->Required("camera");
  if (!camera.ok()) return UsageError(kCommand, camera.status().message());
  absl::StatusOr<double> scale = flags->Double("scale-mm", 0, 1, 500);
  if (!scale.ok()) return UsageError(kCommand, scale.status().message());
  return From2D(flags->Get("from-2d"), *camera, *hand, *scale, *output);
}

}  // namespace

const Command& CalibrateCommand() { return kCommand; }

}  // namespace handlift::tools
