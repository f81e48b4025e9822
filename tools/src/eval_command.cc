// handlift eval: the paper's accuracy protocol on a folder with ground truth.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "commands.h"
#include "common.h"
#include "eval.h"
#include "handlift/core/calibrator.h"
#include "handlift/core/skeleton_fit.h"
#include "handlift/io/camera_json.h"
#include "handlift/io/csv.h"
#include "handlift/io/file.h"
#include "handlift/io/profile_json.h"

namespace handlift::tools {
namespace {

constexpr char kUsage[] =
    R"(usage: handlift eval --dataset DIR [--hand right|left] [--sigma 0,3,5] [--joints fl11|all]
                     [--profile P.json | --calibrate gt|2d|2d-fl11] [--method fast|ceres]
                     [--sequence [--no-track | --defer-periodic-search]]
                     [--frames N] [--seed S] [--out-dir D]

The paper's protocol on DIR (joints3d.csv + camera.json): projects the ground
truth with the intrinsics, adds N(0, sigma^2) pixel noise, lifts, and compares
the 20 non-root joints with the ground truth: PCK over 20..50 mm in 2 mm steps
and its AUC (normalised to [0, 1]), with the prediction translated onto the
ground-truth root ("aligned") and as is ("unaligned").
  --dataset DIR      folder with joints3d.csv and camera.json
  --hand right|left  the dataset's hand (default right; STB B1Counting is left)
  --sigma LIST       pixel noise levels, comma-separated (default 0,3,5)
  --joints LIST      fl11: the paper's 11 input keypoints; all: all 21
                     (comma-separated for both; default fl11)
  --calibrate gt     profile fitted to the dataset's 3D ground truth (default;
                     the paper's FL^a)
  --calibrate 2d     profile estimated from the noisy 2D projections of all 21
                     joints, kappa_I taken from the ground truth (the paper's
                     FL^{a,e}), once per noise level; then lifted from --joints
  --calibrate 2d-fl11  the same, the calibrator seeing only the 11 keypoints
  --profile P.json   a given profile instead
  --method NAME      the lifter: fast (Fast Lifting; default) or ceres (the Ceres
                     nonlinear least-squares reference, docs/performance.md)
  --sequence         lift in order, as the server lifts a stream: each frame
                     tracked from the previous one, searched when tracking does
                     not fit and every 30th frame (default: every frame alone)
  --no-track         with --sequence: search every frame, warm-started
  --defer-periodic-search  with --sequence: as the server with the same flag,
                     the frame due for the periodic search is answered by
                     tracking, and its search is run before the next frame
  --frames N         use the first N frames only
  --seed S           noise seed (default 1): same seed, same numbers
  --out-dir D        where pck.csv, summary.csv and pck.svg go (default
                     handlift-eval)
Frames that fail to lift count as misses at every threshold. Exit codes: 0 ok,
1 bad input, 2 usage error.
)";

int Run(const std::vector<std::string>& args);
const Command kCommand = {"eval", "accuracy (PCK / AUC) on a dataset with ground truth", kUsage,
                          &Run};

struct Row {
  double sigma;
  std::string joints;
  ErrorStats stats;
  double lift_s = 0;
  std::string note;  // e.g. the calibration summary
};

int Run(const std::vector<std::string>& args) {
  int exit_code = 0;
  const std::optional<Flags> flags = ParseFlagsOrExit(kCommand, args,
                                                      {{"dataset"},
                                                       {"hand"},
                                                       {"sigma"},
                                                       {"joints"},
                                                       {"profile"},
                                                       {"calibrate"},
                                                       {"method"},
                                                       {"sequence", false},
                                                       {"no-track", false},
                                                       {"defer-periodic-search", false},
                                                       {"frames"},
                                                       {"seed"},
                                                       {"out-dir"}},
                                                      &exit_code);
  if (!flags) return exit_code;
  absl::StatusOr<std::string> dataset = flags->Required("dataset");
  absl::StatusOr<Handedness> hand = HandFlag(*flags, "right");
  absl::StatusOr<std::vector<double>> sigmas = flags->DoubleList("sigma", "0,3,5", 0, 100);
  absl::StatusOr<std::vector<std::string>> joint_sets =
      flags->WordList("joints", "fl11", {"fl11", "all"});
  absl::StatusOr<std::string> calibrate = flags->Choice("calibrate", "gt", {"gt", "2d", "2d-fl11"});
  absl::StatusOr<std::string> method = flags->Choice("method", "fast", kEvalMethods);
  absl::StatusOr<int64_t> max_frames = flags->Int("frames", 0, 1, INT32_MAX);
  absl::StatusOr<int64_t> seed = flags->Int("seed", 1, 0, INT64_MAX);
  for (const absl::Status& s :
       {dataset.status(), hand.status(), sigmas.status(), joint_sets.status(), calibrate.status(),
        method.status(), max_frames.status(), seed.status()}) {
    if (!s.ok()) return UsageError(kCommand, s.message());
  }
  if (flags->Has("profile") && flags->Has("calibrate")) {
    return UsageError(kCommand, "give --profile or --calibrate, not both");
  }
  const std::string out_dir = flags->Get("out-dir", "handlift-eval");
  const bool sequence = flags->Has("sequence");
  const bool track = !flags->Has("no-track");
  if (!track && !sequence) return UsageError(kCommand, "--no-track needs --sequence");
  const bool defer_periodic_search = flags->Has("defer-periodic-search");
  if (defer_periodic_search && (!sequence || !track || *method != "fast")) {
    return UsageError(kCommand,
                      "--defer-periodic-search needs --sequence, tracking and --method fast");
  }
  const std::filesystem::path dir(*dataset);
  const std::string gt_path = (dir / "joints3d.csv").string();
  const std::string camera_path = (dir / "camera.json").string();

  absl::StatusOr<CameraIntrinsics> camera = io::ReadCameraJson(camera_path);
  if (!camera.ok()) return DataError(kCommand, camera.status());
  absl::StatusOr<std::vector<io::Frame3D>> gt =
      io::ReadJoints3DCsv(gt_path, {.required = kAllJointsMask});
  if (!gt.ok()) return DataError(kCommand, gt.status());
  if (*max_frames > 0 && gt->size() > static_cast<size_t>(*max_frames)) gt->resize(*max_frames);
  if (gt->empty()) {
    return DataError(kCommand, absl::InvalidArgumentError(absl::StrCat(gt_path, ": no frames")));
  }
  for (const io::Frame3D& f : *gt) {
    for (int j = 0; j < kNumJoints; ++j) {
      if (f.keypoints.xyz[j].z() <= 0) {
        return DataError(kCommand,
                         absl::InvalidArgumentError(absl::StrFormat(
                             "%s:%d: frame %d: joint %d is not in front of the camera "
                             "(z = %.1f mm), cannot project it",
                             gt_path, f.line, f.frame, j, 1000 * f.keypoints.xyz[j].z())));
      }
    }
  }
  const size_t n = gt->size();

  // The profile, unless it is estimated per noise level from the 2D.
  HandProfile profile;
  std::string profile_note;
  const bool calibrate_2d = !flags->Has("profile") && *calibrate != "gt";
  if (flags->Has("profile")) {
    absl::StatusOr<HandProfile> p = LoadProfile(*flags, *hand, &profile_note);
    if (!p.ok()) return DataError(kCommand, p.status());
    profile = *p;
    profile_note = absl::StrCat("given (", profile_note, ")");
  } else if (!calibrate_2d) {
    std::vector<Keypoints3D> kp;
    for (const io::Frame3D& f : *gt) kp.push_back(f.keypoints);
    CalibrationFrom3DReport report;
    absl::StatusOr<HandProfile> p =
        CalibrateFrom3D(kp, *hand, HandProfile::DefaultAdult(*hand), &report);
    if (!p.ok()) {
      return DataError(
          kCommand,
          absl::InvalidArgumentError(absl::StrCat(
              gt_path, ": calibration from the ground truth failed: ", p.status().message())));
    }
    profile = *p;
    profile_note =
        absl::StrFormat("calibrated from the 3D ground truth (%d frames, RMS fit %.2f mm)",
                        report.frames_used, 1000 * report.rms_fit_error_m);
  }
  // kappa_I from the ground truth, for --calibrate 2d (the paper's FL^{a,e}).
  double known_kappa_index = 0;
  if (calibrate_2d) {
    std::vector<double> d;
    for (const io::Frame3D& f : *gt) {
      d.push_back((f.keypoints.xyz[kIndexMcp] - f.keypoints.xyz[kWrist]).norm());
    }
    std::nth_element(d.begin(), d.begin() + static_cast<long>(d.size() / 2), d.end());
    known_kappa_index = d[d.size() / 2];
    profile_note = absl::StrFormat(
        "estimated per noise level from the noisy 2D of %s (kappa_I = %.1f mm from the ground "
        "truth)",
        *calibrate == "2d" ? "all 21 joints" : "the 11 input keypoints", 1000 * known_kappa_index);
  }

  std::printf("handlift eval: %s, %zu frames, %s hand, method %s, %s\nprofile: %s\n",
              dataset->c_str(), n, std::string(HandednessName(*hand)).c_str(), method->c_str(),
              !sequence ? "every frame alone"
              : defer_periodic_search
                  ? "sequence (tracking, search on misfit; every 30th frame's search deferred "
                    "to the next frame)"
              : track ? "sequence (tracking, search on misfit and every 30th frame)"
                      : "sequence (every frame searched, warm-started)",
              profile_note.c_str());
  if (!calibrate_2d) std::fputs(DescribeProfile(profile).c_str(), stdout);

  std::vector<Row> rows;
  for (size_t si = 0; si < sigmas->size(); ++si) {
    const double sigma = (*sigmas)[si];
    // One noise stream per (seed, sigma), shared by both joint sets.
    std::mt19937_64 rng(static_cast<uint64_t>(*seed) * 0x9e3779b97f4a7c15ull + si + 1);
    std::normal_distribution<double> noise(0.0, sigma > 0 ? sigma : 1.0);
    std::vector<Keypoints2D> noisy(n);
    for (size_t i = 0; i < n; ++i) {
      for (int j = 0; j < kNumJoints; ++j) {
        Eigen::Vector2d px = camera->Project((*gt)[i].keypoints.xyz[j]);
        if (sigma > 0) px += Eigen::Vector2d(noise(rng), noise(rng));
        noisy[i].Set(j, px);
      }
    }
    // The profile of this noise level (FL^{a,e}: from its 2D alone).
    HandProfile sigma_profile = profile;
    std::string note;
    if (calibrate_2d) {
      CalibratorOptions options;
      options.known_kappa_index_m = known_kappa_index;
      absl::StatusOr<std::unique_ptr<Calibrator>> cal =
          Calibrator::Create(*camera, *hand, HandProfile::DefaultAdult(*hand), options);
      if (!cal.ok()) return DataError(kCommand, cal.status());
      for (Keypoints2D k : noisy) {
        if (*calibrate == "2d-fl11") k.present = RequiredJointsMask();
        (*cal)->AddFrame(k).IgnoreError();  // refused frames just do not count
      }
      absl::StatusOr<CalibrationResult> r = (*cal)->Solve();
      if (!r.ok()) {
        return DataError(kCommand, absl::FailedPreconditionError(absl::StrFormat(
                                       "calibration from the 2D (sigma %g) failed: %s", sigma,
                                       r.status().message())));
      }
      sigma_profile = r->profile;
      note = absl::StrFormat("calibrated from %d frames, confidence %.2f", r->frames_used,
                             r->confidence);
    }
    for (const std::string& joints : *joint_sets) {
      Row row{sigma, joints, {}, 0, note};
      std::vector<Keypoints2D> input = noisy;
      if (joints == "fl11") {
        for (Keypoints2D& k : input) k.present = RequiredJointsMask();
      }
      const HandProfile& row_profile = sigma_profile;
      absl::StatusOr<std::unique_ptr<EvalMethod>> m =
          MakeEvalMethod(*method, row_profile, *camera, sequence, track, defer_periodic_search);
      if (!m.ok()) return DataError(kCommand, m.status());
      Progress progress(absl::StrFormat("eval sigma %g %s", sigma, joints),
                        static_cast<int64_t>(n));
      std::vector<absl::StatusOr<Joints3>> out;
      out.reserve(n);
      const auto t0 = std::chrono::steady_clock::now();
      for (size_t i = 0; i < n; ++i) {
        out.push_back((*m)->Lift(input[i]));
        if (i % 64 == 0) progress.Update(static_cast<int64_t>(i));
      }
      row.lift_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      progress.Finish();
      for (size_t i = 0; i < n; ++i) {
        if (out[i].ok()) {
          row.stats.AddFrame(*out[i], (*gt)[i].keypoints.xyz);
        } else {
          row.stats.AddFailedFrame();
        }
      }
      rows.push_back(std::move(row));
    }
  }

  // The table.
  std::printf("\n%8s  %-6s  %11s  %13s  %11s  %13s  %11s  %10s\n", "sigma_px", "joints",
              "AUC_aligned", "AUC_unaligned", "err_al_mm", "err_unal_mm", "failed", "frames/s");
  for (const Row& r : rows) {
    std::printf("%8g  %-6s  %11.4f  %13.4f  %11.2f  %13.2f  %11s  %10.0f%s%s\n", r.sigma,
                r.joints.c_str(), r.stats.AucOf(true), r.stats.AucOf(false),
                r.stats.MeanErrorMm(true), r.stats.MeanErrorMm(false),
                absl::StrCat(r.stats.failed(), "/", r.stats.frames()).c_str(),
                r.lift_s > 0 ? static_cast<double>(r.stats.frames()) / r.lift_s : 0.0,
                r.note.empty() ? "" : "  ", r.note.c_str());
  }

  // CSV and SVG.
  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec) {
    return DataError(kCommand, absl::InvalidArgumentError(
                                   absl::StrCat(out_dir, ": cannot create: ", ec.message())));
  }
  std::string pck_csv = "sigma_px,joints,alignment,threshold_mm,pck\n";
  std::string summary_csv =
      "sigma_px,joints,auc_aligned,auc_unaligned,mean_error_aligned_mm,mean_error_unaligned_mm,"
      "frames,failed,lift_frames_per_s\n";
  std::vector<NamedCurve> curves;
  for (const Row& r : rows) {
    for (bool aligned : {true, false}) {
      const auto pck = r.stats.Pck(aligned);
      for (int i = 0; i < kNumThresholds; ++i) {
        absl::StrAppendFormat(&pck_csv, "%g,%s,%s,%g,%.6f\n", r.sigma, r.joints,
                              aligned ? "aligned" : "unaligned", ThresholdMm(i), pck[i]);
      }
      curves.push_back({absl::StrFormat("sigma %g px, %s, %s (AUC %.3f)", r.sigma, r.joints,
                                        aligned ? "aligned" : "unaligned", Auc(pck)),
                        pck, !aligned});
    }
    absl::StrAppendFormat(&summary_csv, "%g,%s,%.6f,%.6f,%.4f,%.4f,%d,%d,%.1f\n", r.sigma, r.joints,
                          r.stats.AucOf(true), r.stats.AucOf(false), r.stats.MeanErrorMm(true),
                          r.stats.MeanErrorMm(false), r.stats.frames(), r.stats.failed(),
                          r.lift_s > 0 ? static_cast<double>(r.stats.frames()) / r.lift_s : 0.0);
  }
  const std::filesystem::path od(out_dir);
  const std::string title = absl::StrFormat(
      "PCK, %s (%zu frames, %s)",
      dir.filename().empty() ? dir.parent_path().filename().string() : dir.filename().string(), n,
      *method);
  for (const absl::Status& s : {io::WriteFile((od / "pck.csv").string(), pck_csv),
                                io::WriteFile((od / "summary.csv").string(), summary_csv),
                                io::WriteFile((od / "pck.svg").string(), PckSvg(curves, title))}) {
    if (!s.ok()) return DataError(kCommand, s);
  }
  std::printf("\nwrote %s/{pck.csv,summary.csv,pck.svg}\n", out_dir.c_str());
  return kExitOk;
}

}  // namespace

const Command& EvalCommand() { return kCommand; }

}  // namespace handlift::tools
