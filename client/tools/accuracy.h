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

#include "handlift/client/client.h"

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

}  // namespace handlift::client::tool

#endif  // HANDLIFT_CLIENT_TOOLS_ACCURACY_H_
