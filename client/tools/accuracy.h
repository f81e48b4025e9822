// Accuracy of lifted poses against ground truth, by the protocol of
// `handlift eval` (tools/src/eval.h): errors of the 20 non-root joints, PCK
// at 20, 22, ..., 50 mm, AUC by the trapezoid rule over that range,
// root-aligned (prediction translated so its wrist meets the truth's) and
// unaligned. A frame without a pose counts as 20 misses in the PCK, as in
// eval, so dropped frames lower the figure instead of vanishing from it.
#ifndef HANDLIFT_CLIENT_TOOLS_ACCURACY_H_
#define HANDLIFT_CLIENT_TOOLS_ACCURACY_H_

#include <array>
#include <cstdint>
#include <map>
#include <vector>

#include "handlift/client/client.h"
#include "tool_files.h"

namespace handlift::client::tool {

class Accuracy {
 public:
  static constexpr int kThresholds = 16;
  static double ThresholdMm(int i) { return 20.0 + 2.0 * i; }

  // Joints in METRES, MediaPipe order.
  void AddFrame(const std::array<Vec3, kNumJoints>& predicted,
                const std::array<Vec3, kNumJoints>& truth);
  void AddMissingFrame() { ++missing_; }

  int lifted() const { return lifted_; }
  int missing() const { return missing_; }
  double Auc(bool aligned) const;
  double MeanErrorMm(bool aligned) const;  // over lifted frames; 0 if none

 private:
  int lifted_ = 0, missing_ = 0;
  std::array<int64_t, kThresholds> within_aligned_{}, within_unaligned_{};
  double sum_aligned_mm_ = 0, sum_unaligned_mm_ = 0;
};

// A run's accuracy against ground truth that may cover only some of its
// frames: a frame the truth has scores its pose's errors, or 20 misses when
// it has no lifted pose (the lift failed, or no answer came); a frame the
// truth does not have is not scored at all, lifted or not.
class TruthScore {
 public:
  TruthScore() = default;
  // Keeps pointers into `truth`, which must outlive this.
  explicit TruthScore(const std::vector<JointFrame>& truth);

  bool HasTruth(int64_t frame) const { return by_frame_.count(frame) > 0; }
  void Lifted(int64_t frame, const std::array<Vec3, kNumJoints>& joints_m);
  void NotLifted(int64_t frame);
  const Accuracy& accuracy() const { return accuracy_; }

 private:
  std::map<int64_t, const JointFrame*> by_frame_;
  Accuracy accuracy_;
};

}  // namespace handlift::client::tool

#endif  // HANDLIFT_CLIENT_TOOLS_ACCURACY_H_
