// Auto-calibration from 2D (issue 3): the acceptance evaluation on synthetic
// users and STB, bad input, and the incremental interface.
#include "handlift/core/calibrator.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "../../core/src/calibrator_ba.h"
#include "handlift/core/skeleton_fit.h"
#include "handlift/core/synth.h"
#include "test_util.h"

namespace handlift {
namespace {

using ::testing::HasSubstr;
using testing::Auc;
using testing::Project;
using testing::ReadStbJoints;
using testing::kStbCamera;

// The acceptance protocol of issue 3 for one synthetic user: 120 frames of
// varied poses (every 10th frame of a 40 s sequence) with all 21 joints and
// sigma px of noise to calibrate from; 120 other frames of the same user
// (between them) to evaluate the lift on, with the paper's 11 keypoints.
struct SyntheticUser {
  SynthSequence seq;
  std::vector<Keypoints2D> calibration;
  std::vector<Keypoints2D> eval_input;
  std::vector<Joints3> eval_truth;
};

SyntheticUser MakeUser(uint64_t seed, double sigma, Handedness hand = Handedness::kRight) {
  SynthOptions o;
  o.seed = seed;
  o.frames = 1200;
  o.handedness = hand;
  auto seq = MakeSequence(o);
  EXPECT_TRUE(seq.ok()) << seq.status();
  SyntheticUser u;
  u.seq = *std::move(seq);
  std::mt19937 rng(static_cast<uint32_t>(seed));
  for (size_t n = 0; n < u.seq.joints.size(); ++n) {
    if (n % 10 == 0) {
      u.calibration.push_back(Project(u.seq.camera, u.seq.joints[n], kAllJointsMask, sigma, &rng));
    } else if (n % 10 == 5) {
      u.eval_input.push_back(
          Project(u.seq.camera, u.seq.joints[n], RequiredJointsMask(), sigma, &rng));
      u.eval_truth.push_back(u.seq.joints[n]);
    }
  }
  return u;
}

// |estimated - true| of the 14 finger bone lengths delta_{j,l}, millimetres.
std::vector<double> BoneErrorsMm(const HandProfile& est, const HandProfile& truth) {
  std::vector<double> e;
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < NumBones(f); ++k) {
      e.push_back(1e3 * std::abs(est.bone_length[f][k] - truth.bone_length[f][k]));
    }
  }
  return e;
}

// Unaligned (aligned = false) or root-aligned per-joint errors (mm) of the
// 20 non-root joints when lifting `input` with `profile`.
void LiftErrors(const HandProfile& profile, const CameraIntrinsics& cam,
                const std::vector<Keypoints2D>& input, const std::vector<Joints3>& truth,
                bool aligned, std::vector<double>* errors) {
  auto lifter = Lifter::Create(std::make_shared<const HandProfile>(profile));
  ASSERT_TRUE(lifter.ok()) << lifter.status();
  for (size_t n = 0; n < input.size(); ++n) {
    auto r = lifter->Lift(input[n], cam);
    ASSERT_TRUE(r.ok()) << r.status();
    const Eigen::Vector3d shift =
        aligned ? Eigen::Vector3d(truth[n][kWrist] - r->joints[kWrist]) : Eigen::Vector3d::Zero();
    for (int j = 1; j < kNumJoints; ++j) {
      errors->push_back(1e3 * (r->joints[j] + shift - truth[n][j]).norm());
    }
  }
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

// The size of a profile relative to another apart from kappa_I (the given
// scale): the geometric mean of the ratios of kappa_T, kappa_L and the 14
// bones. The estimator's noise bias shows as a common factor here.
double SizeRatio(const HandProfile& est, const HandProfile& truth) {
  double sl = std::log(est.kappa_thumb / truth.kappa_thumb) +
              std::log(est.kappa_little / truth.kappa_little);
  int n = 2;
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < NumBones(f); ++k, ++n) {
      sl += std::log(est.bone_length[f][k] / truth.bone_length[f][k]);
    }
  }
  return std::exp(sl / n);
}

struct Evaluation {
  double median_bone_error_mm = 0;
  double auc_true = 0;       // unaligned, lifting with the true profile
  double auc_estimated = 0;  // unaligned, lifting with the calibrated one
  double worst_user_gap = 0;
  double min_confidence = 1;
};

// Issue 3 acceptance 1 over `users` synthetic users (seeds first..).
Evaluation EvaluateUsers(uint64_t first, int users, double sigma = 2.0) {
  Evaluation ev;
  std::vector<double> bone_errors, err_true, err_est;
  for (int u = 0; u < users; ++u) {
    const SyntheticUser user = MakeUser(first + u, sigma);
    CalibratorOptions o;
    o.known_kappa_index_m = user.seq.profile.kappa_index;
    auto res = CalibrateFrom2D(user.calibration, user.seq.camera, Handedness::kRight,
                               HandProfile::DefaultAdult(), o);
    EXPECT_TRUE(res.ok()) << "user " << first + u << ": " << res.status();
    if (!res.ok()) continue;
    EXPECT_FALSE(res->scale_from_default);
    EXPECT_NEAR(res->profile.kappa_index, user.seq.profile.kappa_index, 1e-12);
    const std::vector<double> be = BoneErrorsMm(res->profile, user.seq.profile);
    bone_errors.insert(bone_errors.end(), be.begin(), be.end());
    std::vector<double> et, ee;
    LiftErrors(user.seq.profile, user.seq.camera, user.eval_input, user.eval_truth, false, &et);
    LiftErrors(res->profile, user.seq.camera, user.eval_input, user.eval_truth, false, &ee);
    ev.worst_user_gap = std::max(ev.worst_user_gap, Auc(et) - Auc(ee));
    ev.min_confidence = std::min(ev.min_confidence, res->confidence);
    err_true.insert(err_true.end(), et.begin(), et.end());
    err_est.insert(err_est.end(), ee.begin(), ee.end());
    std::printf(
        "user %llu: median bone error %.2f mm, size %+.1f%%, AUC true %.3f est %.3f, "
        "confidence %.2f\n",
        static_cast<unsigned long long>(first + u), Median(be),
        100 * (SizeRatio(res->profile, user.seq.profile) - 1), Auc(et), Auc(ee), res->confidence);
  }
  ev.median_bone_error_mm = Median(bone_errors);
  ev.auc_true = Auc(err_true);
  ev.auc_estimated = Auc(err_est);
  std::printf(
      "%d users, sigma %.1f px: median |bone error| %.2f mm, unaligned AUC true %.3f estimated %.3f (gap %.3f, "
      "worst user %.3f), lowest confidence %.2f\n",
      users, sigma, ev.median_bone_error_mm, ev.auc_true, ev.auc_estimated,
      ev.auc_true - ev.auc_estimated, ev.worst_user_gap, ev.min_confidence);
  return ev;
}

// ---- the model pieces the adjustment differentiates ----


TEST(CalibratorModelTest, AdjustmentPiecesEqualForwardKinematics) {
  for (uint64_t seed : {3, 8}) {
    SynthOptions o;
    o.seed = seed;
    o.frames = 40;
    auto seq = MakeSequence(o);
    ASSERT_TRUE(seq.ok()) << seq.status();
    const HandProfile& p = seq->profile;
    const PalmShape palm = PalmShape::FromProfile(p);
    for (HandPose pose : seq->poses) {
      pose.hand_rotation.setIdentity();
      pose.wrist.setZero();
      const Joints3 fk = ForwardKinematics(p, pose);
      EXPECT_LT((palm.cmc - fk[kThumbCmc]).norm(), 1e-12);
      const auto thumb = calib::ThumbChainPoints(p, palm, p.kappa_thumb,
                                                 p.bone_length[kThumb].data(), pose.thumb_tau,
                                                 pose.thumb_spread, pose.gamma[kThumb],
                                                 pose.theta[kThumb].data());
      for (int k = 0; k < 3; ++k) EXPECT_LT((thumb[k] - fk[kThumbMcp + k]).norm(), 1e-12);
      for (int f = kIndex; f < kNumFingers; ++f) {
        EXPECT_LT((palm.points[f] - fk[BaseJoint(f)]).norm(), 1e-12);
        const auto chain = calib::FingerChainPoints(p, palm, f, p.bone_length[f].data(),
                                                    pose.gamma[f], pose.theta[f].data());
        for (int k = 0; k < 3; ++k) {
          EXPECT_LT((chain[k] - fk[ChainJoint(f, k + 1)]).norm(), 1e-12);
        }
      }
    }
  }
}

TEST(CalibratorModelTest, FitThumbRecoversAPerturbedThumbFromExactKeypoints) {
  SynthOptions o;
  o.seed = 5;
  o.frames = 60;
  auto seq = MakeSequence(o);
  ASSERT_TRUE(seq.ok()) << seq.status();
  int recovered = 0, frames = 0;
  for (size_t n = 0; n < seq->poses.size(); n += 3) {
    calib::FrameObs obs;
    for (int j = 0; j < kNumJoints; ++j) {
      obs.px[j] = seq->camera.Project(seq->joints[n][j]);
      obs.w[j] = 1;
    }
    HandPose pose = seq->poses[n];
    pose.gamma[kThumb] += 0.05;
    pose.theta[kThumb][0] += 0.15;
    pose.theta[kThumb][1] -= 0.1;
    const double before = calib::FrameCost(seq->camera, obs, seq->profile, pose);
    const double after = calib::FitThumb(seq->camera, obs, seq->profile, &pose);
    ++frames;
    if (after < 1e-4 && after < 1e-3 * before) ++recovered;
  }
  // Bounds can hold a perturbed angle away in a few frames, never in most.
  EXPECT_GE(recovered, frames * 9 / 10) << recovered << " of " << frames;
}

TEST(CalibratorModelTest, SharedParametersRoundTrip) {
  const HandProfile p = RandomProfile(4, 0.15, 0.9, 1.1, Handedness::kRight);
  HandProfile q = HandProfile::DefaultAdult();
  calib::UnpackShared(calib::PackShared(p), &q);
  q.kappa_index = p.kappa_index;
  q.lambda = p.lambda;
  q.rho = p.rho;
  EXPECT_EQ(calib::PackShared(q), calib::PackShared(p));
  EXPECT_EQ(q.bone_length, p.bone_length);
  EXPECT_EQ(q.thumb_cmc, p.thumb_cmc);
}

// ---- acceptance 1: synthetic users ----

TEST(CalibratorTest, TenSyntheticUsersFromTwoDimensionsAlone) {
  const Evaluation ev = EvaluateUsers(1000, 10);
  EXPECT_LE(ev.median_bone_error_mm, 2.0);
  EXPECT_LE(ev.auc_true - ev.auc_estimated, 0.02);
}

// The full acceptance run, 50 users (docs/calibration.md): run the test
// binary with --gtest_also_run_disabled_tests --gtest_filter='*FiftySynthetic*'.
TEST(CalibratorTest, DISABLED_FiftySyntheticUsersFromTwoDimensionsAlone) {
  const Evaluation ev = EvaluateUsers(2000, 50);
  EXPECT_LE(ev.median_bone_error_mm, 2.0);
  EXPECT_LE(ev.auc_true - ev.auc_estimated, 0.02);
}

// The same protocol on 50 other users (seeds 5000..): the estimator is not
// tuned to the acceptance run's seeds (docs/calibration.md).
TEST(CalibratorTest, DISABLED_FiftyOtherSyntheticUsersFromTwoDimensionsAlone) {
  const Evaluation ev = EvaluateUsers(5000, 50);
  EXPECT_LE(ev.median_bone_error_mm, 2.0);
  EXPECT_LE(ev.auc_true - ev.auc_estimated, 0.02);
}

// The same 50 users with a better detector (sigma = 1 px): how the gap
// depends on the noise (docs/calibration.md). Same thresholds.
TEST(CalibratorTest, DISABLED_FiftySyntheticUsersAtOnePixelNoise) {
  const Evaluation ev = EvaluateUsers(2000, 50, 1.0);
  EXPECT_LE(ev.median_bone_error_mm, 2.0);
  EXPECT_LE(ev.auc_true - ev.auc_estimated, 0.02);
}

// And with a worse one (sigma = 3 px): the size-bias correction must hold
// where the bias it corrects is larger. Same thresholds.
TEST(CalibratorTest, DISABLED_FiftySyntheticUsersAtThreePixelNoise) {
  const Evaluation ev = EvaluateUsers(2000, 50, 3.0);
  EXPECT_LE(ev.median_bone_error_mm, 2.0);
  EXPECT_LE(ev.auc_true - ev.auc_estimated, 0.02);
}

TEST(CalibratorTest, NoiseFreeFramesGiveTheTrueLengths) {
  const SyntheticUser user = MakeUser(77, 0.0);
  CalibratorOptions o;
  o.known_kappa_index_m = user.seq.profile.kappa_index;
  auto res = CalibrateFrom2D(user.calibration, user.seq.camera, Handedness::kRight,
                             HandProfile::DefaultAdult(), o);
  ASSERT_TRUE(res.ok()) << res.status();
  EXPECT_LT(Median(BoneErrorsMm(res->profile, user.seq.profile)), 0.5);
  EXPECT_LT(res->rms_residual_px, 0.5);
  EXPECT_GT(res->confidence, 0.7);
}

TEST(CalibratorTest, LeftHandsCalibrateLikeRightHands) {
  const SyntheticUser user = MakeUser(1003, 2.0, Handedness::kLeft);
  CalibratorOptions o;
  o.known_kappa_index_m = user.seq.profile.kappa_index;
  auto res = CalibrateFrom2D(user.calibration, user.seq.camera, Handedness::kLeft,
                             HandProfile::DefaultAdult(Handedness::kLeft), o);
  ASSERT_TRUE(res.ok()) << res.status();
  EXPECT_EQ(res->profile.handedness, Handedness::kLeft);
  EXPECT_LE(Median(BoneErrorsMm(res->profile, user.seq.profile)), 2.0);
}

TEST(CalibratorTest, WithoutAKnownLengthTheScaleComesFromTheInitialProfileAndSaysSo) {
  const SyntheticUser user = MakeUser(1004, 2.0);
  const HandProfile initial = HandProfile::DefaultAdult();
  auto res = CalibrateFrom2D(user.calibration, user.seq.camera, Handedness::kRight, initial);
  ASSERT_TRUE(res.ok()) << res.status();
  EXPECT_TRUE(res->scale_from_default);
  EXPECT_EQ(res->profile.kappa_index, initial.kappa_index);
  EXPECT_THAT(res->summary, HasSubstr("NOT measured"));
  // The shape is still right: lengths relative to kappa_I match the user's.
  const double k = user.seq.profile.kappa_index / initial.kappa_index;
  HandProfile scaled = res->profile;
  for (auto& f : scaled.bone_length) {
    for (double& b : f) b *= k;
  }
  EXPECT_LE(Median(BoneErrorsMm(scaled, user.seq.profile)), 2.0);
}

// ---- acceptance 2: STB, lengths from its 2D alone ----

TEST(CalibratorTest, StbLengthsFromTwoDimensionsLiftWithAlignedAucAbove094) {
  const std::optional<std::vector<Joints3>> stb = ReadStbJoints();
  if (!stb) GTEST_SKIP() << "../shared/data/stb_b1counting is absent: STB calibration not checked";
  const std::vector<Joints3>& truth = *stb;
  ASSERT_EQ(truth.size(), 1500u);
  const CameraIntrinsics cam = kStbCamera;
  // kappa_I from the ground truth, as the paper does (FL^{a,e}).
  std::vector<double> ki;
  for (const Joints3& t : truth) ki.push_back((t[kIndexMcp] - t[kWrist]).norm());
  CalibratorOptions o;
  o.known_kappa_index_m = Median(ki);
  std::vector<Keypoints2D> all, eleven;
  for (const Joints3& t : truth) {
    all.push_back(Project(cam, t, kAllJointsMask));
    eleven.push_back(Project(cam, t, RequiredJointsMask()));
  }
  auto res = CalibrateFrom2D(all, cam, Handedness::kLeft,
                             HandProfile::DefaultAdult(Handedness::kLeft), o);
  ASSERT_TRUE(res.ok()) << res.status();
  std::vector<double> aligned, unaligned;
  LiftErrors(res->profile, cam, eleven, truth, true, &aligned);
  LiftErrors(res->profile, cam, eleven, truth, false, &unaligned);
  std::printf("STB from 2D: aligned AUC %.3f, unaligned %.3f\n%s\n", Auc(aligned),
              Auc(unaligned), res->summary.c_str());
  EXPECT_GE(Auc(aligned), 0.94);
}

// ---- acceptance 4: bad input ----

CameraIntrinsics TestCamera() { return {600, 600, 320, 240, 640, 480}; }

TEST(CalibratorBadInputTest, TooFewUsableFramesIsAFailedPreconditionThatSaysSo) {
  const SyntheticUser user = MakeUser(1005, 2.0);
  CalibratorOptions o;
  o.known_kappa_index_m = user.seq.profile.kappa_index;
  auto res = CalibrateFrom2D(absl::MakeConstSpan(user.calibration).first(10), user.seq.camera,
                             Handedness::kRight, HandProfile::DefaultAdult(), o);
  ASSERT_FALSE(res.ok());
  EXPECT_EQ(res.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(res.status().message(), HasSubstr("at least 20 usable frames, has 10"));
}

TEST(CalibratorBadInputTest, FramesMissingRequiredJointsAreRejectedNotUsed) {
  const SyntheticUser user = MakeUser(1006, 2.0);
  auto cal = Calibrator::Create(user.seq.camera, Handedness::kRight, HandProfile::DefaultAdult());
  ASSERT_TRUE(cal.ok()) << cal.status();
  for (Keypoints2D k : user.calibration) {
    k.present &= ~(1u << kIndexTip);  // no index tip
    ASSERT_TRUE((*cal)->AddFrame(k).ok());
  }
  for (Keypoints2D k : user.calibration) {
    k.confidence[kPinkyMcp] = 0.1f;  // below min_confidence: as if missing
    ASSERT_TRUE((*cal)->AddFrame(k).ok());
  }
  const CalibrationProgress p = (*cal)->Progress();
  EXPECT_EQ(p.frames_seen, 240);
  EXPECT_EQ(p.frames_used, 0);
  EXPECT_EQ(p.frames_rejected, 240);
  EXPECT_EQ(p.confidence, 0);
  auto res = (*cal)->Solve();
  ASSERT_FALSE(res.ok());
  EXPECT_EQ(res.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(res.status().message(), HasSubstr("no frame has all required joints"));
}

TEST(CalibratorBadInputTest, AllFramesAmbiguousIsAFailedPrecondition) {
  // Every palm joint at one image point: the singular pose of Fig. 6 (i).
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  auto cal = Calibrator::Create(TestCamera(), Handedness::kRight, HandProfile::DefaultAdult());
  ASSERT_TRUE(cal.ok());
  for (int n = 0; n < 60; ++n) {
    Keypoints2D k;
    const Eigen::Vector2d c(300 + 20 * u(rng), 200 + 20 * u(rng));
    for (int j = 0; j < kNumJoints; ++j) k.Set(j, c + Eigen::Vector2d(0.3 * u(rng), 0.3 * u(rng)));
    ASSERT_TRUE((*cal)->AddFrame(k).ok());
  }
  auto res = (*cal)->Solve();
  ASSERT_FALSE(res.ok());
  EXPECT_EQ(res.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(res.status().message(), HasSubstr("are ambiguous"));
}

TEST(CalibratorBadInputTest, TheWrongHandednessIsCaught) {
  // A right hand given as a left one: an error, or a result that says
  // why it is not to be trusted; never a confident profile.
  const SyntheticUser user = MakeUser(1007, 2.0);
  CalibratorOptions o;
  o.known_kappa_index_m = user.seq.profile.kappa_index;
  auto res = CalibrateFrom2D(user.calibration, user.seq.camera, Handedness::kLeft,
                             HandProfile::DefaultAdult(Handedness::kLeft), o);
  std::printf("%s\n", res.ok() ? res->summary.c_str() : res.status().ToString().c_str());
  if (res.ok()) {
    EXPECT_LT(res->confidence, 0.3) << res->summary;
    EXPECT_THAT(res->summary, HasSubstr("handedness"));
  } else {
    EXPECT_EQ(res.status().code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_THAT(res.status().message(), HasSubstr("check the handedness"));
  }
}

TEST(CalibratorTest, RightHandsSeenFromTheFrontAreNotTakenForLeftOnes) {
  // Mirrored, a right hand seen from the front is a right hand seen from
  // behind; with proportions far from the start profile's that can fit the
  // start profile better than the hand itself does. handlift-loadgen's user
  // 122 (synthetic seed 123, frontal camera, its first 120 frames at 60 Hz)
  // was refused as a left hand that way. Its own calibrated profile fits it
  // better than the mirror image, so it is calibrated.
  for (uint64_t seed : {123u, 3u, 129u}) {
    SynthOptions o;
    o.seed = seed;
    o.frames = 300;
    o.fps = 60;
    o.handedness = Handedness::kRight;
    o.camera = SynthCamera::kFrontal;
    auto seq = MakeSequence(o);
    ASSERT_TRUE(seq.ok()) << seq.status();
    std::mt19937 rng(static_cast<uint32_t>(seed));
    std::vector<Keypoints2D> frames;
    for (int n = 0; n < 120; ++n) {
      frames.push_back(
          Project(seq->camera, seq->joints[static_cast<size_t>(n)], kAllJointsMask, 1.0, &rng));
    }
    auto res =
        CalibrateFrom2D(frames, seq->camera, Handedness::kRight, HandProfile::DefaultAdult());
    ASSERT_TRUE(res.ok()) << "seed " << seed << ": " << res.status();
    EXPECT_EQ(res->profile.handedness, Handedness::kRight);
  }
}

TEST(CalibratorBadInputTest, NonFiniteFramesAreRefusedAndChangeNothing) {
  auto cal = Calibrator::Create(TestCamera(), Handedness::kRight, HandProfile::DefaultAdult());
  ASSERT_TRUE(cal.ok());
  Keypoints2D k;
  for (int j = 0; j < kNumJoints; ++j) k.Set(j, Eigen::Vector2d(300 + j, 200 + 2 * j));
  k.px[kRingTip].x() = std::nan("");
  const absl::Status s = (*cal)->AddFrame(k);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("ring_tip"));
  k.px[kRingTip].x() = 310;
  k.confidence[kWrist] = 1.5f;
  EXPECT_EQ((*cal)->AddFrame(k).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ((*cal)->Progress().frames_seen, 0);
}

TEST(CalibratorBadInputTest, CreateValidatesItsArguments) {
  const HandProfile p = HandProfile::DefaultAdult();
  CameraIntrinsics bad = TestCamera();
  bad.fx = 0;
  EXPECT_EQ(Calibrator::Create(bad, Handedness::kRight, p).status().code(),
            absl::StatusCode::kInvalidArgument);
  HandProfile broken = p;
  broken.lambda = 0.1;  // lambda < rho
  EXPECT_EQ(Calibrator::Create(TestCamera(), Handedness::kRight, broken).status().code(),
            absl::StatusCode::kInvalidArgument);
  CalibratorOptions o;
  o.min_frames = 200;  // > max_frames
  EXPECT_EQ(Calibrator::Create(TestCamera(), Handedness::kRight, p, o).status().code(),
            absl::StatusCode::kInvalidArgument);
  o = {};
  o.known_kappa_index_m = std::nan("");
  EXPECT_EQ(Calibrator::Create(TestCamera(), Handedness::kRight, p, o).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(CalibratorBadInputTest, OutlierFramesAreTrimmedAndTheLengthsHold) {
  // 15% of the frames have their fingers' joints scrambled (a detector
  // confusing fingers): they must not drag the estimate.
  const SyntheticUser user = MakeUser(1008, 2.0);
  std::vector<Keypoints2D> frames = user.calibration;
  std::mt19937 rng(5);
  for (size_t n = 0; n < frames.size(); n += 7) {
    Keypoints2D& k = frames[n];
    std::array<Eigen::Vector2d, kNumJoints> px = k.px;
    for (int f = kIndex; f < kNumFingers; ++f) {
      const int g = kIndex + (f - kIndex + 1 + static_cast<int>(rng() % 3)) % 4;
      for (int kk = 1; kk <= 3; ++kk) k.px[ChainJoint(f, kk)] = px[ChainJoint(g, kk)];
    }
  }
  CalibratorOptions o;
  o.known_kappa_index_m = user.seq.profile.kappa_index;
  auto res = CalibrateFrom2D(frames, user.seq.camera, Handedness::kRight,
                             HandProfile::DefaultAdult(), o);
  ASSERT_TRUE(res.ok()) << res.status();
  std::printf("%s\n", res->summary.c_str());
  EXPECT_LT(res->frames_used, 120) << "no outlier frame was trimmed";
  EXPECT_LE(Median(BoneErrorsMm(res->profile, user.seq.profile)), 2.5) << res->summary;
}

TEST(CalibratorBadInputTest, FramesOfTwoDifferentHandsAreNotTrusted) {
  // Inconsistent data: half the frames from another user.
  const SyntheticUser a = MakeUser(1009, 2.0), b = MakeUser(1010, 2.0);
  std::vector<Keypoints2D> frames;
  for (size_t n = 0; n < a.calibration.size(); ++n) {
    frames.push_back(n % 2 ? a.calibration[n] : b.calibration[n]);
  }
  CalibratorOptions o;
  o.known_kappa_index_m = a.seq.profile.kappa_index;
  auto mixed = CalibrateFrom2D(frames, a.seq.camera, Handedness::kRight,
                               HandProfile::DefaultAdult(), o);
  auto clean = CalibrateFrom2D(a.calibration, a.seq.camera, Handedness::kRight,
                               HandProfile::DefaultAdult(), o);
  ASSERT_TRUE(clean.ok()) << clean.status();
  std::printf("%s\n", mixed.ok() ? mixed->summary.c_str() : mixed.status().ToString().c_str());
  if (mixed.ok()) {
    EXPECT_LT(mixed->confidence, 0.5 * clean->confidence) << mixed->summary;
    EXPECT_THAT(mixed->summary, HasSubstr("limited by"));
  } else {
    EXPECT_EQ(mixed.status().code(), absl::StatusCode::kFailedPrecondition);
  }
}

// ---- the incremental interface ----

TEST(CalibratorIncrementalTest, AStaticHandGivesLowDiversityAndLowConfidence) {
  const SyntheticUser user = MakeUser(1011, 0.0);
  auto cal = Calibrator::Create(user.seq.camera, Handedness::kRight, HandProfile::DefaultAdult());
  ASSERT_TRUE(cal.ok());
  std::mt19937 rng(9);
  for (int n = 0; n < 150; ++n) {
    ASSERT_TRUE(
        (*cal)->AddFrame(Project(user.seq.camera, user.seq.joints[0], kAllJointsMask, 2.0, &rng))
            .ok());
  }
  const CalibrationProgress p = (*cal)->Progress();
  EXPECT_EQ(p.frames_seen, 150);
  EXPECT_EQ(p.frames_used, 120);
  EXPECT_LT(p.diversity, 0.3);
  EXPECT_LT(p.confidence, 0.3);
  auto res = (*cal)->Solve();
  std::printf("%s\n", res.ok() ? res->summary.c_str() : res.status().ToString().c_str());
  if (res.ok()) {
    EXPECT_LT(res->confidence, 0.3);
    EXPECT_THAT(res->summary, HasSubstr("little pose variety"));
  }
}

TEST(CalibratorIncrementalTest, AFrozenStartIsReplacedByTheVariedFramesThatFollow) {
  // Two seconds of a hand held still, then a varied stream: the kept set
  // must end up varied (farthest-point selection) and the result accurate.
  const SyntheticUser user = MakeUser(1012, 2.0);
  CalibratorOptions o;
  o.known_kappa_index_m = user.seq.profile.kappa_index;
  auto cal = Calibrator::Create(user.seq.camera, Handedness::kRight, HandProfile::DefaultAdult(), o);
  ASSERT_TRUE(cal.ok());
  std::mt19937 rng(11);
  for (int n = 0; n < 120; ++n) {
    ASSERT_TRUE(
        (*cal)->AddFrame(Project(user.seq.camera, user.seq.joints[3], kAllJointsMask, 2.0, &rng))
            .ok());
  }
  const double frozen_diversity = (*cal)->Progress().diversity;
  EXPECT_EQ((*cal)->CurrentEstimate().kappa_index, o.known_kappa_index_m);
  for (size_t n = 0; n < user.seq.joints.size(); n += 4) {
    ASSERT_TRUE(
        (*cal)->AddFrame(Project(user.seq.camera, user.seq.joints[n], kAllJointsMask, 2.0, &rng))
            .ok());
  }
  const CalibrationProgress p = (*cal)->Progress();
  EXPECT_EQ(p.frames_used, 120);
  EXPECT_GT(p.diversity, frozen_diversity + 0.3);
  auto res = (*cal)->Solve();
  ASSERT_TRUE(res.ok()) << res.status();
  EXPECT_LE(Median(BoneErrorsMm(res->profile, user.seq.profile)), 2.0) << res->summary;
  EXPECT_EQ((*cal)->CurrentEstimate(), res->profile);
  EXPECT_EQ((*cal)->Progress().confidence, res->confidence);
}

}  // namespace
}  // namespace handlift


