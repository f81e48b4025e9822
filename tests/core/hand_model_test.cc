#include "handlift/core/hand_model.h"

#include <functional>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "handlift/core/hand_profile.h"

namespace handlift {
namespace {

HandPose RandomPose(const HandProfile& p, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  auto in = [&](double lo, double hi) { return lo + (hi - lo) * u(rng); };
  HandPose pose;
  pose.hand_rotation = Eigen::Quaterniond::UnitRandom().toRotationMatrix();
  pose.wrist = Eigen::Vector3d(in(-0.1, 0.1), in(-0.1, 0.1), in(0.3, 0.7));
  pose.thumb_tau = in(p.limits.tau_min, p.limits.tau_max);
  pose.thumb_spread = in(p.limits.thumb_spread_min, p.limits.thumb_spread_max);
  for (int f = 0; f < kNumFingers; ++f) {
    pose.gamma[f] = in(p.limits.gamma_min, p.limits.gamma_max);
    for (int k = 0; k < NumBones(f); ++k) {
      pose.theta[f][k] = in(p.limits.theta_min[f][k], p.limits.theta_max[f][k]);
    }
  }
  return pose;
}

TEST(JointsTest, FingerOfJointIsTheChainTheJointIsOn) {
  EXPECT_EQ(FingerOfJoint(kWrist), -1);
  EXPECT_EQ(FingerOfJoint(kThumbCmc), -1);
  for (int f = 0; f < kNumFingers; ++f) {
    EXPECT_EQ(FingerOfJoint(BaseJoint(f)), f);
    for (int k = 1; k <= NumBones(f); ++k) EXPECT_EQ(FingerOfJoint(ChainJoint(f, k)), f);
  }
}

TEST(HandProfileTest, DefaultAdultIsValid) {
  EXPECT_TRUE(HandProfile::DefaultAdult().Validate().ok());
  EXPECT_TRUE(HandProfile::DefaultAdult(Handedness::kLeft).Validate().ok());
}

TEST(HandProfileTest, ValidateNamesTheField) {
  HandProfile p = HandProfile::DefaultAdult();
  p.lambda = 0.2;  // below rho
  EXPECT_NE(p.Validate().message().find("lambda"), std::string::npos);
  p = HandProfile::DefaultAdult();
  p.bone_length[2][1] = -1;
  EXPECT_NE(p.Validate().message().find("bone_length[middle][1]"), std::string::npos);
  p = HandProfile::DefaultAdult();
  p.bone_length[0][2] = 0.01;
  EXPECT_NE(p.Validate().message().find("thumb"), std::string::npos);
  p = HandProfile::DefaultAdult();
  p.limits.gamma_min = 1;
  EXPECT_NE(p.Validate().message().find("gamma"), std::string::npos);
  p = HandProfile::DefaultAdult();
  p.kappa_index = std::nan("");
  EXPECT_NE(p.Validate().message().find("kappa_index"), std::string::npos);
}

// Lengths are metres: a profile in millimetres (x1000) and lengths no hand
// has are refused by name and value, not lifted at the wrong scale.
TEST(HandProfileTest, ValidateRefusesImplausibleLengthsNamingTheFieldAndValue) {
  struct Case {
    std::function<void(HandProfile*)> mutate;
    std::vector<std::string> expect;
  };
  const std::vector<Case> cases = {
      {[](HandProfile* p) { p->kappa_index = 86; }, {"profile.kappa_index", "86", "millimetres?"}},
      {[](HandProfile* p) { p->kappa_thumb = 46.4; },
       {"profile.kappa_thumb", "46.4", "millimetres?"}},
      {[](HandProfile* p) { p->kappa_little = 0.51; }, {"profile.kappa_little", "0.51"}},
      {[](HandProfile* p) { p->kappa_little = 0.0005; }, {"profile.kappa_little", "0.0005"}},
      {[](HandProfile* p) { p->bone_length[1][0] = 49; },
       {"profile.bone_length[index][0]", "49", "millimetres?"}},
      {[](HandProfile* p) { p->bone_length[0][1] = 1e-8; },
       {"profile.bone_length[thumb][1]", "1e-08", "at least 0.001 m"}},
      {[](HandProfile* p) {
         for (auto& f : p->bone_length) {
           for (int k = 0; k < 3; ++k) f[k] = f[k] != 0 ? 1e308 : 0;
         }
       },
       {"profile.bone_length[thumb][0]", "1e+308"}},
      {[](HandProfile* p) { p->middle_mcp_offset[0] = 4; },
       {"profile.middle_mcp_offset[0]", "4", "millimetres?"}},
      {[](HandProfile* p) { p->ring_mcp_offset[1] = -0.6; },
       {"profile.ring_mcp_offset[1]", "-0.6"}},
      {[](HandProfile* p) { p->ring_mcp_offset[1] = INFINITY; }, {"profile.ring_mcp_offset[1]"}},
  };
  for (const Case& c : cases) {
    HandProfile p = HandProfile::DefaultAdult();
    c.mutate(&p);
    const absl::Status s = p.Validate();
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << c.expect[0];
    for (const std::string& e : c.expect) {
      EXPECT_NE(s.message().find(e), std::string::npos) << s.message() << " lacks " << e;
    }
  }
  // The bounds themselves are plausible.
  HandProfile p = HandProfile::DefaultAdult();
  p.bone_length[kPinky][2] = kMinProfileLengthM;
  p.bone_length[kMiddle][0] = kMaxProfileLengthM;
  p.kappa_thumb = kMinProfileLengthM;
  p.kappa_little = kMaxProfileLengthM;
  p.ring_mcp_offset = Eigen::Vector2d(-kMaxProfileLengthM, kMaxProfileLengthM);
  EXPECT_TRUE(p.Validate().ok()) << p.Validate();
}

TEST(HandModelTest, ForwardKinematicsKeepsEveryLength) {
  const HandProfile p = HandProfile::DefaultAdult();
  std::mt19937 rng(3);
  for (int n = 0; n < 200; ++n) {
    const HandPose pose = RandomPose(p, rng);
    const Joints3 j = ForwardKinematics(p, pose);
    EXPECT_NEAR((j[kIndexMcp] - j[kWrist]).norm(), p.kappa_index, 1e-12);
    EXPECT_NEAR((j[kPinkyMcp] - j[kWrist]).norm(), p.kappa_little, 1e-12);
    EXPECT_NEAR((j[kThumbMcp] - j[kThumbCmc]).norm(), p.kappa_thumb, 1e-12);
    const double angle = std::acos((j[kIndexMcp] - j[kWrist]).normalized().dot(
        (j[kPinkyMcp] - j[kWrist]).normalized()));
    EXPECT_NEAR(angle, p.palm_angle, 1e-9);
    for (int f = 0; f < kNumFingers; ++f) {
      Eigen::Vector3d prev = j[BaseJoint(f)];
      for (int k = 1; k <= NumBones(f); ++k) {
        EXPECT_NEAR((j[ChainJoint(f, k)] - prev).norm(), p.bone_length[f][k - 1], 1e-12);
        prev = j[ChainJoint(f, k)];
      }
    }
  }
}

TEST(HandModelTest, FingersArePlanarAndBendTowardThePalm) {
  const HandProfile p = HandProfile::DefaultAdult();
  std::mt19937 rng(5);
  for (int n = 0; n < 100; ++n) {
    HandPose pose = RandomPose(p, rng);
    const Joints3 j = ForwardKinematics(p, pose);
    const Eigen::Vector3d palm_normal =
        (j[kIndexMcp] - j[kWrist]).cross(j[kPinkyMcp] - j[kWrist]).normalized();
    for (int f = kIndex; f < kNumFingers; ++f) {
      // v_P lies in every finger plane (constraint (v)): the plane normal
      // is perpendicular to the palm normal.
      const Eigen::Vector3d n = (j[ChainJoint(f, 1)] - j[BaseJoint(f)])
                                    .cross(j[ChainJoint(f, 3)] - j[BaseJoint(f)]);
      if (n.norm() < 1e-6) continue;  // straight finger: plane undefined
      EXPECT_NEAR(n.normalized().dot(palm_normal), 0, 1e-9);
      EXPECT_NEAR(n.normalized().dot(j[ChainJoint(f, 2)] - j[BaseJoint(f)]), 0, 1e-9);
    }
    // A bent proximal joint moves the PIP to the palm side.
    pose.theta[kIndex] = {1.0, 0, 0};
    const Joints3 b = ForwardKinematics(p, pose);
    EXPECT_GT((b[kIndexPip] - b[kIndexMcp]).dot(palm_normal), 0);
  }
}

TEST(HandModelTest, ThumbAnglesRoundTrip) {
  const HandProfile p = HandProfile::DefaultAdult();
  for (double tau = 0.05; tau < 1.5; tau += 0.2) {
    for (double spread = 0.1; spread < 1.6; spread += 0.2) {
      double t, s;
      ThumbAnglesFromDirection(p, ThumbDirectionInHand(p, tau, spread), &t, &s);
      EXPECT_NEAR(t, tau, 1e-9);
      EXPECT_NEAR(s, spread, 1e-9);
    }
  }
}

TEST(HandModelTest, TauIsTheDihedralOfEquation7) {
  // With the paper's apex (CMC at the wrist), tau is exactly the angle
  // between the normals of T_P and T_T.
  HandProfile p = HandProfile::DefaultAdult();
  p.thumb_cmc.setZero();
  HandPose pose;
  for (double tau : {0.0, 0.3, 0.9, 1.5}) {
    pose.thumb_tau = tau;
    const Joints3 j = ForwardKinematics(p, pose);
    const Eigen::Vector3d o = j[kWrist];
    const Eigen::Vector3d n_p = (j[kIndexMcp] - o).cross(j[kPinkyMcp] - o).normalized();
    const Eigen::Vector3d n_t = (j[kThumbMcp] - o).cross(j[kIndexMcp] - o).normalized();
    EXPECT_NEAR(std::acos(std::clamp(n_p.dot(n_t), -1.0, 1.0)), tau, 1e-9);
  }
}

TEST(HandModelTest, ZeroOffsetsGiveThePaperPalm) {
  HandProfile p = HandProfile::DefaultAdult();
  p.middle_mcp_offset.setZero();
  p.ring_mcp_offset.setZero();
  const Joints3 j = ForwardKinematics(p, HandPose{});
  EXPECT_LT((j[kMiddleMcp] - (p.lambda * j[kIndexMcp] + (1 - p.lambda) * j[kPinkyMcp])).norm(), 1e-12);
  EXPECT_LT((j[kRingMcp] - (p.rho * j[kIndexMcp] + (1 - p.rho) * j[kPinkyMcp])).norm(), 1e-12);
}

TEST(HandModelTest, ClampAndWithinLimits) {
  const HandProfile p = HandProfile::DefaultAdult();
  HandPose pose;
  EXPECT_TRUE(WithinLimits(p, pose));
  pose.theta[kRing][1] = 3.0;
  pose.gamma[kIndex] = -1.0;
  EXPECT_FALSE(WithinLimits(p, pose));
  EXPECT_TRUE(ClampToLimits(p, &pose));
  EXPECT_TRUE(WithinLimits(p, pose));
  EXPECT_DOUBLE_EQ(pose.theta[kRing][1], p.limits.theta_max[kRing][1]);
  EXPECT_DOUBLE_EQ(pose.gamma[kIndex], p.limits.gamma_min);
  EXPECT_FALSE(ClampToLimits(p, &pose));
}

TEST(HandModelTest, MirrorRotationIsAProperRotation) {
  const Eigen::Matrix3d r = Eigen::Quaterniond::UnitRandom().toRotationMatrix();
  const Eigen::Matrix3d m = MirrorRotation(r);
  EXPECT_NEAR(m.determinant(), 1.0, 1e-12);
  EXPECT_LT((m * m.transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  const Eigen::Vector3d p(0.1, -0.2, 0.3);
  EXPECT_LT((MirrorX(r * p) - m * MirrorX(p)).norm(), 1e-12);
}

}  // namespace
}  // namespace handlift
