// The Ceres reference lifter (tools/ceres): its templated forward kinematics
// equals the core's, it recovers exact synthetic poses, its output obeys the
// skeleton and the limits, left hands mirror right ones, bad input is named.
#include "handlift/ceres_lifter.h"

#include <cmath>
#include <memory>
#include <random>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "handlift/core/hand_model.h"
#include "handlift/core/hand_profile.h"
#include "handlift/core/lifter.h"
#include "handlift/core/synth.h"

namespace handlift {
namespace {

using ::testing::HasSubstr;

CameraIntrinsics Camera() {
  CameraIntrinsics c;
  c.fx = c.fy = 600;
  c.cx = 320;
  c.cy = 240;
  c.width = 640;
  c.height = 480;
  return c;
}

// A random compliant pose of a hand ~0.4 m in front of the camera, palm
// turned toward it and tilted by up to ~35 degrees.
HandPose RandomPose(const HandProfile& p, std::mt19937_64* rng) {
  std::uniform_real_distribution<double> u(0, 1);
  const ModelLimits& l = p.limits;
  HandPose pose;
  const Eigen::Vector3d axis = Eigen::Vector3d(u(*rng) - 0.5, u(*rng) - 0.5, 0).normalized();
  pose.hand_rotation = (Eigen::AngleAxisd(0.6 * (u(*rng) - 0.5), Eigen::Vector3d::UnitZ()) *
                        Eigen::AngleAxisd(0.6 * u(*rng), axis) *
                        Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()))
                           .toRotationMatrix();
  pose.wrist = Eigen::Vector3d(0.05 * (u(*rng) - 0.5), 0.06 + 0.04 * (u(*rng) - 0.5),
                               0.35 + 0.1 * u(*rng));
  pose.thumb_tau = l.tau_min + (0.2 + 0.5 * u(*rng)) * (l.tau_max - l.tau_min);
  pose.thumb_spread =
      l.thumb_spread_min + (0.2 + 0.5 * u(*rng)) * (l.thumb_spread_max - l.thumb_spread_min);
  for (int f = 0; f < kNumFingers; ++f) {
    pose.gamma[f] = l.gamma_min + (0.2 + 0.6 * u(*rng)) * (l.gamma_max - l.gamma_min);
    for (int k = 0; k < NumBones(f); ++k) {
      pose.theta[f][k] = l.theta_min[f][k] + (0.1 + 0.5 * u(*rng)) * (l.theta_max[f][k] - l.theta_min[f][k]);
    }
  }
  return pose;
}

Keypoints2D Project(const Joints3& joints, const CameraIntrinsics& c, JointMask mask) {
  Keypoints2D k;
  for (int j = 0; j < kNumJoints; ++j) {
    if ((mask >> j) & 1u) k.Set(j, c.Project(joints[j]));
  }
  return k;
}

double MaxError(const Joints3& a, const Joints3& b) {
  double e = 0;
  for (int j = 0; j < kNumJoints; ++j) e = std::max(e, (a[j] - b[j]).norm());
  return e;
}

TEST(CeresLifterTest, TemplatedForwardKinematicsEqualsCore) {
  std::mt19937_64 rng(7);
  HandProfile p = HandProfile::DefaultAdult();
  p.rest_direction = {0.05, -0.04, 0.01, 0.03, 0.08};
  for (int i = 0; i < 200; ++i) {
    HandPose pose = RandomPose(p, &rng);
    // Angles outside the limits too: the equations, not the clamp.
    pose.theta[2][1] = 2.0 * (i % 3) - 1.0;
    const Joints3 a = ForwardKinematics(p, pose);
    const Joints3 b = CeresModelForwardKinematics(p, pose);
    ASSERT_LT(MaxError(a, b), 1e-12) << "pose " << i;
  }
}

// Synthetic users' poses, kept away from the ambiguous cases of §2.4 (there
// other poses re-project exactly as well, and no lifter can tell them apart).
TEST(CeresLifterTest, ExactAllJointsRoundTrip) {
  int within = 0, total = 0;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    SynthOptions so;
    so.seed = seed;
    so.frames = 60;
    so.camera = seed % 2 ? SynthCamera::kEgocentric : SynthCamera::kFrontal;
    auto seq = MakeSequence(so);
    ASSERT_TRUE(seq.ok()) << seq.status();
    auto lifter = CeresLifter::Create(std::make_shared<const HandProfile>(seq->profile));
    ASSERT_TRUE(lifter.ok()) << lifter.status();
    for (size_t i = 0; i < seq->joints.size(); i += 12) {
      auto r = lifter->Lift(Project(seq->joints[i], seq->camera, kAllJointsMask), seq->camera);
      ASSERT_TRUE(r.ok()) << r.status();
      ++total;
      within += MaxError(r->joints, seq->joints[i]) < 1e-3 && r->residual_px < 0.05;
    }
  }
  // A local method from generic starts: allow the odd miss, not more.
  EXPECT_GE(within, total - 1) << within << " of " << total << " within 1 mm";
}

TEST(CeresLifterTest, OutputIsCompliantAndReprojectsWithElevenJoints) {
  auto profile = std::make_shared<const HandProfile>(HandProfile::DefaultAdult());
  auto lifter = CeresLifter::Create(profile);
  ASSERT_TRUE(lifter.ok());
  const CameraIntrinsics cam = Camera();
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0, 2.0);
  for (int i = 0; i < 10; ++i) {
    const Joints3 truth = ForwardKinematics(*profile, RandomPose(*profile, &rng));
    Keypoints2D k = Project(truth, cam, RequiredJointsMask());
    for (int j : kRequiredJoints) k.px[j] += Eigen::Vector2d(noise(rng), noise(rng));
    auto r = lifter->Lift(k, cam);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_TRUE(WithinLimits(*profile, r->pose, 1e-9));
    // The joints are the model's for the reported pose: every bone has the
    // profile's length.
    EXPECT_LT(MaxError(r->joints, ForwardKinematics(*profile, r->pose)), 1e-12);
    for (int f = 0; f < kNumFingers; ++f) {
      for (int b = 0; b < NumBones(f); ++b) {
        const double len = (r->joints[ChainJoint(f, b + 1)] -
                            r->joints[b == 0 ? BaseJoint(f) : ChainJoint(f, b)])
                               .norm();
        EXPECT_NEAR(len, profile->bone_length[f][b], 1e-9);
      }
    }
    EXPECT_LT(r->residual_px, 4.0);  // noise of 2 px per coordinate
  }
}

TEST(CeresLifterTest, LeftHandIsTheMirrorOfTheRight) {
  auto right = std::make_shared<const HandProfile>(HandProfile::DefaultAdult(Handedness::kRight));
  auto left = std::make_shared<const HandProfile>(HandProfile::DefaultAdult(Handedness::kLeft));
  auto lr = CeresLifter::Create(right);
  auto ll = CeresLifter::Create(left);
  ASSERT_TRUE(lr.ok() && ll.ok());
  const CameraIntrinsics cam = Camera();
  std::mt19937_64 rng(5);
  const Joints3 truth = ForwardKinematics(*right, RandomPose(*right, &rng));
  const Keypoints2D k = Project(truth, cam, kAllJointsMask);
  Keypoints2D mirrored = k;
  for (int j = 0; j < kNumJoints; ++j) mirrored.px[j].x() = 2 * cam.cx - k.px[j].x();
  auto a = lr->Lift(k, cam);
  auto b = ll->Lift(mirrored, cam);
  ASSERT_TRUE(a.ok() && b.ok());
  for (int j = 0; j < kNumJoints; ++j) {
    EXPECT_LT((MirrorX(a->joints[j]) - b->joints[j]).norm(), 1e-9) << "joint " << j;
  }
  EXPECT_LT((MirrorRotation(a->hand_rotation) - b->hand_rotation).norm(), 1e-9);
}

TEST(CeresLifterTest, NumericDerivativesAgreeWithAutomatic) {
  auto profile = std::make_shared<const HandProfile>(HandProfile::DefaultAdult());
  CeresLifterOptions numeric;
  numeric.numeric_derivatives = true;
  auto a = CeresLifter::Create(profile);
  auto n = CeresLifter::Create(profile, numeric);
  ASSERT_TRUE(a.ok() && n.ok());
  const CameraIntrinsics cam = Camera();
  std::mt19937_64 rng(9);
  for (int i = 0; i < 3; ++i) {
    const Joints3 truth = ForwardKinematics(*profile, RandomPose(*profile, &rng));
    const Keypoints2D k = Project(truth, cam, kAllJointsMask);
    auto ra = a->Lift(k, cam);
    auto rn = n->Lift(k, cam);
    ASSERT_TRUE(ra.ok() && rn.ok());
    EXPECT_LT(MaxError(ra->joints, rn->joints), 5e-4);
  }
}

TEST(CeresLifterTest, WarmStartFromTheTruthStaysThere) {
  auto profile = std::make_shared<const HandProfile>(HandProfile::DefaultAdult());
  auto lifter = CeresLifter::Create(profile);
  ASSERT_TRUE(lifter.ok());
  const CameraIntrinsics cam = Camera();
  std::mt19937_64 rng(13);
  const HandPose pose = RandomPose(*profile, &rng);
  const Joints3 truth = ForwardKinematics(*profile, pose);
  auto r = lifter->Lift(Project(truth, cam, kAllJointsMask), cam, &pose);
  ASSERT_TRUE(r.ok());
  EXPECT_LT(MaxError(r->joints, truth), 1e-4);
}

TEST(CeresLifterTest, BadInputIsNamed) {
  auto profile = std::make_shared<const HandProfile>(HandProfile::DefaultAdult());
  auto lifter = CeresLifter::Create(profile);
  ASSERT_TRUE(lifter.ok());
  const CameraIntrinsics cam = Camera();
  std::mt19937_64 rng(1);
  const Keypoints2D good =
      Project(ForwardKinematics(*profile, RandomPose(*profile, &rng)), cam, kAllJointsMask);

  Keypoints2D missing = good;
  missing.present &= ~(1u << kRingTip);
  auto r = lifter->Lift(missing, cam);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("ring_tip"));

  Keypoints2D nan = good;
  nan.px[kIndexPip].x() = std::nan("");
  r = lifter->Lift(nan, cam);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("index_pip"));

  Keypoints2D conf = good;
  conf.confidence[kWrist] = 1.5f;
  r = lifter->Lift(conf, cam);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("confidence"));

  CameraIntrinsics bad = cam;
  bad.fx = 0;
  EXPECT_EQ(lifter->Lift(good, bad).status().code(), absl::StatusCode::kInvalidArgument);

  CeresLifterOptions o;
  o.full_starts = 3;
  EXPECT_THAT(CeresLifter::Create(profile, o).status().message(), HasSubstr("full_starts"));
  HandProfile broken = HandProfile::DefaultAdult();
  broken.kappa_index = -1;
  EXPECT_FALSE(CeresLifter::Create(std::make_shared<const HandProfile>(broken)).ok());
}

}  // namespace
}  // namespace handlift
