// handlift fit: noisy 3D keypoints -> the nearest skeleton-compliant pose.
#include <chrono>
#include <cstdio>
#include <memory>

#include "absl/strings/str_cat.h"
#include "commands.h"
#include "common.h"
#include "handlift/core/skeleton_fit.h"
#include "handlift/io/csv.h"

namespace handlift::tools {
namespace {

constexpr char kUsage[] =
    R"(usage: handlift fit --input IN3D.csv --output OUT.csv --hand right|left [--profile P.json]
                    [--strict]

Denoising: fits the hand model to 3D keypoints and writes the nearest
skeleton-compliant pose (paper eq. 8 per frame).
  --input IN3D.csv   3D keypoints: frame,joint,x_mm,y_mm,z_mm (camera frame, mm);
                     every frame needs the 11 keypoints wrist, thumb MCP, the four
                     finger MCPs and the five tips
  --output OUT.csv   the fitted 3D joints, all 21 per fitted frame
  --hand right|left  which hand
  --profile P.json   the user's hand profile (default: the default adult hand)
  --strict           a frame that cannot be fitted is an error: exit 1, no output
A frame that cannot be fitted is reported on stderr and left out of the output.
Exit codes: 0 ok, 1 bad input, 2 usage error.
)";

int Run(const std::vector<std::string>& args);
const Command kCommand = {"fit", "3D keypoints -> nearest skeleton-compliant pose", kUsage, &Run};

int Run(const std::vector<std::string>& args) {
  int exit_code = 0;
  const std::optional<Flags> flags = ParseFlagsOrExit(
      kCommand, args, {{"input"}, {"output"}, {"hand"}, {"profile"}, {"strict", false}},
      &exit_code);
  if (!flags) return exit_code;
  absl::StatusOr<std::string> input = flags->Required("input");
  absl::StatusOr<std::string> output = flags->Required("output");
  absl::StatusOr<Handedness> hand = HandFlag(*flags);
  for (const absl::Status& s : {input.status(), output.status(), hand.status()}) {
    if (!s.ok()) return UsageError(kCommand, s.message());
  }
  std::string profile_source;
  absl::StatusOr<HandProfile> profile = LoadProfile(*flags, *hand, &profile_source);
  if (!profile.ok()) return DataError(kCommand, profile.status());
  absl::StatusOr<std::vector<io::Frame3D>> frames =
      io::ReadJoints3DCsv(*input, {.required = RequiredJointsMask()});
  if (!frames.ok()) return DataError(kCommand, frames.status());
  absl::StatusOr<SkeletonFitter> fitter =
      SkeletonFitter::Create(std::make_shared<const HandProfile>(*profile));
  if (!fitter.ok()) {
    return DataError(
        kCommand, absl::InvalidArgumentError(absl::StrCat(
                      profile_source, ": cannot build the fitter: ", fitter.status().message())));
  }

  Progress progress("fit", static_cast<int64_t>(frames->size()));
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<io::Frame3D> out;
  out.reserve(frames->size());
  int failed = 0;
  double rms_sum_mm = 0;
  for (size_t i = 0; i < frames->size(); ++i) {
    const io::Frame3D& in = (*frames)[i];
    absl::StatusOr<LiftResult> r = fitter->Fit(in.keypoints);
    if (!r.ok()) {
      std::fprintf(stderr, "%s:%d: frame %lld: cannot fit: %s\n", input->c_str(), in.line,
                   static_cast<long long>(in.frame), std::string(r.status().message()).c_str());
      ++failed;
      continue;
    }
    io::Frame3D f;
    f.frame = in.frame;
    for (int j = 0; j < kNumJoints; ++j) f.keypoints.Set(j, r->joints[j]);
    out.push_back(std::move(f));
    rms_sum_mm += 1000 * r->residual_px;  // the fitter stores the RMS 3D distance, metres
    if (i % 64 == 0) progress.Update(static_cast<int64_t>(i));
  }
  progress.Finish();
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (flags->Has("strict") && failed > 0) {
    std::fprintf(stderr,
                 "handlift fit: error: %d of %zu frames could not be fitted (--strict); nothing "
                 "written\n",
                 failed, frames->size());
    return kExitDataError;
  }
  if (absl::Status s = io::WriteJoints3DCsv(*output, out); !s.ok()) return DataError(kCommand, s);
  std::fprintf(stderr,
               "handlift fit: %zu/%zu frames fitted, %d failed; profile: %s; %s; mean RMS "
               "distance input -> fit %.2f mm -> %s\n",
               out.size(), frames->size(), failed, profile_source.c_str(),
               Rate(static_cast<int64_t>(frames->size()), seconds).c_str(),
               out.empty() ? 0.0 : rms_sum_mm / static_cast<double>(out.size()), output->c_str());
  return kExitOk;
}

}  // namespace

const Command& FitCommand() { return kCommand; }

}  // namespace handlift::tools
