// The accuracy protocol of `handlift eval` (the paper's, §3): PCK over
// 20..50 mm in 2 mm steps on the 20 non-root joints, its AUC, root-aligned
// and unaligned; the methods being compared; the CSV and SVG outputs.
#ifndef HANDLIFT_TOOLS_SRC_EVAL_H_
#define HANDLIFT_TOOLS_SRC_EVAL_H_

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "handlift/core/camera.h"
#include "handlift/core/hand_profile.h"
#include "handlift/core/joints.h"
#include "handlift/core/lifter.h"

namespace handlift::tools {

// PCK thresholds: 20, 22, ..., 50 mm.
inline constexpr int kNumThresholds = 16;
inline constexpr double kFirstThresholdMm = 20;
inline constexpr double kThresholdStepMm = 2;
double ThresholdMm(int i);

// Area under a PCK curve sampled at ThresholdMm(0..15): trapezoid rule,
// divided by the 30 mm range, so a perfect method scores 1.
double Auc(const std::array<double, kNumThresholds>& pck);

// Collects per-joint errors of the 20 non-root joints (MediaPipe 1..20).
// "Aligned": the prediction is translated so that its root (joint 0)
// coincides with the ground truth's. A frame that could not be lifted counts
// as 20 misses at every threshold, so failures lower the PCK instead of
// vanishing from it. Not thread-safe.
class ErrorStats {
 public:
  void AddFrame(const Joints3& predicted, const Joints3& truth);
  void AddFailedFrame() { ++failed_; }

  int frames() const { return lifted_ + failed_; }
  int lifted() const { return lifted_; }
  int failed() const { return failed_; }
  // Fraction of all joints (failed frames included) within ThresholdMm(i).
  std::array<double, kNumThresholds> Pck(bool aligned) const;
  double AucOf(bool aligned) const { return Auc(Pck(aligned)); }
  // Mean error over the lifted frames' joints, mm (NaN if none lifted).
  double MeanErrorMm(bool aligned) const;

 private:
  int lifted_ = 0, failed_ = 0;
  std::array<int64_t, kNumThresholds> within_aligned_{}, within_unaligned_{};
  double sum_aligned_mm_ = 0, sum_unaligned_mm_ = 0;
};

// One way of lifting frames for the comparison. A method may keep state
// between frames (sequence mode); frames come in order.
class EvalMethod {
 public:
  virtual ~EvalMethod() = default;
  // 21 joints, camera frame, metres; an error marks the frame failed.
  virtual absl::StatusOr<Joints3> Lift(const Keypoints2D& keypoints) = 0;
};

// The methods `--method` accepts. "fast": Fast Lifting (handlift::Lifter, or
// SequenceLifter when `sequence`, tracking unless `track` is false, deferring the periodic search
// when `defer_periodic_search`: LiftOptions). "ceres": the classical
// reference lifter (handlift::CeresLifter, tools/ceres; warm-started in sequence mode). New methods
// are added here and to kEvalMethods.
inline const std::vector<std::string> kEvalMethods = {"fast", "ceres"};
absl::StatusOr<std::unique_ptr<EvalMethod>> MakeEvalMethod(absl::string_view name,
                                                           const HandProfile& profile,
                                                           const CameraIntrinsics& camera,
                                                           bool sequence, bool track = true,
                                                           bool defer_periodic_search = false);

// One curve of a plot.
struct NamedCurve {
  std::string label;
  std::array<double, kNumThresholds> pck;
  bool dashed = false;
};

// A self-contained SVG: axes with ticks and labels, one polyline per curve,
// a legend. Hand-written, no dependencies.
std::string PckSvg(const std::vector<NamedCurve>& curves, absl::string_view title);

}  // namespace handlift::tools

#endif  // HANDLIFT_TOOLS_SRC_EVAL_H_
