#include "handlift/core/synth.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include <Eigen/Geometry>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace handlift {
namespace {

constexpr double kDeg = std::numbers::pi / 180;

SynthSequence Make(const SynthOptions& o) {
  absl::StatusOr<SynthSequence> s = MakeSequence(o);
  EXPECT_TRUE(s.ok()) << s.status();
  return s.ok() ? *std::move(s) : SynthSequence{};
}

// The option sets most tests sweep: both cameras, both hands, a few seeds.
std::vector<SynthOptions> Sweep(int seeds = 3, int frames = 240) {
  std::vector<SynthOptions> out;
  for (SynthCamera cam : {SynthCamera::kEgocentric, SynthCamera::kFrontal}) {
    for (Handedness h : {Handedness::kRight, Handedness::kLeft}) {
      for (int s = 0; s < seeds; ++s) {
        SynthOptions o;
        o.seed = 100 + 7 * s;
        o.frames = frames;
        o.camera = cam;
        o.handedness = h;
        out.push_back(o);
      }
    }
  }
  return out;
}

TEST(SynthTest, DeterministicPerSeed) {
  SynthOptions o;
  o.seed = 42;
  o.frames = 200;
  const SynthSequence a = Make(o);
  const SynthSequence b = Make(o);
  ASSERT_EQ(a.joints.size(), 200u);
  ASSERT_EQ(b.joints.size(), 200u);
  EXPECT_EQ(a.profile, b.profile);
  for (size_t i = 0; i < a.joints.size(); ++i) {
    for (int j = 0; j < kNumJoints; ++j) ASSERT_EQ(a.joints[i][j], b.joints[i][j]);
    ASSERT_EQ(a.poses[i].hand_rotation, b.poses[i].hand_rotation);
    ASSERT_EQ(a.poses[i].theta, b.poses[i].theta);
  }
  o.seed = 43;
  const SynthSequence c = Make(o);
  EXPECT_NE(a.profile, c.profile);
  double diff = 0;
  for (size_t i = 0; i < a.joints.size(); ++i) {
    diff = std::max(diff, (a.joints[i][kIndexTip] - c.joints[i][kIndexTip]).norm());
  }
  EXPECT_GT(diff, 0.01);
}

TEST(SynthTest, TimestampsFollowFps) {
  SynthOptions o;
  o.frames = 50;
  o.fps = 60;
  const SynthSequence s = Make(o);
  ASSERT_EQ(s.timestamps_s.size(), 50u);
  ASSERT_EQ(s.poses.size(), 50u);
  for (int i = 0; i < 50; ++i) EXPECT_DOUBLE_EQ(s.timestamps_s[i], i / 60.0);
}

TEST(SynthTest, PosesWithinLimitsAndJointsAreForwardKinematics) {
  for (const SynthOptions& o : Sweep()) {
    const SynthSequence s = Make(o);
    ASSERT_EQ(s.poses.size(), static_cast<size_t>(o.frames));
    for (size_t i = 0; i < s.poses.size(); ++i) {
      ASSERT_TRUE(WithinLimits(s.profile, s.poses[i])) << "frame " << i;
      HandPose clamped = s.poses[i];
      ASSERT_FALSE(ClampToLimits(s.profile, &clamped)) << "frame " << i;
      Joints3 fk = ForwardKinematics(s.profile, s.poses[i]);
      if (o.handedness == Handedness::kLeft) MirrorJoints(&fk);
      for (int j = 0; j < kNumJoints; ++j) {
        ASSERT_LT((fk[j] - s.joints[i][j]).norm(), 1e-12) << "frame " << i << " joint " << j;
      }
      // And, without ForwardKinematics, the skeleton is the profile's.
      const Joints3& q = s.joints[i];
      ASSERT_NEAR((q[kIndexMcp] - q[kWrist]).norm(), s.profile.kappa_index, 1e-12) << i;
      ASSERT_NEAR((q[kPinkyMcp] - q[kWrist]).norm(), s.profile.kappa_little, 1e-12) << i;
      ASSERT_NEAR((q[kThumbMcp] - q[kThumbCmc]).norm(), s.profile.kappa_thumb, 1e-12) << i;
      for (int f = 0; f < kNumFingers; ++f) {
        for (int k = 1; k <= NumBones(f); ++k) {
          const Eigen::Vector3d& from = k == 1 ? q[BaseJoint(f)] : q[ChainJoint(f, k - 1)];
          ASSERT_NEAR((q[ChainJoint(f, k)] - from).norm(), s.profile.bone_length[f][k - 1], 1e-12)
              << "frame " << i << " finger " << f << " bone " << k;
        }
      }
    }
  }
}

// The motion must actually use the articulation range (gestures from open
// to fist), not sit in one pose.
TEST(SynthTest, ArticulationVaries) {
  SynthOptions o;
  o.frames = 600;  // 20 s
  for (uint64_t seed : {1, 2, 3}) {
    o.seed = seed;
    const SynthSequence s = Make(o);
    double lo = 1e9, hi = -1e9, tau_lo = 1e9, tau_hi = -1e9;
    for (const HandPose& p : s.poses) {
      const double flex = p.theta[kIndex][0] + p.theta[kIndex][1] + p.theta[kIndex][2];
      lo = std::min(lo, flex);
      hi = std::max(hi, flex);
      tau_lo = std::min(tau_lo, p.thumb_tau);
      tau_hi = std::max(tau_hi, p.thumb_tau);
    }
    EXPECT_GT(hi - lo, 1.5) << "seed " << seed;
    EXPECT_GT(tau_hi - tau_lo, 0.5) << "seed " << seed;
    EXPECT_LE(s.stats.held_segments * 5, s.stats.segments) << "seed " << seed;
  }
}

TEST(SynthTest, BoneLengthsAreTheProfilesInEveryFrame) {
  constexpr int kPalm[] = {kWrist, kThumbCmc, kIndexMcp, kMiddleMcp, kRingMcp, kPinkyMcp};
  for (const SynthOptions& o : Sweep(2)) {
    const SynthSequence s = Make(o);
    const HandProfile& p = s.profile;
    for (size_t i = 0; i < s.joints.size(); ++i) {
      const Joints3& j = s.joints[i];
      auto dist = [&j](int a, int b) { return (j[a] - j[b]).norm(); };
      ASSERT_NEAR(dist(kWrist, kIndexMcp), p.kappa_index, 1e-12);
      ASSERT_NEAR(dist(kWrist, kPinkyMcp), p.kappa_little, 1e-12);
      ASSERT_NEAR(
          std::acos(
              (j[kIndexMcp] - j[kWrist]).normalized().dot((j[kPinkyMcp] - j[kWrist]).normalized())),
          p.palm_angle, 1e-9);
      for (int f = 0; f < kNumFingers; ++f) {
        for (int k = 1; k <= NumBones(f); ++k) {
          ASSERT_NEAR(dist(ChainJoint(f, k - 1), ChainJoint(f, k)), p.bone_length[f][k - 1], 1e-12)
              << "frame " << i << " finger " << f << " bone " << k;
        }
      }
      // The thumb metacarpal CMC -> MCP is T_T's fixed side; the CMC is
      // rigid with the palm.
      ASSERT_NEAR(dist(kThumbCmc, kThumbMcp), p.kappa_thumb, 1e-12);
      ASSERT_NEAR(dist(kWrist, kThumbCmc), p.thumb_cmc.norm(), 1e-12);
      // The palm (wrist, CMC, the four MCPs) is one rigid body.
      for (int a : kPalm) {
        for (int b : kPalm) {
          ASSERT_NEAR(dist(a, b), (s.joints[0][a] - s.joints[0][b]).norm(), 1e-12)
              << "frame " << i << " joints " << a << ", " << b;
        }
      }
    }
  }
}

TEST(SynthTest, MotionIsSmoothAndMoves) {
  for (const SynthOptions& o : Sweep(2, 300)) {
    const SynthSequence s = Make(o);
    double max_speed = 0, path = 0;
    for (size_t i = 1; i < s.joints.size(); ++i) {
      for (int j = 0; j < kNumJoints; ++j) {
        const double step = (s.joints[i][j] - s.joints[i - 1][j]).norm();
        max_speed = std::max(max_speed, step * o.fps);
        if (j == kIndexTip) path += step;
      }
    }
    // 2 m/s is a brisk gesture; no frame-to-frame jump of more than
    // 2 m/s / 30 fps = 6.7 cm.
    EXPECT_LT(max_speed, 2.0);
    EXPECT_LE(max_speed, o.max_joint_speed + 1e-9);
    // ...and it moves: the index tip travels at least 5 cm/s on average.
    EXPECT_GT(path / (s.joints.size() / o.fps), 0.05);
  }
}

// Sampled at 240 fps, a trajectory with continuous velocity shows bounded
// acceleration, while a position jump of d metres shows as d * 240^2 m/s^2
// (0.7 mm -> 40 m/s^2) and a velocity jump of v as v * 240 (0.17 m/s ->
// 40 m/s^2). Eased keyframes peak near 20 m/s^2 here.
TEST(SynthTest, MotionHasContinuousVelocity) {
  for (const SynthCamera cam : {SynthCamera::kEgocentric, SynthCamera::kFrontal}) {
    for (uint64_t seed : {107, 114}) {
      SynthOptions o;
      o.seed = seed;
      o.camera = cam;
      o.fps = 240;
      o.frames = 2400;
      const SynthSequence s = Make(o);
      double max_accel = 0;
      for (size_t i = 2; i < s.joints.size(); ++i) {
        for (int j = 0; j < kNumJoints; ++j) {
          const Eigen::Vector3d a = s.joints[i][j] - 2 * s.joints[i - 1][j] + s.joints[i - 2][j];
          max_accel = std::max(max_accel, a.norm() * o.fps * o.fps);
        }
      }
      EXPECT_LT(max_accel, 40.0) << "seed " << seed;
    }
  }
}

// A tighter speed limit than the motion's natural peaks (about 1.4 m/s) and
// another frame rate: the generator must honour it, not merely stay below it.
TEST(SynthTest, SpeedLimitHoldsAtOtherRates) {
  for (SynthOptions o : Sweep(2, 270)) {
    o.fps = 90;
    o.max_joint_speed = 0.5;
    const SynthSequence s = Make(o);
    for (size_t i = 1; i < s.joints.size(); ++i) {
      for (int j = 0; j < kNumJoints; ++j) {
        ASSERT_LE((s.joints[i][j] - s.joints[i - 1][j]).norm() * o.fps, 0.5 + 1e-9);
      }
    }
  }
}

TEST(SynthTest, AllJointsInFrontAndInsideTheImage) {
  for (const SynthOptions& o : Sweep()) {
    const SynthSequence s = Make(o);
    EXPECT_EQ(s.camera.width, 640);
    EXPECT_EQ(s.camera.height, 480);
    EXPECT_DOUBLE_EQ(s.camera.fx, 600);
    EXPECT_DOUBLE_EQ(s.camera.fy, 600);
    EXPECT_DOUBLE_EQ(s.camera.cx, 320);
    EXPECT_DOUBLE_EQ(s.camera.cy, 240);
    EXPECT_TRUE(s.camera.Validate().ok());
    for (size_t i = 0; i < s.joints.size(); ++i) {
      for (int j = 0; j < kNumJoints; ++j) {
        const Eigen::Vector3d& p = s.joints[i][j];
        ASSERT_GT(p.z(), 0.1) << "frame " << i << " joint " << j;
        const Eigen::Vector2d px = s.camera.Project(p);
        ASSERT_GE(px.x(), 0);
        ASSERT_LE(px.x(), 640);
        ASSERT_GE(px.y(), 0);
        ASSERT_LE(px.y(), 480);
      }
    }
  }
}

// Margins and depth limits tight enough to bind: every frame still obeys.
TEST(SynthTest, ImageMarginAndDepthLimitAreHonoured) {
  for (SynthOptions o : Sweep(2)) {
    o.image_margin_px = 60;
    o.min_depth_m = o.camera == SynthCamera::kEgocentric ? 0.4 : 0.6;
    const SynthSequence s = Make(o);
    for (size_t i = 0; i < s.joints.size(); ++i) {
      for (int j = 0; j < kNumJoints; ++j) {
        const Eigen::Vector3d& p = s.joints[i][j];
        ASSERT_GE(p.z(), o.min_depth_m) << "frame " << i << " joint " << j;
        const Eigen::Vector2d px = s.camera.Project(p);
        ASSERT_GE(px.x(), 60);
        ASSERT_LE(px.x(), 640 - 60);
        ASSERT_GE(px.y(), 60);
        ASSERT_LE(px.y(), 480 - 60);
      }
    }
  }
}

TEST(SynthTest, EgocentricViewIsFromBehindWithFingersUpAndAway) {
  for (const SynthOptions& o : Sweep()) {
    if (o.camera != SynthCamera::kEgocentric) continue;
    const SynthSequence s = Make(o);
    for (const HandPose& p : s.poses) {
      ASSERT_GE(p.wrist.z(), 0.25 - 1e-12);
      ASSERT_LE(p.wrist.z(), 0.55 + 1e-12);
      const Eigen::Vector3d distal = p.hand_rotation.col(1);
      const Eigen::Vector3d palm_normal = p.hand_rotation.col(2);
      EXPECT_LT(distal.y(), 0);  // up in the image
      EXPECT_GT(distal.z(), 0);  // away from the head
      // The palm faces away from the camera: we see the back of the hand.
      EXPECT_GT(palm_normal.dot(p.wrist.normalized()), 0);
    }
  }
}

TEST(SynthTest, FrontalViewShowsPalmOrBack) {
  int palm_sequences = 0, back_sequences = 0;
  for (uint64_t seed = 1; seed <= 12; ++seed) {
    SynthOptions o;
    o.seed = seed;
    o.frames = 60;
    o.camera = SynthCamera::kFrontal;
    const SynthSequence s = Make(o);
    const double sign = s.poses[0].hand_rotation.col(2).z() < 0 ? -1 : 1;
    (sign < 0 ? palm_sequences : back_sequences)++;
    for (const HandPose& p : s.poses) {
      ASSERT_GE(p.wrist.z(), 0.4 - 1e-12);
      ASSERT_LE(p.wrist.z(), 0.8 + 1e-12);
      // Palm (or back) toward the camera, never edge-on, never flipping.
      EXPECT_GT(sign * p.hand_rotation.col(2).z(), 0.4);
      EXPECT_LT(p.hand_rotation.col(1).y(), 0);  // fingers up in the image
    }
  }
  EXPECT_GT(palm_sequences, 0);
  EXPECT_GT(back_sequences, 0);
}

TEST(SynthTest, ProfilesVaryWithinTheVariationAndValidate) {
  const HandProfile d = HandProfile::DefaultAdult();
  const double v = 0.15, smin = 0.9, smax = 1.1;
  double lo = 1e9, hi = -1e9;  // of the lambda ratio, to see the range used
  double len_lo = 1e9, len_hi = -1e9;
  for (uint64_t seed = 0; seed < 200; ++seed) {
    const HandProfile p = RandomProfile(seed, v, smin, smax, Handedness::kRight);
    ASSERT_TRUE(p.Validate().ok()) << p.Validate();
    EXPECT_EQ(p.handedness, Handedness::kRight);
    auto length_ratio = [&](double got, double def) {
      if (def == 0) {
        EXPECT_EQ(got, 0);
        return;
      }
      const double r = got / def;
      EXPECT_GE(r, (1 - v) * smin - 1e-12);
      EXPECT_LE(r, (1 + v) * smax + 1e-12);
      len_lo = std::min(len_lo, r);
      len_hi = std::max(len_hi, r);
    };
    auto shape_ratio = [&](double got, double def) {
      const double r = got / def;
      EXPECT_GE(r, 1 - v - 1e-12);
      EXPECT_LE(r, 1 + v + 1e-12);
      return r;
    };
    length_ratio(p.kappa_thumb, d.kappa_thumb);
    length_ratio(p.kappa_index, d.kappa_index);
    length_ratio(p.kappa_little, d.kappa_little);
    for (int f = 0; f < kNumFingers; ++f) {
      for (int k = 0; k < NumBones(f); ++k) length_ratio(p.bone_length[f][k], d.bone_length[f][k]);
    }
    EXPECT_EQ(p.bone_length[kThumb][2], 0);
    for (int i = 0; i < 3; ++i) length_ratio(p.thumb_cmc[i], d.thumb_cmc[i]);
    for (int i = 0; i < 2; ++i) {
      length_ratio(p.middle_mcp_offset[i], d.middle_mcp_offset[i]);
      length_ratio(p.ring_mcp_offset[i], d.ring_mcp_offset[i]);
    }
    const double r = shape_ratio(p.lambda, d.lambda);
    lo = std::min(lo, r);
    hi = std::max(hi, r);
    shape_ratio(p.rho, d.rho);
    shape_ratio(p.palm_angle, d.palm_angle);
    // Model hyper-parameters are not user proportions.
    EXPECT_EQ(p.limits, d.limits);
  }
  // The draw covers the range rather than sitting at the default.
  EXPECT_LT(lo, 1 - 0.8 * v);
  EXPECT_GT(hi, 1 + 0.8 * v);
  EXPECT_LT(len_lo, (1 - v) * smin * 1.05);
  EXPECT_GT(len_hi, (1 + v) * smax * 0.95);

  // No variation, unit scale: the default hand itself.
  EXPECT_EQ(RandomProfile(5, 0, 1, 1, Handedness::kLeft),
            HandProfile::DefaultAdult(Handedness::kLeft));
  // Large variation still gives valid profiles (1 > lambda > rho > 0).
  for (uint64_t seed = 0; seed < 300; ++seed) {
    const HandProfile p = RandomProfile(seed, 0.5, 0.7, 1.3, Handedness::kLeft);
    ASSERT_TRUE(p.Validate().ok()) << "seed " << seed << ": " << p.Validate();
  }
}

TEST(SynthTest, SequenceUsesTheSeedsProfile) {
  SynthOptions o;
  o.seed = 9;
  o.frames = 10;
  o.proportion_variation = 0.1;
  o.scale_min = 0.8;
  o.scale_max = 1.2;
  EXPECT_EQ(Make(o).profile, RandomProfile(9, 0.1, 0.8, 1.2, Handedness::kRight));
}

TEST(SynthTest, LeftHandIsTheMirrorOfTheRightHand) {
  for (SynthCamera cam : {SynthCamera::kEgocentric, SynthCamera::kFrontal}) {
    SynthOptions o;
    o.seed = 77;
    o.frames = 150;
    o.camera = cam;
    const SynthSequence r = Make(o);
    o.handedness = Handedness::kLeft;
    const SynthSequence l = Make(o);
    EXPECT_EQ(l.profile.handedness, Handedness::kLeft);
    HandProfile lp = l.profile;
    lp.handedness = Handedness::kRight;
    EXPECT_EQ(lp, r.profile);
    ASSERT_EQ(l.joints.size(), r.joints.size());
    for (size_t i = 0; i < r.joints.size(); ++i) {
      ASSERT_EQ(l.poses[i].hand_rotation, r.poses[i].hand_rotation);
      ASSERT_EQ(l.poses[i].wrist, r.poses[i].wrist);
      for (int j = 0; j < kNumJoints; ++j) {
        ASSERT_EQ(l.joints[i][j], MirrorX(r.joints[i][j])) << "frame " << i << " joint " << j;
      }
    }
    // A left hand is left: with the right-hand convention its palm normal
    // (x2 - o) x (x5 - o) points the other way from the mirrored v_P.
    for (size_t i = 0; i < r.joints.size(); ++i) {
      const Joints3& jr = r.joints[i];
      const Joints3& jl = l.joints[i];
      const Eigen::Vector3d v_p = r.poses[i].hand_rotation.col(2);
      ASSERT_GT((jr[kIndexMcp] - jr[kWrist]).cross(jr[kPinkyMcp] - jr[kWrist]).dot(v_p), 0);
      ASSERT_LT((jl[kIndexMcp] - jl[kWrist]).cross(jl[kPinkyMcp] - jl[kWrist]).dot(MirrorX(v_p)),
                0);
    }
  }
}

// §2.4's measures recomputed from the output joints alone (not from the
// pose or the model's frames), so the check does not grade itself.
struct JointMeasures {
  double palm_extent_px;
  double wrist_plane_angle;
  std::array<double, kNumFingers> finger_plane_angle;
  std::array<bool, kNumFingers> finger_defined;
};

double RayPlaneAngle(const Eigen::Vector3d& ray, const Eigen::Vector3d& normal) {
  return std::asin(std::min(1.0, std::abs(ray.normalized().dot(normal.normalized()))));
}

JointMeasures FromJoints(const Joints3& j, const CameraIntrinsics& cam) {
  JointMeasures m{};
  const int mcps[] = {kIndexMcp, kMiddleMcp, kRingMcp, kPinkyMcp};
  m.palm_extent_px = 0;
  for (int a : mcps) {
    for (int b : mcps) {
      m.palm_extent_px = std::max(m.palm_extent_px, (cam.Project(j[a]) - cam.Project(j[b])).norm());
    }
  }
  m.wrist_plane_angle = RayPlaneAngle(j[kWrist], j[kPinkyMcp] - j[kIndexMcp]);
  // v_P is perpendicular to T_P; a finger's plane holds v_P and its first
  // bone, so its normal is (first bone) x v_P.
  const Eigen::Vector3d v_p = (j[kIndexMcp] - j[kWrist]).cross(j[kPinkyMcp] - j[kWrist]);
  for (int f = kIndex; f <= kPinky; ++f) {
    const Eigen::Vector3d n = (j[ChainJoint(f, 1)] - j[BaseJoint(f)]).cross(v_p.normalized());
    m.finger_defined[f] = n.norm() > 1e-4;
    m.finger_plane_angle[f] = RayPlaneAngle(j[TipJoint(f)], n);
  }
  // The thumb's plane is spanned by its two bones once it bends.
  const Eigen::Vector3d b1 = (j[kThumbIp] - j[kThumbMcp]).normalized();
  const Eigen::Vector3d b2 = (j[kThumbTip] - j[kThumbIp]).normalized();
  const Eigen::Vector3d n = b1.cross(b2);
  m.finger_defined[kThumb] = n.norm() > std::sin(10 * kDeg);
  m.finger_plane_angle[kThumb] = RayPlaneAngle(j[kThumbTip], n);
  return m;
}

TEST(SynthTest, AvoidAmbiguousKeepsEveryFrameAwayFromSection24Cases) {
  int thumb_checked = 0, frames = 0;
  for (const SynthOptions& o : Sweep()) {
    const SynthSequence s = Make(o);
    for (size_t i = 0; i < s.joints.size(); ++i) {
      ++frames;
      const JointMeasures m = FromJoints(s.joints[i], s.camera);
      ASSERT_GE(m.palm_extent_px, 25 - 1e-9) << "frame " << i;
      ASSERT_GE(m.wrist_plane_angle, 10 * kDeg - 1e-9) << "frame " << i;
      for (int f = 0; f < kNumFingers; ++f) {
        if (!m.finger_defined[f]) continue;
        thumb_checked += f == kThumb;
        ASSERT_GE(m.finger_plane_angle[f], 8 * kDeg - 1e-9) << "frame " << i << " finger " << f;
      }
      // The library's own measure agrees with the joint-only one.
      const AmbiguityMeasures a = MeasureAmbiguity(s.profile, s.poses[i], s.camera);
      EXPECT_NEAR(a.palm_extent_px, m.palm_extent_px, 1e-6);
      EXPECT_NEAR(a.wrist_plane_angle, m.wrist_plane_angle, 1e-9);
      for (int f = 0; f < kNumFingers; ++f) {
        if (m.finger_defined[f]) {
          EXPECT_NEAR(a.finger_plane_angle[f], m.finger_plane_angle[f], 1e-6) << f;
        }
      }
      EXPECT_FALSE(IsNearAmbiguous(a, o));
    }
  }
  // The thumb check is not vacuous: the thumb bends in most gestures.
  EXPECT_GT(thumb_checked, frames / 4);
}

// Without the filter the same generator does produce near-ambiguous frames,
// so the filter above is doing work.
TEST(SynthTest, WithoutAvoidanceSomeFramesAreNearAmbiguous) {
  int near = 0;
  for (SynthOptions o : Sweep(2)) {
    o.avoid_ambiguous = false;
    const SynthSequence s = Make(o);
    for (const HandPose& p : s.poses)
      near += IsNearAmbiguous(MeasureAmbiguity(s.profile, p, s.camera), o);
  }
  EXPECT_GT(near, 0);
}

// Hand-built poses for each §2.4 case.
class AmbiguityCasesTest : public ::testing::Test {
 protected:
  CameraIntrinsics cam_{600, 600, 320, 240, 640, 480};
  HandProfile profile_ = HandProfile::DefaultAdult();
  SynthOptions options_;

  // Back of the hand to the camera, fingers up, straight, centred.
  HandPose BackView() const {
    HandPose p;
    p.hand_rotation.col(0) = Eigen::Vector3d(-1, 0, 0);
    p.hand_rotation.col(1) = Eigen::Vector3d(0, -1, 0);
    p.hand_rotation.col(2) = Eigen::Vector3d(0, 0, 1);
    p.wrist = Eigen::Vector3d(0, 0.08, 0.4);
    p.thumb_tau = 0.3;
    p.thumb_spread = 0.6;
    return p;
  }
};

TEST_F(AmbiguityCasesTest, FrontoParallelBackViewIsAmbiguous) {
  const AmbiguityMeasures m = MeasureAmbiguity(profile_, BackView(), cam_);
  // The palm is broad in the image: case (i) does not apply...
  EXPECT_GT(m.palm_extent_px, 60);
  // ...but the wrist ray lies in the circle's plane (iii), and the middle
  // finger's plane, through the optical axis, holds its tip's ray (v).
  EXPECT_LT(m.wrist_plane_angle, 5 * kDeg);
  EXPECT_LT(m.finger_plane_angle[kMiddle], 3 * kDeg);
  EXPECT_TRUE(IsNearAmbiguous(m, options_));
}

TEST_F(AmbiguityCasesTest, PalmLineAlongTheRayCollapses) {
  // Rotate the hand so x2 -> x5 runs along the optical axis, with x2 on it.
  const PalmShape palm = PalmShape::FromProfile(profile_);
  const Eigen::Vector3d a = (palm.points[4] - palm.points[1]).normalized();
  HandPose p = BackView();
  p.hand_rotation =
      Eigen::Quaterniond::FromTwoVectors(a, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  p.wrist = Eigen::Vector3d(0, 0, 0.4) - p.hand_rotation * palm.points[1];
  const AmbiguityMeasures m = MeasureAmbiguity(profile_, p, cam_);
  // x2 and x5 meet in the image; only the middle and ring MCPs' small arch
  // off the x2-x5 line (if the profile has one) keeps the extent above 0.
  EXPECT_LT(m.palm_extent_px, 10);
  EXPECT_TRUE(IsNearAmbiguous(m, options_));
}

TEST_F(AmbiguityCasesTest, ObliqueViewIsNotAmbiguous) {
  HandPose p = BackView();
  // Pitched away and rolled thumb side away from the camera (rolling it
  // toward the camera instead lines the thumb's plane up with its ray).
  p.hand_rotation = p.hand_rotation * Eigen::AngleAxisd(30 * kDeg, Eigen::Vector3d::UnitX()) *
                    Eigen::AngleAxisd(-35 * kDeg, Eigen::Vector3d::UnitY());
  p.wrist = Eigen::Vector3d(0.06, 0.1, 0.4);
  for (int f = 0; f < kNumFingers; ++f) p.theta[f] = {0.3, 0.3, f == kThumb ? 0.0 : 0.2};
  ASSERT_TRUE(WithinLimits(profile_, p));
  const AmbiguityMeasures m = MeasureAmbiguity(profile_, p, cam_);
  EXPECT_GT(m.palm_extent_px, 25);
  EXPECT_GT(m.wrist_plane_angle, 10 * kDeg);
  for (int f = 0; f < kNumFingers; ++f) EXPECT_GT(m.finger_plane_angle[f], 8 * kDeg) << f;
  EXPECT_FALSE(IsNearAmbiguous(m, options_));
}

TEST(SynthTest, BadOptionsAreRejectedByName) {
  struct Case {
    void (*edit)(SynthOptions*);
    const char* field;
  };
  const Case cases[] = {
      {[](SynthOptions* o) { o->frames = 0; }, "frames"},
      {[](SynthOptions* o) { o->fps = 0; }, "fps"},
      {[](SynthOptions* o) { o->fps = std::nan(""); }, "fps"},
      {[](SynthOptions* o) { o->proportion_variation = -0.1; }, "proportion_variation"},
      {[](SynthOptions* o) { o->proportion_variation = 0.9; }, "proportion_variation"},
      {[](SynthOptions* o) { o->scale_min = 0; }, "scale_min"},
      {[](SynthOptions* o) { o->scale_max = 0.5; }, "scale_max"},
      {[](SynthOptions* o) { o->scale_max = 1000; }, "scale_max"},  // millimetres
      {[](SynthOptions* o) {
         o->scale_min = 0.001;
         o->scale_max = 0.001;
       },
       "scale_min"},
      {[](SynthOptions* o) { o->focal_px = -1; }, "focal_px"},
      {[](SynthOptions* o) { o->image_width = 0; }, "image_width"},
      {[](SynthOptions* o) { o->image_margin_px = 300; }, "image_margin_px"},
      {[](SynthOptions* o) { o->max_joint_speed = 0; }, "max_joint_speed"},
      {[](SynthOptions* o) { o->min_wrist_plane_angle = 2; }, "min_wrist_plane_angle"},
      {[](SynthOptions* o) { o->camera = static_cast<SynthCamera>(7); }, "camera"},
  };
  for (const Case& c : cases) {
    SynthOptions o;
    c.edit(&o);
    const absl::StatusOr<SynthSequence> s = MakeSequence(o);
    ASSERT_FALSE(s.ok()) << c.field;
    EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument) << c.field;
    EXPECT_THAT(std::string(s.status().message()), ::testing::HasSubstr(c.field));
  }
  // A hand cannot fit a 40 x 30 image at these distances.
  SynthOptions o;
  o.image_width = 40;
  o.image_height = 30;
  const absl::StatusOr<SynthSequence> s = MakeSequence(o);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.status().message()), ::testing::HasSubstr("no valid starting pose"));
}

TEST(SynthTest, BatchOfUsersIsReproducibleOneByOne) {
  SynthOptions o;
  o.seed = 500;
  o.frames = 30;
  const absl::StatusOr<std::vector<SynthSequence>> batch = MakeSequences(o, 3);
  ASSERT_TRUE(batch.ok()) << batch.status();
  ASSERT_EQ(batch->size(), 3u);
  for (int i = 0; i < 3; ++i) {
    SynthOptions one = o;
    one.seed = 500 + i;
    const SynthSequence s = Make(one);
    EXPECT_EQ((*batch)[i].profile, s.profile);
    EXPECT_EQ((*batch)[i].joints.back()[kIndexTip], s.joints.back()[kIndexTip]);
  }
  EXPECT_NE((*batch)[0].profile, (*batch)[1].profile);
  EXPECT_FALSE(MakeSequences(o, -1).ok());
  ASSERT_TRUE(MakeSequences(o, 0).ok());
  EXPECT_TRUE(MakeSequences(o, 0)->empty());
}

}  // namespace
}  // namespace handlift
