// handlift-client's --truth scoring (client/tools/accuracy.h): AUC and errors
// by `handlift eval`'s protocol, and which frames count when the truth covers
// only some of the input.
#include "accuracy.h"

#include <gtest/gtest.h>

#include <vector>

namespace handlift::client::tool {
namespace {

JointFrame TruthFrame(int64_t frame, double z_m) {
  JointFrame t;
  t.frame = frame;
  t.mask = (1u << kNumJoints) - 1;
  for (int j = 0; j < kNumJoints; ++j) t.joints_m[j] = {0.01 * j, 0.002 * j, z_m};
  return t;
}

// Moves every joint but the wrist by `mm` along x.
std::array<Vec3, kNumJoints> Off(const JointFrame& t, double mm) {
  std::array<Vec3, kNumJoints> p = t.joints_m;
  for (int j = 1; j < kNumJoints; ++j) p[j].x += mm / 1000;
  return p;
}

TEST(AccuracyTest, ExactIsOneMissIsZeroAndBothAverage) {
  const JointFrame t = TruthFrame(0, 0.5);
  Accuracy a;
  a.AddFrame(t.joints_m, t.joints_m);
  EXPECT_DOUBLE_EQ(a.Auc(true), 1.0);
  EXPECT_DOUBLE_EQ(a.MeanErrorMm(false), 0.0);
  a.AddMissingFrame();
  EXPECT_DOUBLE_EQ(a.Auc(true), 0.5);
  EXPECT_DOUBLE_EQ(a.Auc(false), 0.5);
  EXPECT_EQ(a.lifted(), 1);
  EXPECT_EQ(a.missing(), 1);
  Accuracy far;
  far.AddFrame(Off(t, 60), t.joints_m);  // beyond 50 mm: no PCK at all
  EXPECT_DOUBLE_EQ(far.Auc(true), 0.0);
  EXPECT_NEAR(far.MeanErrorMm(true), 60.0, 1e-9);
}

// The truth covers frames 10 and 11 of an input with more: a frame it does
// not have is not scored, whether lifted, failed or unanswered; a frame it
// has and that got no lifted pose is a miss.
TEST(AccuracyTest, FramesTheTruthDoesNotCoverAreNotScored) {
  const std::vector<JointFrame> truth = {TruthFrame(10, 0.5), TruthFrame(11, 0.6)};
  TruthScore score(truth);
  EXPECT_TRUE(score.HasTruth(10));
  EXPECT_FALSE(score.HasTruth(12));
  score.Lifted(10, Off(truth[0], 30));
  score.NotLifted(11);                   // e.g. failed to lift, or dropped
  score.NotLifted(12);                   // unanswered, no truth
  score.NotLifted(13);                   // failed, no truth
  score.Lifted(14, Off(truth[0], 500));  // lifted, no truth: not an error either
  EXPECT_EQ(score.accuracy().lifted(), 1);
  EXPECT_EQ(score.accuracy().missing(), 1);

  Accuracy expected;  // what the covered frames alone give
  expected.AddFrame(Off(truth[0], 30), truth[0].joints_m);
  expected.AddMissingFrame();
  EXPECT_DOUBLE_EQ(score.accuracy().Auc(true), expected.Auc(true));
  EXPECT_DOUBLE_EQ(score.accuracy().Auc(false), expected.Auc(false));
  EXPECT_DOUBLE_EQ(score.accuracy().MeanErrorMm(true), 30.0);

  const TruthScore none;  // no --truth: nothing is scored
  EXPECT_FALSE(none.HasTruth(10));
}

}  // namespace
}  // namespace handlift::client::tool
