// proto <-> core conversions: round trips and the field names in errors.
#include "server/convert.h"

#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "handlift/core/lifter.h"
#include "handlift/core/synth.h"

namespace handlift::server {
namespace {

using ::testing::HasSubstr;

v1::FrameIn FullFrame() {
  v1::FrameIn f;
  for (int j = 0; j < kNumJoints; ++j) {
    v1::Keypoint* k = f.add_keypoints();
    k->set_joint(static_cast<uint32_t>(j));
    k->set_u_px(100 + j);
    k->set_v_px(200 + 2 * j);
  }
  return f;
}

TEST(ConvertTest, ProfileRoundTripIsExact) {
  HandProfile p = HandProfile::DefaultAdult(Handedness::kLeft);
  p.kappa_index *= 1.07;
  p.bone_length[2][1] += 0.003;
  p.limits.gamma_max = 0.3;
  v1::Profile proto;
  ProfileToProto(p, &proto);
  EXPECT_EQ(proto.bone_length_m_size(), 15);
  EXPECT_EQ(proto.handedness(), v1::HANDEDNESS_LEFT);
  auto back = ProfileFromProto(proto, Handedness::kRight, "profile");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(*back, p);
}

TEST(ConvertTest, McpArchOffsets) {
  HandProfile p = HandProfile::DefaultAdult();
  p.middle_mcp_offset = Eigen::Vector2d(0.004, -0.001);
  p.ring_mcp_offset = Eigen::Vector2d(0.002, 0.0005);
  v1::Profile proto;
  ProfileToProto(p, &proto);
  ASSERT_EQ(proto.middle_mcp_offset_m_size(), 2);
  EXPECT_DOUBLE_EQ(proto.middle_mcp_offset_m(1), -0.001);
  auto back = ProfileFromProto(proto, Handedness::kRight, "profile");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->ring_mcp_offset, p.ring_mcp_offset);
  // Absent = the paper's straight MCP line; a wrong count is an error.
  proto.clear_middle_mcp_offset_m();
  back = ProfileFromProto(proto, Handedness::kRight, "profile");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->middle_mcp_offset, Eigen::Vector2d::Zero());
  proto.add_ring_mcp_offset_m(0.1);
  EXPECT_THAT(ProfileFromProto(proto, Handedness::kRight, "profile").status().message(),
              HasSubstr("profile.ring_mcp_offset_m: expected 2 values, got 3"));
}

TEST(ConvertTest, ProfileWithoutLimitsUsesDefaultsAndUnspecifiedHandTakesDefault) {
  v1::Profile proto;
  ProfileToProto(HandProfile::DefaultAdult(), &proto);
  proto.clear_limits();
  proto.set_handedness(v1::HANDEDNESS_UNSPECIFIED);
  auto back = ProfileFromProto(proto, Handedness::kLeft, "p");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->limits, ModelLimits());
  EXPECT_EQ(back->handedness, Handedness::kLeft);
}

TEST(ConvertTest, ProfileErrorsNameTheField) {
  v1::Profile good;
  ProfileToProto(HandProfile::DefaultAdult(), &good);
  {
    v1::Profile p = good;
    p.add_rest_direction_rad(0);
    auto r = ProfileFromProto(p, Handedness::kRight, "profile");
    EXPECT_THAT(r.status().message(),
                HasSubstr("profile.rest_direction_rad: expected 5 values, got 6"));
  }
  {
    v1::Profile p = good;
    p.mutable_limits()->set_theta_max_rad(3, NAN);
    auto r = ProfileFromProto(p, Handedness::kRight, "profile");
    EXPECT_THAT(r.status().message(),
                HasSubstr("profile.limits.theta_max_rad: value 3 is not finite"));
  }
  {
    v1::Profile p = good;
    p.clear_thumb_cmc_m();
    EXPECT_THAT(ProfileFromProto(p, Handedness::kRight, "x").status().message(),
                HasSubstr("x.thumb_cmc_m: required"));
  }
  {
    v1::Profile p = good;
    p.set_schema_version(2);
    EXPECT_THAT(ProfileFromProto(p, Handedness::kRight, "profile").status().message(),
                HasSubstr("profile.schema_version"));
  }
  {
    v1::Profile p = good;
    p.set_lambda(0.1);  // < rho: core's Validate() catches it
    auto r = ProfileFromProto(p, Handedness::kRight, "profile");
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(r.status().message(), HasSubstr("profile: "));
  }
}

// Metres on the wire: a profile sent in millimetres (every length x1000),
// or with lengths no hand has, is refused naming the wire field and value.
TEST(ConvertTest, ImplausibleProfileLengthsAreRefusedNamingTheWireField) {
  v1::Profile good;
  ProfileToProto(HandProfile::DefaultAdult(), &good);
  {
    v1::Profile mm = good;
    mm.set_kappa_thumb_m(1000 * mm.kappa_thumb_m());
    mm.set_kappa_index_m(1000 * mm.kappa_index_m());
    mm.set_kappa_little_m(1000 * mm.kappa_little_m());
    for (int i = 0; i < mm.bone_length_m_size(); ++i) {
      mm.set_bone_length_m(i, 1000 * mm.bone_length_m(i));
    }
    auto r = ProfileFromProto(mm, Handedness::kRight, "profile");
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(r.status().message(), HasSubstr("profile.kappa_thumb_m: must be at most 0.5 m"));
    EXPECT_THAT(r.status().message(), HasSubstr("millimetres?"));
  }
  struct Case {
    std::function<void(v1::Profile*)> mutate;
    std::string expect;
  };
  const std::vector<Case> cases = {
      {[](v1::Profile* p) { p->set_kappa_index_m(86); },
       "profile.kappa_index_m: must be at most 0.5 m, got 86 (millimetres?"},
      {[](v1::Profile* p) { p->set_kappa_little_m(0); },
       "profile.kappa_little_m: must be finite and > 0, got 0"},
      {[](v1::Profile* p) { p->set_bone_length_m(1, 1e-8); },
       "profile.bone_length_m[1] (thumb bone 1): must be at least 0.001 m (1 mm), got 1e-08"},
      {[](v1::Profile* p) { p->set_bone_length_m(4, 1e308); },
       "profile.bone_length_m[4] (index bone 1): must be at most 0.5 m, got 1e+308"},
      {[](v1::Profile* p) { p->set_middle_mcp_offset_m(0, 4); },
       "profile.middle_mcp_offset_m[0]: must be within +-0.5 m, got 4 (millimetres?"},
  };
  for (const Case& c : cases) {
    v1::Profile p = good;
    c.mutate(&p);
    auto r = ProfileFromProto(p, Handedness::kRight, "profile");
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << c.expect;
    EXPECT_THAT(r.status().message(), HasSubstr(c.expect));
  }
}

TEST(ConvertTest, CameraValidation) {
  v1::CameraIntrinsics c;
  c.set_fx(600);
  c.set_fy(600);
  c.set_cx(320);
  c.set_cy(240);
  c.set_width(640);
  c.set_height(480);
  auto ok = CameraFromProto(c, "camera");
  ASSERT_TRUE(ok.ok());
  EXPECT_EQ(ok->width, 640);
  v1::CameraIntrinsics back;
  CameraToProto(*ok, &back);
  EXPECT_EQ(back.SerializeAsString(), c.SerializeAsString());
  c.set_fy(0);
  EXPECT_THAT(CameraFromProto(c, "camera").status().message(),
              HasSubstr("camera.fy: must be finite and > 0"));
  c.set_fy(600);
  c.set_width(1u << 20);
  EXPECT_THAT(CameraFromProto(c, "camera").status().message(), HasSubstr("camera.width"));
}

TEST(ConvertTest, KeypointsAcceptsSubsetsAndConfidence) {
  v1::FrameIn f = FullFrame();
  f.mutable_keypoints(kIndexPip)->set_confidence(0.0f);  // "not seen"
  f.mutable_keypoints(kIndexDip)->set_confidence(0.25f);
  f.mutable_keypoints()->DeleteSubrange(kRingPip, 1);
  auto kp = KeypointsFromProto(f);
  ASSERT_TRUE(kp.ok()) << kp.status();
  EXPECT_FALSE(kp->Has(kIndexPip));
  EXPECT_FALSE(kp->Has(kRingPip));
  EXPECT_TRUE(kp->Has(kIndexDip));
  EXPECT_FLOAT_EQ(kp->confidence[kIndexDip], 0.25f);
  EXPECT_EQ(kp->px[kPinkyTip], Eigen::Vector2d(120, 240));
  EXPECT_FLOAT_EQ(kp->confidence[kWrist], 1.0f);
}

TEST(ConvertTest, KeypointErrorsNameTheField) {
  {
    v1::FrameIn f = FullFrame();
    f.mutable_keypoints(4)->set_joint(21);
    EXPECT_THAT(KeypointsFromProto(f).status().message(),
                HasSubstr("keypoints[4].joint: 21 is not"));
  }
  {
    v1::FrameIn f = FullFrame();
    f.mutable_keypoints(9)->set_joint(8);
    EXPECT_THAT(KeypointsFromProto(f).status().message(),
                HasSubstr("keypoints[9].joint: joint 8 (index_tip) listed twice"));
  }
  {
    v1::FrameIn f = FullFrame();
    f.mutable_keypoints(0)->set_confidence(-0.1f);
    EXPECT_THAT(KeypointsFromProto(f).status().message(), HasSubstr("keypoints[0].confidence"));
  }
  {
    v1::FrameIn f = FullFrame();
    f.mutable_keypoints(kMiddleMcp)->set_confidence(0.0f);
    EXPECT_THAT(KeypointsFromProto(f).status().message(),
                HasSubstr("missing required joint 9 (middle_mcp)"));
  }
}

// The echo baseline pays what the service pays for the message: its Pose is
// as long on the wire as a lifted frame's (proto3 leaves default values
// out, so stand-ins at their defaults would make it shorter).
TEST(ConvertTest, EchoPoseIsAsLongAsALiftedOne) {
  SynthOptions o;
  o.seed = 3;
  o.frames = 30;
  auto seq = MakeSequence(o);
  ASSERT_TRUE(seq.ok()) << seq.status();
  auto lifter = Lifter::Create(std::make_shared<const HandProfile>(seq->profile));
  ASSERT_TRUE(lifter.ok()) << lifter.status();
  SequenceLifter sequence(*lifter);
  for (const Joints3& joints : seq->joints) {
    Keypoints2D k;
    for (int j = 0; j < kNumJoints; ++j) {
      // Off the exact projection by a pixel, as a detector's would be.
      k.Set(j, seq->camera.Project(joints[j]) + Eigen::Vector2d(1.0, -1.0));
    }
    auto r = sequence.Lift(k, seq->camera);
    ASSERT_TRUE(r.ok()) << r.status();
    v1::Pose lifted, echo;
    LiftResultToProto(*r, &lifted);
    EchoPoseToProto(k, seq->camera, &echo);
    // Varint fields (flags, iterations) may differ by a byte or two.
    EXPECT_NEAR(static_cast<double>(echo.ByteSizeLong()),
                static_cast<double>(lifted.ByteSizeLong()), 4.0);
  }
}

TEST(ConvertTest, LiftResultAndStatusMapping) {
  LiftResult r;
  for (int j = 0; j < kNumJoints; ++j) r.joints[j] = Eigen::Vector3d(0.01 * j, -0.02, 0.4);
  r.hand_rotation = Eigen::AngleAxisd(0.7, Eigen::Vector3d(0, 0, 1)).toRotationMatrix();
  r.relative_rotation = Eigen::Matrix3d::Identity();
  r.wrist = r.joints[0];
  r.pose.theta[kThumb] = {0.1, 0.2, 99.0};  // the thumb's third is unused
  r.pose.theta[kIndex] = {0.3, 0.4, 0.5};
  r.flags = kPalmFlipAmbiguous | FingerPlaneFlag(kRing);
  r.iterations = 4;
  r.residual_px = 0.25;
  v1::Pose pose;
  LiftResultToProto(r, &pose);
  ASSERT_EQ(pose.joints_size(), kNumJoints);
  EXPECT_DOUBLE_EQ(pose.joints(20).x(), 0.2);
  EXPECT_NEAR(pose.hand_rotation().w(), std::cos(0.35), 1e-12);
  EXPECT_NEAR(pose.hand_rotation().z(), std::sin(0.35), 1e-12);
  ASSERT_EQ(pose.theta_rad_size(), 15);
  EXPECT_DOUBLE_EQ(pose.theta_rad(2), 0.0);
  EXPECT_DOUBLE_EQ(pose.theta_rad(5), 0.5);
  EXPECT_EQ(pose.flags(), static_cast<uint32_t>(v1::POSE_FLAG_PALM_FLIP_AMBIGUOUS |
                                                v1::POSE_FLAG_FINGER_PLANE_CONTAINS_RAY_RING));
  EXPECT_EQ(static_cast<uint32_t>(kResolvedFromPrevious),
            static_cast<uint32_t>(v1::POSE_FLAG_RESOLVED_FROM_PREVIOUS));
  EXPECT_EQ(static_cast<uint32_t>(kHitLimits), static_cast<uint32_t>(v1::POSE_FLAG_HIT_LIMITS));

  grpc::Status g = ToGrpcStatus(absl::ResourceExhaustedError("full"));
  EXPECT_EQ(g.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_EQ(g.error_message(), "full");
  v1::FrameStatus fs;
  ToFrameStatus(absl::InvalidArgumentError("bad"), &fs);
  EXPECT_EQ(fs.code(), 3);
  EXPECT_EQ(fs.message(), "bad");
}

}  // namespace
}  // namespace handlift::server
