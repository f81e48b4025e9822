// handlift lift: 2D keypoints -> skeleton-compliant 3D joints.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <memory>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "commands.h"
#include "common.h"
#include "handlift/core/lifter.h"
#include "handlift/io/camera_json.h"
#include "handlift/io/csv.h"

namespace handlift::tools {
namespace {

constexpr char kUsage[] =
    R"(usage: handlift lift --camera CAM.json --input IN.csv --output OUT.csv --hand right|left
                     [--profile P.json] [--sequence [--defer-periodic-search]]
                     [--threads N] [--strict]

Lifts 2D hand keypoints (pixels) to skeleton-compliant 3D joints (Fast Lifting).
  --camera CAM.json  intrinsics {"fx","fy","cx","cy","width","height"} (pixels)
  --input IN.csv     2D keypoints: frame,joint,u_px,v_px[,confidence]; every frame
                     needs the 11 keypoints wrist, thumb MCP, the four finger MCPs
                     and the five tips (more are used when given)
  --output OUT.csv   3D joints: frame,joint,x_mm,y_mm,z_mm, all 21 per lifted frame
  --hand right|left  which hand the keypoints show
  --profile P.json   the user's hand profile (default: the default adult hand)
  --sequence         lift in frame order, each frame warm-started from the previous
                     one, which also resolves ambiguous frames
  --defer-periodic-search  with --sequence: as handlift-server lifts a stream
                     (its default): the frame due for the periodic search is
                     answered by tracking, its search run before the next frame
  --threads N        lift frames in parallel on N threads (default 1; per-frame
                     mode only)
  --strict           a frame that cannot be lifted is an error: exit 1, no output
A frame that cannot be lifted is reported on stderr (line, frame, reason) and left
out of the output. Exit codes: 0 ok, 1 bad input (or failed frames with --strict),
2 usage error.
)";

int Run(const std::vector<std::string>& args);
const Command kCommand = {"lift", "2D keypoints -> skeleton-compliant 3D joints", kUsage, &Run};

constexpr int kMaxReported = 100;
constexpr size_t kChunk = 64;

double Since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

int Run(const std::vector<std::string>& args) {
  int exit_code = 0;
  const std::optional<Flags> flags = ParseFlagsOrExit(kCommand, args,
                                                      {{"camera"},
                                                       {"input"},
                                                       {"output"},
                                                       {"hand"},
                                                       {"profile"},
                                                       {"threads"},
                                                       {"sequence", false},
                                                       {"defer-periodic-search", false},
                                                       {"strict", false}},
                                                      &exit_code);
  if (!flags) return exit_code;
  absl::StatusOr<std::string> camera_path = flags->Required("camera");
  absl::StatusOr<std::string> input = flags->Required("input");
  absl::StatusOr<std::string> output = flags->Required("output");
  absl::StatusOr<Handedness> hand = HandFlag(*flags);
  absl::StatusOr<int64_t> threads = flags->Int("threads", 1, 1, 256);
  for (const absl::Status& s :
       {camera_path.status(), input.status(), output.status(), hand.status(), threads.status()}) {
    if (!s.ok()) return UsageError(kCommand, s.message());
  }
  const bool sequence = flags->Has("sequence");
  const bool strict = flags->Has("strict");
  const bool defer_periodic_search = flags->Has("defer-periodic-search");
  if (defer_periodic_search && !sequence) {
    return UsageError(kCommand, "--defer-periodic-search needs --sequence");
  }
  if (sequence && *threads > 1) {
    return UsageError(kCommand, "--sequence lifts frames in order; it cannot use --threads > 1");
  }

  absl::StatusOr<CameraIntrinsics> camera = io::ReadCameraJson(*camera_path);
  if (!camera.ok()) return DataError(kCommand, camera.status());
  std::string profile_source;
  absl::StatusOr<HandProfile> profile = LoadProfile(*flags, *hand, &profile_source);
  if (!profile.ok()) return DataError(kCommand, profile.status());

  const auto t_read = std::chrono::steady_clock::now();
  absl::StatusOr<std::vector<io::Frame2D>> frames =
      io::ReadKeypoints2DCsv(*input, {.required = RequiredJointsMask()});
  if (!frames.ok()) return DataError(kCommand, frames.status());
  const double read_s = Since(t_read);

  LiftOptions lift_options;
  lift_options.defer_periodic_search = defer_periodic_search;
  absl::StatusOr<Lifter> lifter =
      Lifter::Create(std::make_shared<const HandProfile>(*profile), lift_options);
  if (!lifter.ok()) {
    return DataError(
        kCommand, absl::InvalidArgumentError(absl::StrCat(
                      profile_source, ": cannot build the lifter: ", lifter.status().message())));
  }

  const size_t n = frames->size();
  std::vector<io::Frame3D> lifted(n);
  std::vector<absl::Status> status(n);
  std::vector<double> residual(n, 0);
  Progress progress("lift", static_cast<int64_t>(n));
  const auto t_lift = std::chrono::steady_clock::now();

  auto lift_one = [&](size_t i, absl::StatusOr<LiftResult> r) {
    if (!r.ok()) {
      status[i] = r.status();
      return;
    }
    lifted[i].frame = (*frames)[i].frame;
    for (int j = 0; j < kNumJoints; ++j) lifted[i].keypoints.Set(j, r->joints[j]);
    residual[i] = r->residual_px;
  };
  if (sequence) {
    SequenceLifter seq(*lifter);
    for (size_t i = 0; i < n; ++i) {
      lift_one(i, seq.Lift((*frames)[i].keypoints, *camera));
      if (i % kChunk == 0) progress.Update(static_cast<int64_t>(i));
    }
  } else {
    std::atomic<size_t> next{0}, done{0};
    auto worker = [&](bool report) {
      while (true) {
        const size_t begin = next.fetch_add(kChunk);
        if (begin >= n) return;
        const size_t end = std::min(n, begin + kChunk);
        for (size_t i = begin; i < end; ++i)
          lift_one(i, lifter->Lift((*frames)[i].keypoints, *camera));
        const size_t d = done.fetch_add(end - begin) + (end - begin);
        if (report) progress.Update(static_cast<int64_t>(d));
      }
    };
    if (*threads == 1) {
      worker(true);
    } else {
      std::vector<std::thread> pool;
      for (int64_t t = 0; t < *threads; ++t) pool.emplace_back(worker, false);
      while (done.load() < n) {
        progress.Update(static_cast<int64_t>(done.load()));
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
      for (std::thread& t : pool) t.join();
    }
  }
  progress.Finish();
  const double lift_s = Since(t_lift);

  // Failures, in frame order.
  int failed = 0;
  double residual_sum = 0;
  std::vector<io::Frame3D> out;
  out.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    if (!status[i].ok()) {
      if (failed < kMaxReported) {
        std::fprintf(stderr, "%s:%d: frame %lld: cannot lift: %s\n", input->c_str(),
                     (*frames)[i].line, static_cast<long long>((*frames)[i].frame),
                     std::string(status[i].message()).c_str());
      }
      ++failed;
      continue;
    }
    residual_sum += residual[i];
    out.push_back(std::move(lifted[i]));
  }
  if (failed > kMaxReported) {
    std::fprintf(stderr, "... and %d more frames could not be lifted\n", failed - kMaxReported);
  }
  if (strict && failed > 0) {
    std::fprintf(stderr,
                 "handlift lift: error: %d of %zu frames could not be lifted (--strict); "
                 "nothing written\n",
                 failed, n);
    return kExitDataError;
  }

  const auto t_write = std::chrono::steady_clock::now();
  if (absl::Status s = io::WriteJoints3DCsv(*output, out); !s.ok()) return DataError(kCommand, s);
  const double write_s = Since(t_write);

  std::fprintf(stderr,
               "handlift lift: %zu/%zu frames lifted, %d failed; profile: %s; lift: %s%s; "
               "mean reprojection residual %.3f px; read %.3f s, write %.3f s -> %s\n",
               out.size(), n, failed, profile_source.c_str(),
               Rate(static_cast<int64_t>(n), lift_s).c_str(),
               *threads > 1 ? absl::StrCat(" on ", *threads, " threads").c_str() : "",
               out.empty() ? 0.0 : residual_sum / static_cast<double>(out.size()), read_s, write_s,
               output->c_str());
  return kExitOk;
}

}  // namespace

const Command& LiftCommand() { return kCommand; }

}  // namespace handlift::tools
