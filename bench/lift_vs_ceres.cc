// Fast Lifting vs the classical Ceres lifter (tools/ceres), side by side on
// the same data: the paper's protocol on a dataset with 3D ground truth
// (default: the shared STB B1Counting sequence, a LEFT hand whose joint 0 is
// the palm centre), the profile fitted to the ground truth with
// handlift::CalibrateFrom3D, N(0, sigma^2) pixel noise, every frame lifted
// on its own (no warm start), single thread. Prints AUC (PCK 20-50 mm, 2 mm
// steps, the 20 non-root joints; root-aligned and unaligned), mean errors
// and frames/s of both (by thread CPU time, robust on a shared machine, and
// by the wall clock), and the per-frame speed ratio.
//
// The noise stream is the one `handlift eval` draws for the first sigma of
// its list with the same --seed, so the Fast Lifting row can be checked
// against `handlift eval --sigma S --method fast`.
//
// usage: lift_vs_ceres [--dataset DIR] [--hand left|right] [--sigma S]
//                      [--seed N] [--joints fl11|all] [--frames N]
//                      [--min-time-s T] [--ceres-numeric] [--json PATH]
//                      [--ceres-starts 1|2] [--ceres-finger-starts N] [--ceres-prior-px W]
//                      [--ceres-initial-theta RAD] [--ceres-max-iterations N]
//                      [--ceres-function-tolerance T]
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_format.h"
#include "handlift/ceres_lifter.h"
#include "handlift/core/lifter.h"
#include "handlift/core/skeleton_fit.h"
#include "handlift/io/camera_json.h"
#include "handlift/io/csv.h"

namespace handlift {
namespace {

constexpr int kThresholds = 16;  // 20, 22, ..., 50 mm

// The paper's PCK / AUC (the same definition as tools/src/eval.h): a failed
// frame counts as 20 misses.
struct Accuracy {
  std::array<int64_t, kThresholds> within_aligned{}, within_unaligned{};
  int64_t joints = 0;
  int failed = 0;
  double sum_aligned_mm = 0, sum_unaligned_mm = 0;
  int64_t lifted_joints = 0;

  void Add(const Joints3& pred, const Joints3& truth) {
    const Eigen::Vector3d shift = truth[kWrist] - pred[kWrist];
    for (int j = 1; j < kNumJoints; ++j) {
      const double eu = 1000 * (pred[j] - truth[j]).norm();
      const double ea = 1000 * (pred[j] + shift - truth[j]).norm();
      for (int t = 0; t < kThresholds; ++t) {
        const double thr = 20 + 2 * t;
        within_unaligned[t] += eu <= thr;
        within_aligned[t] += ea <= thr;
      }
      sum_aligned_mm += ea;
      sum_unaligned_mm += eu;
      ++lifted_joints;
      ++joints;
    }
  }
  void AddFailed() {
    ++failed;
    joints += kNumJoints - 1;
  }
  double Auc(bool aligned) const {
    const auto& w = aligned ? within_aligned : within_unaligned;
    double area = 0;
    for (int t = 0; t + 1 < kThresholds; ++t) {
      area += 0.5 * static_cast<double>(w[t] + w[t + 1]) / static_cast<double>(joints) * 2;
    }
    return area / 30;
  }
  double MeanMm(bool aligned) const {
    return (aligned ? sum_aligned_mm : sum_unaligned_mm) / static_cast<double>(lifted_joints);
  }
};

struct MethodResult {
  std::string name;
  Accuracy accuracy;
  // Per frame, by this thread's CPU time (what the method costs, whatever
  // else the machine runs) and by the wall clock.
  double frames_per_s = 0;
  double us_per_frame = 0;
  double wall_frames_per_s = 0;
  double mean_iterations = 0;
};

double ThreadCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

template <typename LiftFn>
MethodResult Run(const std::string& name, const std::vector<Keypoints2D>& input,
                 const std::vector<io::Frame3D>& gt, double min_time_s, LiftFn lift) {
  MethodResult m;
  m.name = name;
  std::vector<absl::StatusOr<LiftResult>> out(input.size(), absl::UnknownError("not run"));
  // Timed passes over all frames until min_time_s of CPU time (at least one).
  int passes = 0;
  double elapsed = 0, cpu = 0;
  while (passes == 0 || cpu < min_time_s) {
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = ThreadCpuSeconds();
    for (size_t i = 0; i < input.size(); ++i) out[i] = lift(input[i]);
    cpu += ThreadCpuSeconds() - c0;
    elapsed += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ++passes;
  }
  const double frames = static_cast<double>(input.size()) * passes;
  m.frames_per_s = frames / cpu;
  m.us_per_frame = 1e6 * cpu / frames;
  m.wall_frames_per_s = frames / elapsed;
  double iterations = 0;
  for (size_t i = 0; i < input.size(); ++i) {
    if (out[i].ok()) {
      m.accuracy.Add(out[i]->joints, gt[i].keypoints.xyz);
      iterations += out[i]->iterations;
    } else {
      m.accuracy.AddFailed();
    }
  }
  m.mean_iterations = iterations / static_cast<double>(input.size());
  return m;
}

int Usage(const char* why) {
  std::fprintf(stderr,
               "lift_vs_ceres: %s\nusage: lift_vs_ceres [--dataset DIR] [--hand left|right] "
               "[--sigma S] [--seed N] [--joints fl11|all] [--frames N] [--min-time-s T] "
               "[--ceres-numeric] [--json PATH] [--ceres-starts 1|2] [--ceres-finger-starts N] "
               "[--ceres-prior-px W] "
               "[--ceres-initial-theta RAD] [--ceres-max-iterations N] "
               "[--ceres-function-tolerance T]\n",
               why);
  return 2;
}

int Main(int argc, char** argv) {
  std::string dataset = std::string(HANDLIFT_SHARED_DIR) + "/data/stb_b1counting";
  std::string hand_name = "left", joints = "fl11", json;
  double sigma = 3, min_time_s = 1.0;
  int64_t seed = 1, max_frames = 0;
  bool numeric = false;
  CeresLifterOptions ceres_options;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char** out) {
      if (i + 1 >= argc) return false;
      *out = argv[++i];
      return true;
    };
    const char* v = nullptr;
    if (a == "--ceres-numeric") {
      numeric = true;
    } else if (a == "--dataset" && value(&v)) {
      dataset = v;
    } else if (a == "--hand" && value(&v)) {
      hand_name = v;
    } else if (a == "--joints" && value(&v)) {
      joints = v;
    } else if (a == "--json" && value(&v)) {
      json = v;
    } else if (a == "--sigma" && value(&v)) {
      if (!absl::SimpleAtod(v, &sigma) || !(sigma >= 0)) return Usage("--sigma: need a number >= 0");
    } else if (a == "--min-time-s" && value(&v)) {
      if (!absl::SimpleAtod(v, &min_time_s)) return Usage("--min-time-s: need a number");
    } else if (a == "--seed" && value(&v)) {
      if (!absl::SimpleAtoi(v, &seed) || seed < 0) return Usage("--seed: need an integer >= 0");
    } else if (a == "--ceres-starts" && value(&v)) {
      if (!absl::SimpleAtoi(v, &ceres_options.full_starts)) return Usage("--ceres-starts: 1 or 2");
    } else if (a == "--ceres-finger-starts" && value(&v)) {
      if (!absl::SimpleAtoi(v, &ceres_options.finger_starts)) {
        return Usage("--ceres-finger-starts: integer");
      }
    } else if (a == "--ceres-prior-px" && value(&v)) {
      if (!absl::SimpleAtod(v, &ceres_options.prior_px)) return Usage("--ceres-prior-px: number");
    } else if (a == "--ceres-initial-theta" && value(&v)) {
      if (!absl::SimpleAtod(v, &ceres_options.initial_theta)) {
        return Usage("--ceres-initial-theta: number");
      }
    } else if (a == "--ceres-max-iterations" && value(&v)) {
      if (!absl::SimpleAtoi(v, &ceres_options.max_iterations)) {
        return Usage("--ceres-max-iterations: integer");
      }
    } else if (a == "--ceres-function-tolerance" && value(&v)) {
      if (!absl::SimpleAtod(v, &ceres_options.function_tolerance)) {
        return Usage("--ceres-function-tolerance: number");
      }
    } else if (a == "--frames" && value(&v)) {
      if (!absl::SimpleAtoi(v, &max_frames) || max_frames < 1) return Usage("--frames: need >= 1");
    } else {
      return Usage(("unknown or incomplete argument " + a).c_str());
    }
  }
  Handedness hand;
  if (!ParseHandedness(hand_name, &hand)) return Usage("--hand: right or left");
  if (joints != "fl11" && joints != "all") return Usage("--joints: fl11 or all");

  absl::StatusOr<CameraIntrinsics> camera = io::ReadCameraJson(dataset + "/camera.json");
  if (!camera.ok()) {
    std::fprintf(stderr, "lift_vs_ceres: %s\n", std::string(camera.status().message()).c_str());
    return 1;
  }
  absl::StatusOr<std::vector<io::Frame3D>> gt =
      io::ReadJoints3DCsv(dataset + "/joints3d.csv", {.required = kAllJointsMask});
  if (!gt.ok()) {
    std::fprintf(stderr, "lift_vs_ceres: %s\n", std::string(gt.status().message()).c_str());
    return 1;
  }
  if (max_frames > 0 && gt->size() > static_cast<size_t>(max_frames)) gt->resize(max_frames);

  std::vector<Keypoints3D> kp3;
  for (const io::Frame3D& f : *gt) kp3.push_back(f.keypoints);
  CalibrationFrom3DReport report;
  absl::StatusOr<HandProfile> profile =
      CalibrateFrom3D(kp3, hand, HandProfile::DefaultAdult(hand), &report);
  if (!profile.ok()) {
    std::fprintf(stderr, "lift_vs_ceres: calibration from the ground truth failed: %s\n",
                 std::string(profile.status().message()).c_str());
    return 1;
  }
  auto shared = std::make_shared<const HandProfile>(*profile);

  // The noise of `handlift eval` for the first sigma of its list.
  std::mt19937_64 rng(static_cast<uint64_t>(seed) * 0x9e3779b97f4a7c15ull + 0 + 1);
  std::normal_distribution<double> noise(0.0, sigma > 0 ? sigma : 1.0);
  std::vector<Keypoints2D> input(gt->size());
  for (size_t i = 0; i < gt->size(); ++i) {
    for (int j = 0; j < kNumJoints; ++j) {
      Eigen::Vector2d px = camera->Project((*gt)[i].keypoints.xyz[j]);
      if (sigma > 0) px += Eigen::Vector2d(noise(rng), noise(rng));
      input[i].Set(j, px);
    }
    if (joints == "fl11") input[i].present = RequiredJointsMask();
  }

  absl::StatusOr<Lifter> fl = Lifter::Create(shared);
  ceres_options.numeric_derivatives = numeric;
  absl::StatusOr<CeresLifter> ceres = CeresLifter::Create(shared, ceres_options);
  if (!fl.ok() || !ceres.ok()) {
    std::fprintf(stderr, "lift_vs_ceres: %s\n",
                 std::string((!fl.ok() ? fl.status() : ceres.status()).message()).c_str());
    return 1;
  }
  std::printf("lift_vs_ceres: %s, %zu frames, %s hand, sigma %g px, seed %lld, joints %s\n"
              "profile: calibrated from the 3D ground truth (%d frames, RMS fit %.2f mm)\n"
              "ceres: %s derivatives, %d palm start(s), %d finger start(s), prior %.2f px/rad, "
              "initial theta %.2f, "
              "max %d iterations, function tolerance %g\n\n",
              dataset.c_str(), gt->size(), hand_name.c_str(), sigma,
              static_cast<long long>(seed), joints.c_str(), report.frames_used,
              1000 * report.rms_fit_error_m, numeric ? "numeric (central)" : "automatic",
              ceres_options.full_starts, ceres_options.finger_starts, ceres_options.prior_px,
              ceres_options.initial_theta,
              ceres_options.max_iterations, ceres_options.function_tolerance);
  std::vector<MethodResult> results;
  results.push_back(Run("fast_lifting", input, *gt, min_time_s,
                        [&](const Keypoints2D& k) { return fl->Lift(k, *camera); }));
  // Ceres is timed over one pass (it takes seconds already).
  results.push_back(Run(numeric ? "ceres_numeric" : "ceres", input, *gt, 0,
                        [&](const Keypoints2D& k) { return ceres->Lift(k, *camera); }));

  std::printf("%-14s %11s %13s %10s %12s %7s %12s %11s %13s %7s\n", "method", "AUC_aligned",
              "AUC_unaligned", "err_al_mm", "err_unal_mm", "failed", "frames/cpu-s",
              "cpu-us/frm", "frames/wall-s", "iters");
  for (const MethodResult& m : results) {
    std::printf("%-14s %11.4f %13.4f %10.2f %12.2f %7d %12.0f %11.1f %13.0f %7.1f\n",
                m.name.c_str(), m.accuracy.Auc(true), m.accuracy.Auc(false),
                m.accuracy.MeanMm(true), m.accuracy.MeanMm(false), m.accuracy.failed,
                m.frames_per_s, m.us_per_frame, m.wall_frames_per_s, m.mean_iterations);
  }
  const double speedup = results[0].frames_per_s / results[1].frames_per_s;
  const double d_al = results[1].accuracy.Auc(true) - results[0].accuracy.Auc(true);
  const double d_un = results[1].accuracy.Auc(false) - results[0].accuracy.Auc(false);
  std::printf("\nFast Lifting is %.0fx faster per frame than Ceres (CPU time; %.0fx by the wall "
              "clock); Ceres AUC minus FL AUC: aligned %+.4f, unaligned %+.4f\n",
              speedup, results[0].wall_frames_per_s / results[1].wall_frames_per_s, d_al, d_un);
  if (!json.empty()) {
    std::ofstream f(json);
    f << absl::StrFormat("{\"dataset\":\"%s\",\"frames\":%zu,\"sigma_px\":%g,\"seed\":%d,"
                         "\"joints\":\"%s\",\"methods\":[",
                         dataset, gt->size(), sigma, seed, joints);
    for (size_t i = 0; i < results.size(); ++i) {
      const MethodResult& m = results[i];
      f << absl::StrFormat("%s{\"name\":\"%s\",\"auc_aligned\":%.6f,\"auc_unaligned\":%.6f,"
                           "\"mean_error_aligned_mm\":%.4f,\"mean_error_unaligned_mm\":%.4f,"
                           "\"failed\":%d,\"cpu_frames_per_s\":%.2f,\"cpu_us_per_frame\":%.3f,"
                           "\"wall_frames_per_s\":%.2f,\"mean_iterations\":%.2f}",
                           i ? "," : "", m.name, m.accuracy.Auc(true), m.accuracy.Auc(false),
                           m.accuracy.MeanMm(true), m.accuracy.MeanMm(false), m.accuracy.failed,
                           m.frames_per_s, m.us_per_frame, m.wall_frames_per_s,
                           m.mean_iterations);
    }
    f << absl::StrFormat("],\"speedup\":%.2f}\n", speedup);
    if (!f) {
      std::fprintf(stderr, "lift_vs_ceres: %s: cannot write\n", json.c_str());
      return 1;
    }
  }
  return 0;
}

}  // namespace
}  // namespace handlift

int main(int argc, char** argv) { return handlift::Main(argc, argv); }
