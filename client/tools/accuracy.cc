#include "accuracy.h"

#include <cmath>

namespace handlift::client::tool {
namespace {

double DistMm(const Vec3& a, const Vec3& b, const Vec3& shift) {
  const double dx = a.x + shift.x - b.x, dy = a.y + shift.y - b.y, dz = a.z + shift.z - b.z;
  return 1000.0 * std::sqrt(dx * dx + dy * dy + dz * dz);
}

}  // namespace

void Accuracy::AddFrame(const std::array<Vec3, kNumJoints>& predicted,
                        const std::array<Vec3, kNumJoints>& truth) {
  ++lifted_;
  const Vec3 none{};
  const Vec3 shift{truth[0].x - predicted[0].x, truth[0].y - predicted[0].y,
                   truth[0].z - predicted[0].z};
  for (int j = 1; j < kNumJoints; ++j) {
    const double un = DistMm(predicted[j], truth[j], none);
    const double al = DistMm(predicted[j], truth[j], shift);
    sum_unaligned_mm_ += un;
    sum_aligned_mm_ += al;
    for (int i = 0; i < kThresholds; ++i) {
      within_unaligned_[i] += un <= ThresholdMm(i);
      within_aligned_[i] += al <= ThresholdMm(i);
    }
  }
}

double Accuracy::Auc(bool aligned) const {
  const int frames = lifted_ + missing_;
  if (frames == 0) return 0;
  const auto& within = aligned ? within_aligned_ : within_unaligned_;
  const double joints = static_cast<double>(frames) * (kNumJoints - 1);
  double area = 0;
  for (int i = 0; i + 1 < kThresholds; ++i) {
    area += 0.5 * (static_cast<double>(within[i]) + static_cast<double>(within[i + 1])) / joints *
            (ThresholdMm(i + 1) - ThresholdMm(i));
  }
  return area / (ThresholdMm(kThresholds - 1) - ThresholdMm(0));
}

TruthScore::TruthScore(const std::vector<JointFrame>& truth) {
  for (const JointFrame& t : truth) by_frame_[t.frame] = &t;
}

void TruthScore::Lifted(int64_t frame, const std::array<Vec3, kNumJoints>& joints_m) {
  const auto it = by_frame_.find(frame);
  if (it != by_frame_.end()) accuracy_.AddFrame(joints_m, it->second->joints_m);
}

void TruthScore::NotLifted(int64_t frame) {
  if (HasTruth(frame)) accuracy_.AddMissingFrame();
}

double Accuracy::MeanErrorMm(bool aligned) const {
  if (lifted_ == 0) return 0;
  return (aligned ? sum_aligned_mm_ : sum_unaligned_mm_) / (lifted_ * (kNumJoints - 1.0));
}

}  // namespace handlift::client::tool
