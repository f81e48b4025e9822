#include "handlift/core/lifter.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <numbers>
#include <optional>
#include <random>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>

#include "handlift/core/skeleton_fit.h"
#include "handlift/core/synth.h"
#include "test_util.h"

namespace handlift {
namespace {

using testing::Auc;
using testing::Project;
using testing::ReadStbJoints;
using testing::kStbCamera;

SynthSequence Sequence(uint64_t seed, Handedness hand = Handedness::kRight,
                       SynthCamera cam = SynthCamera::kEgocentric, int frames = 120) {
  SynthOptions o;
  o.seed = seed;
  o.frames = frames;
  o.handedness = hand;
  o.camera = cam;
  // Clearly non-ambiguous poses (§2.4): planes and rays at least 15 degrees
  // apart, so exact input determines the pose.
  o.min_finger_plane_angle = 15 * std::numbers::pi / 180;
  o.min_wrist_plane_angle = 15 * std::numbers::pi / 180;
  auto s = MakeSequence(o);
  EXPECT_TRUE(s.ok()) << s.status();
  return *std::move(s);
}

Lifter MakeLifter(const HandProfile& p, LiftOptions o = {}) {
  auto l = Lifter::Create(std::make_shared<const HandProfile>(p), o);
  EXPECT_TRUE(l.ok()) << l.status();
  return *std::move(l);
}

// Every bone of a result has the profile's length and every angle is within
// the limits: the skeleton compliance the lifter promises for any input.
void ExpectCompliant(const HandProfile& p, const LiftResult& r) {
  EXPECT_TRUE(WithinLimits(p, r.pose, 1e-9));
  const Joints3& j = r.joints;
  EXPECT_NEAR((j[kIndexMcp] - j[kWrist]).norm(), p.kappa_index, 1e-8);
  EXPECT_NEAR((j[kPinkyMcp] - j[kWrist]).norm(), p.kappa_little, 1e-8);
  EXPECT_NEAR((j[kThumbMcp] - j[kThumbCmc]).norm(), p.kappa_thumb, 1e-8);
  for (int f = 0; f < kNumFingers; ++f) {
    Eigen::Vector3d prev = j[BaseJoint(f)];
    for (int k = 1; k <= NumBones(f); ++k) {
      EXPECT_NEAR((j[ChainJoint(f, k)] - prev).norm(), p.bone_length[f][k - 1], 1e-8);
      prev = j[ChainJoint(f, k)];
    }
  }
}

// What any result must be beyond the skeleton: a proper rotation, and
// every joint finite and in front of the camera.
void ExpectRigidAndInFront(const LiftResult& r) {
  EXPECT_LT((r.hand_rotation.transpose() * r.hand_rotation - Eigen::Matrix3d::Identity())
                .cwiseAbs()
                .maxCoeff(),
            1e-9);
  EXPECT_NEAR(r.hand_rotation.determinant(), 1, 1e-9);
  for (int j = 0; j < kNumJoints; ++j) {
    EXPECT_TRUE(r.joints[j].allFinite()) << JointName(j);
    EXPECT_GT(r.joints[j].z(), 1e-3) << JointName(j);
  }
}

TEST(LifterTest, ExactInputOfAllJointsRoundTripsWithinOneMillimetre) {
  for (uint64_t seed : {1, 2, 3}) {
    const SynthSequence s = Sequence(seed);
    const Lifter lifter = MakeLifter(s.profile);
    for (size_t n = 0; n < s.joints.size(); n += 3) {
      auto r = lifter.Lift(Project(s.camera, s.joints[n], kAllJointsMask), s.camera);
      ASSERT_TRUE(r.ok()) << r.status();
      if (r->flags & 0xffffu) continue;  // an ambiguous case of §2.4
      for (int j = 0; j < kNumJoints; ++j) {
        EXPECT_LT((r->joints[j] - s.joints[n][j]).norm(), 1e-3)
            << "seed " << seed << " frame " << n << " joint " << JointName(j);
      }
      EXPECT_LT(r->residual_px, 0.1);
    }
  }
}

TEST(LifterTest, ExactInputOfTheElevenLiftsThePalmWithinOneMillimetre) {
  // With 11 keypoints the fingers' middle joints are not determined, but
  // the palm (a rigid body seen in 5 points) is.
  const SynthSequence s = Sequence(4);
  const Lifter lifter = MakeLifter(s.profile);
  int checked = 0;
  for (size_t n = 0; n < s.joints.size(); n += 2) {
    auto r = lifter.Lift(Project(s.camera, s.joints[n], RequiredJointsMask()), s.camera);
    ASSERT_TRUE(r.ok()) << r.status();
    if (r->flags & (kPalmCollapsed | kPalmFlipAmbiguous | kWristRayInCirclePlane)) continue;
    ++checked;
    for (int j : {kWrist, kIndexMcp, kMiddleMcp, kRingMcp, kPinkyMcp, kThumbCmc}) {
      EXPECT_LT((r->joints[j] - s.joints[n][j]).norm(), 1e-3) << "frame " << n << " " << JointName(j);
    }
    // The tips reproject onto the input.
    for (int f = 0; f < kNumFingers; ++f) {
      EXPECT_LT((s.camera.Project(r->joints[TipJoint(f)]) - s.camera.Project(s.joints[n][TipJoint(f)])).norm(),
                1.0);
    }
  }
  EXPECT_GT(checked, 30);
}

TEST(LifterTest, AllJointsAreAtLeastAsAccurateAsEleven) {
  std::mt19937 rng(9);
  std::vector<double> e11, e21;
  for (uint64_t seed : {5, 6}) {
    const SynthSequence s = Sequence(seed);
    const Lifter lifter = MakeLifter(s.profile);
    for (size_t n = 0; n < s.joints.size(); ++n) {
      auto r11 = lifter.Lift(Project(s.camera, s.joints[n], RequiredJointsMask(), 2.0, &rng), s.camera);
      auto r21 = lifter.Lift(Project(s.camera, s.joints[n], kAllJointsMask, 2.0, &rng), s.camera);
      ASSERT_TRUE(r11.ok() && r21.ok());
      for (int j = 1; j < kNumJoints; ++j) {
        e11.push_back(1000 * (r11->joints[j] - r11->joints[0] - (s.joints[n][j] - s.joints[n][0])).norm());
        e21.push_back(1000 * (r21->joints[j] - r21->joints[0] - (s.joints[n][j] - s.joints[n][0])).norm());
      }
    }
  }
  EXPECT_GE(Auc(e21), Auc(e11));
  EXPECT_GT(Auc(e21), 0.9);
}

TEST(LifterTest, LeftHandsLiftLikeMirroredRightHands) {
  const SynthSequence right = Sequence(8, Handedness::kRight, SynthCamera::kEgocentric, 40);
  const SynthSequence left = Sequence(8, Handedness::kLeft, SynthCamera::kEgocentric, 40);
  ASSERT_EQ(left.profile.handedness, Handedness::kLeft);
  const Lifter lr = MakeLifter(right.profile);
  const Lifter ll = MakeLifter(left.profile);
  for (size_t n = 0; n < left.joints.size(); n += 4) {
    auto a = lr.Lift(Project(right.camera, right.joints[n], kAllJointsMask), right.camera);
    auto b = ll.Lift(Project(left.camera, left.joints[n], kAllJointsMask), left.camera);
    ASSERT_TRUE(a.ok() && b.ok());
    for (int j = 0; j < kNumJoints; ++j) {
      if ((b->flags & 0xffffu) == 0) {
        EXPECT_LT((b->joints[j] - left.joints[n][j]).norm(), 1e-3)
            << JointName(j) << " frame " << n << " residual " << b->residual_px << " px";
      }
      EXPECT_LT((MirrorX(a->joints[j]) - b->joints[j]).norm(), 1e-6);
    }
    EXPECT_EQ(a->flags, b->flags);
    EXPECT_NEAR(b->hand_rotation.determinant(), 1.0, 1e-9);
  }
}

TEST(LifterTest, OutputIsCompliantForNoisyRandomAndGarbageInput) {
  const SynthSequence s = Sequence(10, Handedness::kRight, SynthCamera::kEgocentric, 60);
  const Lifter lifter = MakeLifter(s.profile);
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> anywhere(-2000, 2000);
  std::vector<LiftResult> results;
  int errors = 0;
  for (size_t n = 0; n < s.joints.size(); ++n) {
    // Noisy real poses, wild noise, keypoints anywhere, and degenerate frames.
    std::vector<Keypoints2D> inputs = {Project(s.camera, s.joints[n], kAllJointsMask, 5.0, &rng),
                                       Project(s.camera, s.joints[n], RequiredJointsMask(), 40.0, &rng)};
    Keypoints2D random, collapsed;
    for (int j = 0; j < kNumJoints; ++j) {
      random.Set(j, Eigen::Vector2d(anywhere(rng), anywhere(rng)));
      collapsed.Set(j, Eigen::Vector2d(320, 240));
    }
    inputs.push_back(random);
    inputs.push_back(collapsed);
    for (size_t i = 0; i < inputs.size(); ++i) {
      auto r = lifter.Lift(inputs[i], s.camera);
      if (!r.ok()) {
        ++errors;
        // The input's fault, and said so.
        EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << r.status();
        EXPECT_NE(r.status().message().find("keypoints"), std::string::npos) << r.status();
        continue;
      }
      EXPECT_NE(&inputs[i], &inputs.back()) << "a collapsed palm must not lift";
      ExpectCompliant(s.profile, *r);
      ExpectRigidAndInFront(*r);
      EXPECT_TRUE(std::isfinite(r->residual_px));
      // residual_px is the RMS reprojection error of the joints it used.
      double sum = 0;
      int used = 0;
      for (int j = 0; j < kNumJoints; ++j) {
        if (!inputs[i].Has(j)) continue;
        sum += (s.camera.Project(r->joints[j]) - inputs[i].px[j]).squaredNorm();
        ++used;
      }
      EXPECT_NEAR(r->residual_px, std::sqrt(sum / used), 1e-6 * (1 + r->residual_px));
      results.push_back(*r);
    }
  }
  EXPECT_GE(errors, static_cast<int>(s.joints.size()));  // the collapsed frames at least
  EXPECT_GT(results.size(), 2 * s.joints.size());
  // One length per bone across all frames of the lift: spread <= 0.01 mm.
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 1; k <= NumBones(f); ++k) {
      double lo = 1e9, hi = -1e9;
      for (const LiftResult& r : results) {
        const Eigen::Vector3d from = k == 1 ? r.joints[BaseJoint(f)] : r.joints[ChainJoint(f, k - 1)];
        const double l = (r.joints[ChainJoint(f, k)] - from).norm();
        lo = std::min(lo, l);
        hi = std::max(hi, l);
      }
      EXPECT_LT(hi - lo, 1e-5) << "finger " << f << " bone " << k;
    }
  }
}

TEST(LifterTest, BadInputGetsAClearError) {
  const HandProfile p = HandProfile::DefaultAdult();
  const Lifter lifter = MakeLifter(p);
  const SynthSequence s = Sequence(11, Handedness::kRight, SynthCamera::kEgocentric, 5);
  Keypoints2D k = Project(s.camera, s.joints[0], kAllJointsMask);
  Keypoints2D missing = k;
  missing.present &= ~(1u << kRingTip);
  auto r = lifter.Lift(missing, s.camera);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("ring_tip"), std::string::npos);
  Keypoints2D nan = k;
  nan.px[kIndexPip].x() = std::nan("");
  r = lifter.Lift(nan, s.camera);
  EXPECT_NE(r.status().message().find("index_pip"), std::string::npos);
  Keypoints2D conf = k;
  conf.confidence[kWrist] = 2.0f;
  r = lifter.Lift(conf, s.camera);
  EXPECT_NE(r.status().message().find("confidence"), std::string::npos);
  CameraIntrinsics cam = s.camera;
  cam.fx = 0;
  r = lifter.Lift(k, cam);
  EXPECT_NE(r.status().message().find("fx"), std::string::npos);
  HandProfile bad = p;
  bad.kappa_little = -1;
  EXPECT_FALSE(Lifter::Create(std::make_shared<const HandProfile>(bad)).ok());
  EXPECT_FALSE(Lifter::Create(nullptr).ok());
}

TEST(LifterTest, ACallersPreviousPoseIsCheckedAndMadeRigid) {
  const SynthSequence s = Sequence(11, Handedness::kRight, SynthCamera::kEgocentric, 5);
  const Lifter lifter = MakeLifter(s.profile);
  const Keypoints2D k = Project(s.camera, s.joints[0], kAllJointsMask);
  auto good = lifter.Lift(k, s.camera);
  ASSERT_TRUE(good.ok()) << good.status();
  const HandPose pose = good->pose;
  const double noise = good->noise_px;
  auto expect_refused = [&](const HandPose& bad, const std::string& what) {
    auto warm = lifter.Lift(k, s.camera, &bad);
    EXPECT_EQ(warm.status().code(), absl::StatusCode::kInvalidArgument) << what;
    EXPECT_NE(warm.status().message().find("warm_start: " + what), std::string::npos)
        << warm.status();
    auto tracked = lifter.Track(k, s.camera, bad, noise);
    EXPECT_EQ(tracked.status().code(), absl::StatusCode::kInvalidArgument) << what;
    EXPECT_NE(tracked.status().message().find("previous: " + what), std::string::npos)
        << tracked.status();
  };
  HandPose bad = pose;
  bad.hand_rotation(0, 0) = std::nan("");
  expect_refused(bad, "hand_rotation");
  bad = pose;
  bad.theta[2][1] = std::nan("");
  expect_refused(bad, "theta[2][1]");
  bad = pose;
  bad.thumb_tau = std::numeric_limits<double>::infinity();
  expect_refused(bad, "thumb_tau");
  bad = pose;
  bad.wrist.z() = -0.2;
  expect_refused(bad, "wrist must be in front");
  for (const double scale : {1.05, 0.8, -1.0}) {
    bad = pose;
    bad.hand_rotation *= scale;
    expect_refused(bad, "hand_rotation is not a rotation");
  }
  // A rotation stored in floats, or off by a little more, is repaired: the
  // skeleton stays rigid (it was not: det 1.0003 and bones off by ~0.1 mm).
  HandPose nearly = pose;
  nearly.hand_rotation = (pose.hand_rotation.cast<float>().cast<double>() * (1 + 1e-4)).eval();
  nearly.theta[1][0] = s.profile.limits.theta_max[1][0] + 0.2;  // beyond its limit: clamped
  for (const auto& r :
       {lifter.Track(k, s.camera, nearly, noise), lifter.Lift(k, s.camera, &nearly)}) {
    ASSERT_TRUE(r.ok()) << r.status();
    ExpectCompliant(s.profile, *r);
    ExpectRigidAndInFront(*r);
  }
}

TEST(LifterTest, OptionsThatWouldFailEveryLiftAreRefusedByName) {
  const HandProfile p = HandProfile::DefaultAdult();
  const double inf = std::numeric_limits<double>::infinity();
  const struct {
    const char* name;
    double LiftOptions::*field;
    double value;
  } cases[] = {
      {"tilt_prior", &LiftOptions::tilt_prior, std::nan("")},
      {"tilt_prior", &LiftOptions::tilt_prior, inf},
      {"tilt_prior", &LiftOptions::tilt_prior, -1},
      {"prior_px", &LiftOptions::prior_px, inf},
      {"tolerance_px", &LiftOptions::tolerance_px, inf},
      {"track_gate_sigmas", &LiftOptions::track_gate_sigmas, inf},
      {"track_gate_sigmas", &LiftOptions::track_gate_sigmas, 0},
      {"collapse_px", &LiftOptions::collapse_px, std::nan("")},
      {"ray_plane_angle_deg", &LiftOptions::ray_plane_angle_deg, 120},
      {"flip_ratio", &LiftOptions::flip_ratio, inf},
      {"refine_tolerance", &LiftOptions::refine_tolerance, std::nan("")},
  };
  for (const auto& c : cases) {
    LiftOptions o;
    o.*c.field = c.value;
    auto l = Lifter::Create(std::make_shared<const HandProfile>(p), o);
    EXPECT_EQ(l.status().code(), absl::StatusCode::kInvalidArgument) << c.name << " " << c.value;
    EXPECT_NE(l.status().message().find(c.name), std::string::npos) << l.status();
  }
  EXPECT_TRUE(Lifter::Create(std::make_shared<const HandProfile>(p), LiftOptions{}).ok());
}

TEST(LifterTest, CoordinatesThatWouldOverflowAreRefused) {
  const HandProfile p = HandProfile::DefaultAdult();
  const Lifter lifter = MakeLifter(p);
  const SynthSequence s = Sequence(11, Handedness::kRight, SynthCamera::kEgocentric, 5);
  const Keypoints2D k = Project(s.camera, s.joints[0], kAllJointsMask);
  Keypoints2D far = k;
  far.px[kIndexTip].x() = 1e154;
  auto r = lifter.Lift(far, s.camera);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("index_tip"), std::string::npos) << r.status();
  // A focal length of 1e-310 is > 0, and made every ray infinite.
  for (const double fx : {1e-310, 1e-4, 1e300}) {
    CameraIntrinsics cam = s.camera;
    cam.fx = fx;
    r = lifter.Lift(k, cam);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << fx;
    EXPECT_NE(r.status().message().find("fx"), std::string::npos) << r.status();
  }
  CameraIntrinsics cam = s.camera;
  cam.cy = 1e200;
  EXPECT_NE(cam.Validate().message().find("cy"), std::string::npos);
  // Normalised image coordinates are in range.
  CameraIntrinsics normalised{.fx = 0.9, .fy = 0.9, .cx = 0.5, .cy = 0.5};
  EXPECT_TRUE(normalised.Validate().ok());
}

TEST(LifterTest, ConfidenceZeroIsNotSeenAsOnTheWire) {
  const SynthSequence s = Sequence(12, Handedness::kRight, SynthCamera::kFrontal, 10);
  const Lifter lifter = MakeLifter(s.profile);
  Keypoints2D k = Project(s.camera, s.joints[4], kAllJointsMask);
  Keypoints2D unseen = k, absent = k;
  unseen.confidence[kMiddlePip] = 0.0f;
  absent.present &= ~(1u << kMiddlePip);
  auto a = lifter.Lift(unseen, s.camera);
  auto b = lifter.Lift(absent, s.camera);
  ASSERT_TRUE(a.ok() && b.ok()) << a.status() << " " << b.status();
  for (int j = 0; j < kNumJoints; ++j) EXPECT_EQ(a->joints[j], b->joints[j]) << JointName(j);
  EXPECT_EQ(a->residual_px, b->residual_px);
  unseen.confidence[kRingTip] = 0.0f;  // required
  auto r = lifter.Lift(unseen, s.camera);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("ring_tip) has confidence 0"), std::string::npos)
      << r.status();
}

TEST(LifterTest, MissingOptionalJointsAndLowConfidenceAreFine) {
  const SynthSequence s = Sequence(12, Handedness::kRight, SynthCamera::kFrontal, 30);
  const Lifter lifter = MakeLifter(s.profile);
  for (size_t n = 0; n < s.joints.size(); n += 5) {
    Keypoints2D k = Project(s.camera, s.joints[n], kAllJointsMask);
    k.present &= ~((1u << kIndexDip) | (1u << kThumbCmc));
    k.confidence[kMiddlePip] = 0.05f;
    auto r = lifter.Lift(k, s.camera);
    ASSERT_TRUE(r.ok());
    ExpectCompliant(s.profile, *r);
  }
}

TEST(SequenceLifterTest, WarmStartTracksAndStaysCompliant) {
  const SynthSequence s = Sequence(13);
  SequenceLifter seq(MakeLifter(s.profile));
  std::mt19937 rng(2);
  std::vector<double> errors;
  for (size_t n = 0; n < s.joints.size(); ++n) {
    auto r = seq.Lift(Project(s.camera, s.joints[n], RequiredJointsMask(), 2.0, &rng), s.camera);
    ASSERT_TRUE(r.ok());
    ExpectCompliant(s.profile, *r);
    for (int j = 1; j < kNumJoints; ++j) {
      errors.push_back(1000 * (r->joints[j] - r->joints[0] - (s.joints[n][j] - s.joints[n][0])).norm());
    }
  }
  EXPECT_GT(Auc(errors), 0.85);
}

TEST(SequenceLifterTest, TrackingIsAsAccurateAsTheSearchAndSearchesOnSchedule) {
  // Noisy keypoints, as a detector gives them: tracking must take most
  // frames (it is the fast path), lose nothing against the warm-started
  // search on every frame, and leave at most track_search_every - 1
  // frames in a row to it.
  for (uint64_t seed : {21, 22}) {
    const SynthSequence s = Sequence(seed, Handedness::kRight, SynthCamera::kEgocentric, 240);
    LiftOptions search_only;
    search_only.track = false;
    SequenceLifter tracking(MakeLifter(s.profile));
    SequenceLifter searching(MakeLifter(s.profile, search_only));
    const int every = tracking.lifter().options().track_search_every;
    ASSERT_GT(every, 1);
    std::mt19937 rng(seed);
    std::vector<double> tracked_errors, searched_errors;
    int tracked = 0, in_a_row = 0;
    for (size_t n = 0; n < s.joints.size(); ++n) {
      const Keypoints2D k = Project(s.camera, s.joints[n], kAllJointsMask, 2.0, &rng);
      auto t = tracking.Lift(k, s.camera);
      auto f = searching.Lift(k, s.camera);
      ASSERT_TRUE(t.ok() && f.ok());
      ExpectCompliant(s.profile, *t);
      EXPECT_EQ(f->flags & kTracked, 0u);
      if (t->flags & kTracked) {
        ++tracked;
        ++in_a_row;
        EXPECT_LT(in_a_row, every) << "frame " << n;
      } else {
        in_a_row = 0;
      }
      for (int j = 1; j < kNumJoints; ++j) {
        tracked_errors.push_back(1000 * (t->joints[j] - s.joints[n][j]).norm());
        searched_errors.push_back(1000 * (f->joints[j] - s.joints[n][j]).norm());
      }
    }
    EXPECT_GT(tracked, static_cast<int>(s.joints.size()) * 3 / 4) << "seed " << seed;
    EXPECT_GE(Auc(tracked_errors), Auc(searched_errors) - 0.01) << "seed " << seed;
  }
}

TEST(SequenceLifterTest, TrackedRefinementsStopWhenTheirModelAgreesAndLoseNothing) {
  // LiftOptions::track_model_agreement: a tracked refinement that lands
  // where its Gauss-Newton model said it would stops there, instead of
  // taking one more iteration to find that out. Detector-like noise on all
  // joints: fewer iterations per tracked frame, the same accuracy.
  LiftOptions off;
  off.track_model_agreement = 0;
  int64_t iterations[2] = {0, 0}, tracked[2] = {0, 0};
  double error_mm[2] = {0, 0};
  // 20 users: one sequence's error moves either way with any change to the
  // refinement's path (here by up to 9 % per user; over the 20, -0.5 %).
  constexpr int kUsers = 20, kFrames = 240;
  for (uint64_t seed = 31; seed < 31 + kUsers; ++seed) {
    const SynthSequence s = Sequence(seed, Handedness::kRight, SynthCamera::kEgocentric, kFrames);
    SequenceLifter lifters[2] = {SequenceLifter(MakeLifter(s.profile)),
                                 SequenceLifter(MakeLifter(s.profile, off))};
    std::mt19937 rng(seed);
    for (size_t n = 0; n < s.joints.size(); ++n) {
      const Keypoints2D k = Project(s.camera, s.joints[n], kAllJointsMask, 1.0, &rng);
      for (int v = 0; v < 2; ++v) {
        auto r = lifters[v].Lift(k, s.camera);
        ASSERT_TRUE(r.ok()) << r.status();
        ExpectCompliant(s.profile, *r);
        if (r->flags & kTracked) {
          ++tracked[v];
          iterations[v] += r->iterations;
        }
        for (int j = 0; j < kNumJoints; ++j) {
          error_mm[v] += 1000 * (r->joints[j] - s.joints[n][j]).norm();
        }
      }
    }
  }
  ASSERT_GT(tracked[0], kUsers * kFrames * 3 / 4);
  ASSERT_GT(tracked[1], kUsers * kFrames * 3 / 4);
  const double mean_iterations[2] = {static_cast<double>(iterations[0]) / tracked[0],
                                     static_cast<double>(iterations[1]) / tracked[1]};
  std::printf("tracked iterations per frame %.3f (off: %.3f); mean error %.3f mm (off: %.3f)\n",
              mean_iterations[0], mean_iterations[1], error_mm[0] / (kUsers * kFrames * kNumJoints),
              error_mm[1] / (kUsers * kFrames * kNumJoints));
  EXPECT_LT(mean_iterations[0], 0.9 * mean_iterations[1]);
  EXPECT_LT(error_mm[0], 1.02 * error_mm[1]);
}

TEST(SequenceLifterTest, LiftsAStreamBitForBitAsTheLifterAloneAndForgetsOldJointsOnSetLifter) {
  // SequenceLifter keeps the previous frame's joints so that a tracked
  // frame need not compute them again. Its results must be those of
  // Lifter::Track / Lift from the previous pose alone, bit for bit, for
  // either hand (a left hand's joints are mirrored on the way out), and
  // after SetLifter() swaps in another profile, under which the old joints
  // are not the previous pose's any more.
  for (Handedness hand : {Handedness::kRight, Handedness::kLeft}) {
    const SynthSequence s = Sequence(31, hand, SynthCamera::kEgocentric, 90);
    const SynthSequence next = Sequence(32, hand, SynthCamera::kEgocentric, 1);
    ASSERT_NE(s.profile.bone_length[kIndex][0], next.profile.bone_length[kIndex][0]);
    SequenceLifter seq(MakeLifter(s.profile));
    Lifter alone = MakeLifter(s.profile);
    const int every = alone.options().track_search_every;
    std::optional<HandPose> previous;
    double searched_noise_px = 0;
    int tracked_in_a_row = 0, tracked = 0;
    std::mt19937 rng(5);
    for (size_t n = 0; n < s.joints.size(); ++n) {
      if (n == s.joints.size() / 2) {
        seq.SetLifter(MakeLifter(next.profile));
        alone = MakeLifter(next.profile);
      }
      const Keypoints2D k = Project(s.camera, s.joints[n], kAllJointsMask, 1.0, &rng);
      const bool track = previous.has_value() && tracked_in_a_row + 1 < every;
      auto expected = track ? alone.Track(k, s.camera, *previous, searched_noise_px)
                            : alone.Lift(k, s.camera, previous ? &*previous : nullptr);
      auto r = seq.Lift(k, s.camera);
      ASSERT_TRUE(expected.ok() && r.ok()) << "frame " << n;
      EXPECT_EQ(r->flags, expected->flags) << "frame " << n;
      EXPECT_EQ(r->iterations, expected->iterations) << "frame " << n;
      for (int j = 0; j < kNumJoints; ++j) {
        EXPECT_EQ(r->joints[j], expected->joints[j]) << "frame " << n << " joint " << j;
      }
      previous = expected->pose;
      if (expected->flags & kTracked) {
        ++tracked;
        ++tracked_in_a_row;
      } else {
        tracked_in_a_row = 0;
        searched_noise_px = expected->noise_px;
      }
    }
    EXPECT_GT(tracked, static_cast<int>(s.joints.size()) / 2);
  }
}

TEST(SequenceLifterTest, ADeferredPeriodicSearchChangesOnlyItsOwnFramesAnswer) {
  // LiftOptions::defer_periodic_search: the frame due for the periodic
  // search is answered by tracking, and its search runs later (here on
  // another thread, or not at all, or at the same time as the next Lift()).
  // Every other frame must be lifted bit for bit as without deferral,
  // whichever way the search was run, across a profile swap too.
  LiftOptions deferred;
  deferred.defer_periodic_search = true;
  for (Handedness hand : {Handedness::kRight, Handedness::kLeft}) {
    const SynthSequence s = Sequence(41, hand, SynthCamera::kEgocentric, 150);
    const SynthSequence next = Sequence(42, hand, SynthCamera::kEgocentric, 1);
    SequenceLifter inline_search(MakeLifter(s.profile));
    SequenceLifter deferring(MakeLifter(s.profile, deferred));
    std::mt19937 rng(9);
    int due = 0, swapped_at = -1;
    // The adopted search's palm flip, reported on the next tracked frame.
    uint32_t carry = 0;
    auto expected_flags = [&carry](const LiftResult& deferred_result, uint32_t inline_flags) {
      const uint32_t carried =
          (deferred_result.flags & kTracked) != 0 && carry != 0 ? carry | kResolvedFromPrevious : 0;
      carry = 0;
      return inline_flags | carried;
    };
    for (size_t n = 0; n < s.joints.size(); ++n) {
      const Keypoints2D k = Project(s.camera, s.joints[n], kAllJointsMask, 1.0, &rng);
      auto expected = inline_search.Lift(k, s.camera);
      auto r = deferring.Lift(k, s.camera);
      ASSERT_TRUE(expected.ok() && r.ok()) << "frame " << n;
      ExpectCompliant(swapped_at >= 0 ? next.profile : s.profile, *r);
      const std::shared_ptr<PendingSearch> pending = deferring.pending_search();
      if (pending != nullptr) {
        // Its own frame: tracked here, searched without deferral.
        ++due;
        EXPECT_NE(r->flags & kTracked, 0u) << "frame " << n;
        EXPECT_EQ(expected->flags & kTracked, 0u) << "frame " << n;
        carry = expected->flags & kPalmFlipAmbiguous;
        switch (due % 3) {
          case 0:
            std::thread([pending] { pending->Run(); }).join();
            EXPECT_TRUE(pending->done());
            break;
          case 1:
            break;  // left to the next Lift()
          case 2: {
            // Running while the next Lift() needs it: that Lift() must not
            // wait for it, nor differ.
            std::thread t([pending] { pending->Run(); });
            auto e2 = inline_search.Lift(k, s.camera);
            auto r2 = deferring.Lift(k, s.camera);
            t.join();
            ASSERT_TRUE(e2.ok() && r2.ok());
            EXPECT_EQ(r2->flags, expected_flags(*r2, e2->flags)) << "frame " << n << " again";
            for (int j = 0; j < kNumJoints; ++j) {
              EXPECT_EQ(r2->joints[j], e2->joints[j]) << "frame " << n << " again, joint " << j;
            }
            break;
          }
        }
        if (swapped_at < 0 && due == 1) {
          // A profile swap with a search pending (as after calibration).
          swapped_at = static_cast<int>(n);
          inline_search.SetLifter(MakeLifter(next.profile));
          deferring.SetLifter(MakeLifter(next.profile, deferred));
          EXPECT_EQ(deferring.pending_search(), nullptr);
        }
        continue;
      }
      EXPECT_EQ(r->flags, expected_flags(*r, expected->flags)) << "frame " << n;
      EXPECT_EQ(r->iterations, expected->iterations) << "frame " << n;
      for (int j = 0; j < kNumJoints; ++j) {
        EXPECT_EQ(r->joints[j], expected->joints[j]) << "frame " << n << " joint " << j;
      }
    }
    EXPECT_GE(due, 4);
    EXPECT_GE(swapped_at, 0);
  }
}

TEST(LifterTest, TrackingFromThePreviousPoseIsExactAndARefusedTrackSearches) {
  const SynthSequence s = Sequence(23);
  const SynthSequence other = Sequence(24, Handedness::kRight, SynthCamera::kFrontal, 10);
  const Lifter lifter = MakeLifter(s.profile);
  LiftOptions never;
  never.track_gate_sigmas = 1e-9;  // no fit passes: every track is refused
  const Lifter refusing = MakeLifter(s.profile, never);
  int tracked = 0;
  for (size_t n = 1; n < s.joints.size(); n += 4) {
    const Keypoints2D k = Project(s.camera, s.joints[n], kAllJointsMask);
    // From the previous frame's pose: as exact as the search.
    auto previous = lifter.Lift(Project(s.camera, s.joints[n - 1], kAllJointsMask), s.camera);
    ASSERT_TRUE(previous.ok());
    auto r = lifter.Track(k, s.camera, previous->pose, previous->noise_px);
    ASSERT_TRUE(r.ok()) << r.status();
    ExpectCompliant(s.profile, *r);
    if (r->flags & kTracked) {
      ++tracked;
      // The joint refinement's iterations (no palm fit ran).
      EXPECT_GE(r->iterations, 1);
      EXPECT_LE(r->iterations, LiftOptions().max_iterations);
    }
    if ((r->flags & 0xffffu) == 0) {
      for (int j = 0; j < kNumJoints; ++j) {
        EXPECT_LT((r->joints[j] - s.joints[n][j]).norm(), 2e-3)
            << "frame " << n << " joint " << JointName(j);
      }
    }
    // A refused track is the warm-started search, bit for bit (nothing of
    // the attempt leaks into it), from a close pose or from another hand's
    // seen by another camera.
    auto wrong = lifter.Lift(Project(other.camera, other.joints[0], kAllJointsMask), other.camera);
    ASSERT_TRUE(wrong.ok());
    for (const HandPose* from : {&previous->pose, &wrong->pose}) {
      auto searched = refusing.Track(k, s.camera, *from, previous->noise_px);
      auto lifted = refusing.Lift(k, s.camera, from);
      ASSERT_TRUE(searched.ok() && lifted.ok());
      EXPECT_EQ(searched->flags & kTracked, 0u) << "frame " << n;
      EXPECT_EQ(searched->flags, lifted->flags) << "frame " << n;
      for (int j = 0; j < kNumJoints; ++j) {
        EXPECT_EQ(searched->joints[j], lifted->joints[j]) << "frame " << n << " joint " << j;
      }
    }
    // Whatever tracking from that far makes of the frame, it is a
    // skeleton that fits it.
    auto far = lifter.Track(k, s.camera, wrong->pose, previous->noise_px);
    ASSERT_TRUE(far.ok());
    ExpectCompliant(s.profile, *far);
    EXPECT_LT(far->residual_px, 1.0) << "frame " << n;
  }
  EXPECT_GT(tracked, 0);
}

TEST(LifterTest, TrackedFramesFlagTheThumbCutAsTheSearchDoes) {
  // Tracked from the search's own pose of the same exact frame, the pose
  // is the same, so the thumb cut's flag must be too; and an ambiguity a
  // tracked frame reports was resolved by the pose it was tracked from.
  int ambiguous = 0, clear = 0;
  for (uint64_t seed : {31, 32, 33, 34}) {
    const SynthSequence s = Sequence(
        seed, Handedness::kRight, seed % 2 ? SynthCamera::kEgocentric : SynthCamera::kFrontal, 60);
    const Lifter lifter = MakeLifter(s.profile);
    for (size_t n = 0; n < s.joints.size(); ++n) {
      const Keypoints2D k = Project(s.camera, s.joints[n], kAllJointsMask);
      auto searched = lifter.Lift(k, s.camera);
      ASSERT_TRUE(searched.ok()) << searched.status();
      auto tracked = lifter.Track(k, s.camera, searched->pose, searched->noise_px);
      ASSERT_TRUE(tracked.ok()) << tracked.status();
      ASSERT_NE(tracked->flags & kTracked, 0u) << "seed " << seed << " frame " << n;
      EXPECT_EQ(tracked->flags & kThumbMcpAmbiguous, searched->flags & kThumbMcpAmbiguous)
          << "seed " << seed << " frame " << n;
      EXPECT_EQ(tracked->flags & kPalmFlipAmbiguous, 0u);
      if ((tracked->flags & 0xffffu) != 0) {
        EXPECT_NE(tracked->flags & kResolvedFromPrevious, 0u) << "seed " << seed << " frame " << n;
      }
      ++((searched->flags & kThumbMcpAmbiguous) ? ambiguous : clear);
    }
  }
  // Both cases occurred, or the comparison above tested nothing.
  EXPECT_GT(ambiguous, 0);
  EXPECT_GT(clear, 0);
  std::printf("thumb cut ambiguous in %d of %d frames\n", ambiguous, ambiguous + clear);
}

// The joints of `j` moved rigidly so that the palm's centre is `depth` ahead
// of the camera on its axis and the palm's normal is `tilt_rad` off the
// viewing ray: near 0 a small planar palm and its mirror image project
// almost alike (§2.4's flip).
Joints3 FacingTheCamera(const Joints3& j, double tilt_rad, double depth) {
  const Eigen::Vector3d w = j[kWrist], a = j[kIndexMcp], b = j[kPinkyMcp];
  const Eigen::Vector3d c = (w + a + b + j[kMiddleMcp] + j[kRingMcp]) / 5.0;
  const Eigen::Vector3d n = (a - w).cross(b - w).normalized();
  const Eigen::Vector3d want =
      Eigen::AngleAxisd(tilt_rad, Eigen::Vector3d::UnitX()) * Eigen::Vector3d(0, 0, -1);
  const Eigen::Matrix3d r = Eigen::Quaterniond::FromTwoVectors(n, want).toRotationMatrix();
  Joints3 out;
  for (int k = 0; k < kNumJoints; ++k) out[k] = r * (j[k] - c) + Eigen::Vector3d(0, 0, depth);
  return out;
}

// Lifts of 20-frame sequences of four users, their palms turned `tilt_deg`
// off the camera's axis 0.6 m ahead: the 11 keypoints with 1 px of noise,
// searched, then tracked from the search's pose with and without
// LiftOptions::track_tests_palm_flip.
struct FlipCounts {
  int frames = 0, searched_flagged = 0;
  int tracked = 0, tracked_flagged = 0, tracked_agree = 0, flagged_by_default = 0;
};
FlipCounts FlipsFacingTheCamera(double tilt_deg) {
  FlipCounts c;
  std::mt19937 rng(5);
  LiftOptions asked;
  asked.track_tests_palm_flip = true;
  for (uint64_t seed : {41, 42, 43, 44}) {
    const SynthSequence s = Sequence(seed, Handedness::kRight, SynthCamera::kFrontal, 20);
    const Lifter lifter = MakeLifter(s.profile, asked);
    const Lifter by_default = MakeLifter(s.profile);
    for (size_t n = 0; n < s.joints.size(); ++n) {
      const Joints3 j = FacingTheCamera(s.joints[n], tilt_deg * std::numbers::pi / 180, 0.6);
      const Keypoints2D k = Project(s.camera, j, RequiredJointsMask(), 1.0, &rng);
      auto searched = lifter.Lift(k, s.camera);
      EXPECT_TRUE(searched.ok()) << searched.status();
      if (!searched.ok()) continue;
      ++c.frames;
      const uint32_t flip = searched->flags & kPalmFlipAmbiguous;
      c.searched_flagged += flip != 0;
      auto tracked = lifter.Track(k, s.camera, searched->pose, searched->noise_px);
      auto plain = by_default.Track(k, s.camera, searched->pose, searched->noise_px);
      EXPECT_TRUE(tracked.ok() && plain.ok());
      if (!tracked.ok() || !plain.ok() || (tracked->flags & kTracked) == 0) continue;
      ++c.tracked;
      c.tracked_flagged += (tracked->flags & kPalmFlipAmbiguous) != 0;
      c.tracked_agree += (tracked->flags & kPalmFlipAmbiguous) == flip;
      c.flagged_by_default += (plain->flags & kPalmFlipAmbiguous) != 0;
      if (tracked->flags & kPalmFlipAmbiguous) {
        EXPECT_NE(tracked->flags & kResolvedFromPrevious, 0u) << "seed " << seed << " frame " << n;
      }
    }
  }
  std::printf(
      "tilt %4.1f deg: the search flags %d of %d frames; of %d tracked, %d flagged (%d agree)\n",
      tilt_deg, c.searched_flagged, c.frames, c.tracked, c.tracked_flagged, c.tracked_agree);
  return c;
}

TEST(LifterTest, APalmFacingTheCameraIsFlaggedAsAFlipAndATiltedOneIsNot) {
  // Face-on, a small planar palm and its mirror image project almost alike;
  // turned 45 degrees, perspective tells them apart.
  const FlipCounts face_on = FlipsFacingTheCamera(3);
  EXPECT_GE(face_on.searched_flagged, face_on.frames / 5);
  const FlipCounts turned = FlipsFacingTheCamera(45);
  EXPECT_EQ(turned.searched_flagged, 0);
}

TEST(LifterTest, TrackedFramesFlagThePalmFlipAsTheSearchDoesWhenAsked) {
  for (double tilt_deg : {3.0, 6.0, 12.0}) {
    const FlipCounts c = FlipsFacingTheCamera(tilt_deg);
    ASSERT_GT(c.tracked, c.frames / 2);
    EXPECT_GT(c.tracked_flagged, 0);
    // The tracked frame's cost (its own refinement of the search's pose)
    // is not quite the search's, so a frame at the threshold may differ.
    EXPECT_GE(c.tracked_agree, c.tracked * 19 / 20) << "tilt " << tilt_deg;
    // Off by default: the flag is the search's alone.
    EXPECT_EQ(c.flagged_by_default, 0);
  }
}

TEST(SequenceLifterTest, ADeferredSearchsPalmFlipIsReportedOnTheNextFrame) {
  // Tracked frames do not test the palm flip by default; the periodic
  // search does. Deferred, the search runs after its own frame was
  // answered, so the frame after it reports what it found.
  LiftOptions inline_options, deferred;
  inline_options.track_search_every = deferred.track_search_every = 4;
  deferred.defer_periodic_search = true;
  int due = 0, flagged = 0;
  std::mt19937 rng(5);
  for (uint64_t seed : {41, 42, 43, 44}) {
    const SynthSequence s = Sequence(seed, Handedness::kRight, SynthCamera::kFrontal, 40);
    SequenceLifter inline_search(MakeLifter(s.profile, inline_options));
    SequenceLifter deferring(MakeLifter(s.profile, deferred));
    uint32_t searched_flip = 0;
    bool after_due = false;
    for (size_t n = 0; n < s.joints.size(); ++n) {
      const Joints3 j = FacingTheCamera(s.joints[n], 3 * std::numbers::pi / 180, 0.6);
      const Keypoints2D k = Project(s.camera, j, RequiredJointsMask(), 1.0, &rng);
      auto expected = inline_search.Lift(k, s.camera);
      auto r = deferring.Lift(k, s.camera);
      ASSERT_TRUE(expected.ok() && r.ok()) << "seed " << seed << " frame " << n;
      if (after_due && (r->flags & kTracked) != 0) {
        EXPECT_EQ(r->flags & kPalmFlipAmbiguous, searched_flip)
            << "seed " << seed << " frame " << n;
        flagged += searched_flip != 0;
      }
      after_due = deferring.pending_search() != nullptr;
      if (after_due) {
        ++due;
        searched_flip = expected->flags & kPalmFlipAmbiguous;
        EXPECT_EQ(r->flags & kPalmFlipAmbiguous, 0u) << "seed " << seed << " frame " << n;
      }
    }
  }
  EXPECT_GE(due, 20);
  EXPECT_GT(flagged, 0);
}

TEST(LifterTest, BadTrackingOptionsAreRefusedByName) {
  const auto p = std::make_shared<const HandProfile>(HandProfile::DefaultAdult());
  LiftOptions o;
  o.track_gate_sigmas = 0;
  auto l = Lifter::Create(p, o);
  EXPECT_EQ(l.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(l.status().message().find("track_gate_sigmas"), std::string::npos);
  o = {};
  o.track_search_every = -1;
  l = Lifter::Create(p, o);
  EXPECT_NE(l.status().message().find("track_search_every"), std::string::npos);
  for (double agreement : {-1.0, std::nan("")}) {
    o = {};
    o.track_model_agreement = agreement;
    l = Lifter::Create(p, o);
    EXPECT_EQ(l.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(l.status().message().find("track_model_agreement"), std::string::npos);
  }
  const Lifter lifter = MakeLifter(*p);
  const SynthSequence s = Sequence(25, Handedness::kRight, SynthCamera::kEgocentric, 2);
  const Keypoints2D k = Project(s.camera, s.joints[1], kAllJointsMask);
  auto first = lifter.Lift(Project(s.camera, s.joints[0], kAllJointsMask), s.camera);
  ASSERT_TRUE(first.ok());
  for (double noise : {-1.0, std::nan("")}) {
    auto r = lifter.Track(k, s.camera, first->pose, noise);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find("stream_noise_px"), std::string::npos);
  }
}

TEST(SkeletonFitterTest, ExactAndNoisy3D) {
  const SynthSequence s = Sequence(14, Handedness::kLeft, SynthCamera::kFrontal, 60);
  auto fitter = SkeletonFitter::Create(std::make_shared<const HandProfile>(s.profile));
  ASSERT_TRUE(fitter.ok());
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0, 0.004);
  double noisy_in = 0, noisy_out = 0;
  for (size_t n = 0; n < s.joints.size(); ++n) {
    Keypoints3D exact, noisy;
    for (int j = 0; j < kNumJoints; ++j) {
      exact.Set(j, s.joints[n][j]);
      noisy.Set(j, s.joints[n][j] + Eigen::Vector3d(noise(rng), noise(rng), noise(rng)));
    }
    auto r = fitter->Fit(exact);
    ASSERT_TRUE(r.ok());
    for (int j = 0; j < kNumJoints; ++j) EXPECT_LT((r->joints[j] - s.joints[n][j]).norm(), 1e-3);
    auto d = fitter->Fit(noisy);
    ASSERT_TRUE(d.ok());
    ExpectCompliant(s.profile, *d);
    for (int j = 0; j < kNumJoints; ++j) {
      noisy_in += (noisy.xyz[j] - s.joints[n][j]).squaredNorm();
      noisy_out += (d->joints[j] - s.joints[n][j]).squaredNorm();
    }
  }
  // Denoising: the compliant fit is closer to the truth than its input.
  EXPECT_LT(noisy_out, 0.6 * noisy_in);
}

TEST(CalibrateFrom3DTest, RecoversASyntheticUser) {
  const SynthSequence s = Sequence(15, Handedness::kLeft, SynthCamera::kEgocentric, 200);
  std::vector<Keypoints3D> frames(s.joints.size());
  for (size_t n = 0; n < s.joints.size(); ++n)
    for (int j = 0; j < kNumJoints; ++j) frames[n].Set(j, s.joints[n][j]);
  CalibrationFrom3DReport report;
  auto p = CalibrateFrom3D(frames, Handedness::kLeft, HandProfile::DefaultAdult(Handedness::kLeft), &report);
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_EQ(p->handedness, Handedness::kLeft);
  EXPECT_NEAR(p->kappa_index, s.profile.kappa_index, 1e-6);
  EXPECT_NEAR(p->kappa_little, s.profile.kappa_little, 1e-6);
  EXPECT_NEAR(p->kappa_thumb, s.profile.kappa_thumb, 1e-6);
  EXPECT_NEAR(p->palm_angle, s.profile.palm_angle, 1e-6);
  EXPECT_NEAR(p->lambda, s.profile.lambda, 1e-6);
  EXPECT_LT((p->thumb_cmc - s.profile.thumb_cmc).norm(), 1e-6);
  for (int f = 0; f < kNumFingers; ++f)
    for (int k = 0; k < NumBones(f); ++k) EXPECT_NEAR(p->bone_length[f][k], s.profile.bone_length[f][k], 1e-6);
  EXPECT_EQ(report.frames_used, 200);
  EXPECT_LT(report.rms_fit_error_m, 1e-3);
  EXPECT_FALSE(CalibrateFrom3D({}, Handedness::kLeft, HandProfile::DefaultAdult()).ok());
}

TEST(CalibrateFrom3DTest, DegenerateFramesAreLeftOutOfTheMediansAndOnlyDegenerateOnesFail) {
  // Coincident index and pinky MCPs make lambda and rho 0/0 in their frame;
  // here in a third of the frames.
  const SynthSequence s = Sequence(15, Handedness::kLeft, SynthCamera::kEgocentric, 200);
  std::vector<Keypoints3D> frames(s.joints.size());
  for (size_t n = 0; n < s.joints.size(); ++n)
    for (int j = 0; j < kNumJoints; ++j) frames[n].Set(j, s.joints[n][j]);
  for (size_t n = 0; n < frames.size(); n += 3) frames[n].xyz[kPinkyMcp] = frames[n].xyz[kIndexMcp];
  auto p = CalibrateFrom3D(frames, Handedness::kLeft, HandProfile::DefaultAdult(Handedness::kLeft));
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_NEAR(p->lambda, s.profile.lambda, 1e-6);
  EXPECT_NEAR(p->rho, s.profile.rho, 1e-6);
  EXPECT_NEAR(p->kappa_little, s.profile.kappa_little, 1e-6);
  EXPECT_NEAR(p->palm_angle, s.profile.palm_angle, 1e-6);
  // Degenerate in every frame: an error naming what the frames cannot give,
  // not lambda clamped to 0.02 from a median of nothing.
  for (Keypoints3D& f : frames) f.xyz[kPinkyMcp] = f.xyz[kIndexMcp];
  p = CalibrateFrom3D(frames, Handedness::kLeft, HandProfile::DefaultAdult(Handedness::kLeft));
  EXPECT_EQ(p.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(p.status().message().find("lambda"), std::string::npos) << p.status();
}

// The paper's Table 1 protocol on the shared STB sequence (left hand, joint 0
// is the palm centre): profile from the ground truth (FL^a), 11 keypoints.
class StbTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::optional<std::vector<Joints3>> stb = ReadStbJoints();
    if (!stb) GTEST_SKIP() << "../shared/data/stb_b1counting is absent: STB accuracy not checked";
    for (const Joints3& t : *stb) {
      Keypoints3D k;
      for (int j = 0; j < kNumJoints; ++j) k.Set(j, t[j]);
      frames_.push_back(k);
    }
    camera_ = kStbCamera;
    auto p = CalibrateFrom3D(frames_, Handedness::kLeft, HandProfile::DefaultAdult(Handedness::kLeft));
    ASSERT_TRUE(p.ok()) << p.status();
    profile_ = *p;
  }

  std::pair<double, double> Evaluate(double sigma, JointMask mask) {
    const Lifter lifter = MakeLifter(profile_);
    std::mt19937 rng(42);
    std::vector<double> aligned, unaligned;
    for (const Keypoints3D& k : frames_) {
      auto r = lifter.Lift(Project(camera_, k.xyz, mask, sigma, &rng), camera_);
      EXPECT_TRUE(r.ok());
      if (!r.ok()) continue;
      const Eigen::Vector3d shift = k.xyz[0] - r->joints[0];
      for (int j = 1; j < kNumJoints; ++j) {
        unaligned.push_back(1000 * (r->joints[j] - k.xyz[j]).norm());
        aligned.push_back(1000 * (r->joints[j] + shift - k.xyz[j]).norm());
      }
    }
    return {Auc(aligned), Auc(unaligned)};
  }

  std::vector<Keypoints3D> frames_;
  CameraIntrinsics camera_;
  HandProfile profile_;
};

TEST_F(StbTest, MeetsThePapersTable1WithElevenKeypoints) {
  const auto [a0, u0] = Evaluate(0, RequiredJointsMask());
  EXPECT_GE(a0, 0.96);
  EXPECT_GE(u0, 0.93);
  EXPECT_GE(Evaluate(3, RequiredJointsMask()).first, 0.92);
  EXPECT_GE(Evaluate(5, RequiredJointsMask()).first, 0.88);
}

TEST_F(StbTest, AllJointsDoBetter) {
  EXPECT_GT(Evaluate(0, kAllJointsMask).first, Evaluate(0, RequiredJointsMask()).first);
  EXPECT_GT(Evaluate(3, kAllJointsMask).first, Evaluate(3, RequiredJointsMask()).first);
}

}  // namespace
}  // namespace handlift
