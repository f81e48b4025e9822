// Auto-calibration from 2D keypoints (paper §2.3). See docs/calibration.md
// for the method and its measured accuracy.
//
// Everything inside works on the right-hand model: a left hand's keypoints
// are mirrored about the principal point on entry (as the lifter does), so
// the poses, the blocks and the profile are those of a right hand; only the
// returned profile carries the caller's handedness.
#include "handlift/core/calibrator.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "calibrator_ba.h"
#include "handlift/core/hand_model.h"

namespace handlift {
namespace {

// The lifts the calibrator compares and adjusts run to convergence: sequence
// costs decide between rounds here, and the calibrator runs off the hot path
// (the default stops when the last percent of the cost is inside the noise,
// for speed; with it the STB estimate settles elsewhere). They also clamp
// angles at their limits rather than hold them (LiftOptions::hold_bounds):
// measured on STB from 2D, aligned AUC 0.949 against 0.938. They keep the
// per-chain refinement of every finger the calibrator was tuned and
// measured with (LiftOptions::refine_finger_chains).
LiftOptions CalibrationLiftOptions() {
  LiftOptions o;
  o.refine_tolerance = 0;
  o.hold_bounds = false;
  o.refine_finger_chains = true;
  return o;
}

using calib::FrameObs;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kDeg = std::numbers::pi / 180;
constexpr int kDescJoints[10] = {kThumbMcp, kIndexMcp, kMiddleMcp, kRingMcp, kPinkyMcp,
                                 kThumbTip, kIndexTip, kMiddleTip, kRingTip, kPinkyTip};
// Frames whose palm pose the lift cannot pin down (§2.4 cases i and iii)
// are not used: a wrong palm pose is the one error the adjustment cannot
// repair from a single frame. On a frontal camera case iii is common (92% of
// STB's frames), so a stream needs some variety of view to calibrate.
constexpr uint32_t kRejectFlags = kPalmCollapsed | kWristRayInCirclePlane;
// Residuals above this (pixels) count as this much in the convergence
// measure, so one wild frame cannot hide progress everywhere else.
constexpr double kCapPx = 10.0;
// Lookup-table resolution of the lifts inside Solve(): every round has new
// bone ratios, so new tables; the Gauss-Newton blocks refine the angles
// anyway, so a coarser table costs no accuracy and saves most of the build.
constexpr int kSolveTableCells = 64;
constexpr int kSolveTableSamples = 24;
// Descriptor spread (RMS distance from the mean) that counts as varied.
constexpr double kDiversityScale = 0.25;

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  const size_t k = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + k, v.end());
  double m = v[k];
  if (v.size() % 2 == 0) {
    m = 0.5 * (m + *std::max_element(v.begin(), v.begin() + k));
  }
  return m;
}

Eigen::Vector2d Mirror(const CameraIntrinsics& cam, const Eigen::Vector2d& p) {
  return {2 * cam.cx - p.x(), p.y()};
}

// The frame as the other hand would be seen: every present joint mirrored.
Keypoints2D Mirrored(const CameraIntrinsics& cam, Keypoints2D k) {
  for (int j = 0; j < kNumJoints; ++j) {
    if (k.Has(j)) k.px[j] = Mirror(cam, k.px[j]);
  }
  return k;
}

// Translation-, rotation- and scale-free 2D pose: the ten non-wrist required
// joints relative to the wrist, turned so the wrist->middle MCP axis points
// up, divided by their RMS distance. Perspective foreshortening (the view
// of the palm) and finger articulation remain.
Eigen::VectorXd Descriptor(const Keypoints2D& k) {
  const Eigen::Vector2d o = k.px[kWrist];
  Eigen::Vector2d axis = k.px[kMiddleMcp] - o;
  if (axis.norm() < 1e-9) axis = Eigen::Vector2d(0, -1);
  axis.normalize();
  // Rotation taking axis to (0, -1).
  const double c = -axis.y(), s = -axis.x();
  Eigen::Matrix2d r;
  r << c, -s, s, c;
  Eigen::VectorXd d(20);
  double ss = 0;
  for (int i = 0; i < 10; ++i) {
    const Eigen::Vector2d v = r * (k.px[kDescJoints[i]] - o);
    d.segment<2>(2 * i) = v;
    ss += v.squaredNorm();
  }
  const double scale = std::sqrt(ss / 10);
  if (scale > 1e-9) d /= scale;
  return d;
}

// Per-joint reprojection errors (pixels) of a pose; NaN-free: a joint behind
// the camera gets a large error.
std::array<double, kNumJoints> JointErrors(const HandProfile& p, const HandPose& pose,
                                           const CameraIntrinsics& cam, const FrameObs& obs) {
  const Joints3 j = ForwardKinematics(p, pose);
  std::array<double, kNumJoints> e{};
  for (int i = 0; i < kNumJoints; ++i) {
    if (obs.w[i] <= 0) continue;
    if (!(j[i].z() > 1e-3)) {
      e[i] = 1e3;
      continue;
    }
    e[i] = (cam.Project(j[i]) - obs.px[i]).norm();
  }
  return e;
}

// sum_j conf_j min(e_j^2, cap^2): the frame's M_n in pixels, capped.
double CappedCost(const std::array<double, kNumJoints>& e, const FrameObs& conf) {
  double c = 0;
  for (int i = 0; i < kNumJoints; ++i) {
    if (conf.w[i] <= 0) continue;
    c += conf.w[i] * std::min(e[i] * e[i], kCapPx * kCapPx);
  }
  return c;
}

// Log of the common size of the lengths other than kappa_I in shared vector
// s relative to s0: the mean log ratio of kappa_L, kappa_T and the 14 bones.
double LogSize(const Eigen::VectorXd& s, const Eigen::VectorXd& s0) {
  double l = std::log(s(0) / s0(0));
  int c = 1;
  for (int i = 9; i < calib::kNumShared; ++i, ++c) l += std::log(s(i) / s0(i));
  return l / c;
}

// p with every length except kappa_I (kappa_L, kappa_T, bones, the arch
// offsets and the thumb CMC) times k; angles and lambda, rho unchanged.
HandProfile Rescaled(const HandProfile& p, double k) {
  Eigen::VectorXd s = calib::PackShared(p);
  s(0) *= k;
  s.tail(calib::kNumShared - 2) *= k;
  HandProfile q = p;
  calib::UnpackShared(s, &q);
  return q;
}

struct KeptFrame {
  Keypoints2D kp;  // right-hand pixels, joints below min_confidence removed
  Eigen::VectorXd desc;
  HandPose pose;   // lift with the start profile
  double residual_px = 0;
  uint32_t flags = 0;
};

// Prior weight (pixels^2 for a change of `scale`) of the shape prior: small
// against 120 frames of data, it only holds what the frames leave open.
constexpr double kPriorPx2 = 2.0;
// Gauss-Newton iterations of the joint adjustment: the first round (twice,
// around the thumb sweep) and each later round.
constexpr int kFirstIterations = 15;
constexpr int kLaterIterations = 6;
// The size-bias simulation: adjustment iterations per replica (the size is
// the slowest direction to converge from the replica's truth: 3 iterations
// find 75% of the offset that 10 find, 6 find 95%), pose-only iterations
// for the re-fit (3 converge), a fixed seed (a calibration is
// reproducible; both evaluations draw the same noise, so that their
// difference, the secant's slope, is not swamped by replica noise), and the
// largest correction believed (beyond it the noise model does not fit).
constexpr int kReplicaIterations = 6;
constexpr int kRefitIterations = 3;
constexpr uint32_t kReplicaSeed = 20261213;
constexpr double kMaxLogSizeCorrection = 0.1;

class CalibratorImpl : public Calibrator {
 public:
  CalibratorImpl(const CameraIntrinsics& camera, Handedness handedness, HandProfile start,
                 const CalibratorOptions& options, bool scale_from_default, Lifter lifter)
      : camera_(camera),
        handedness_(handedness),
        start_(std::move(start)),
        options_(options),
        scale_from_default_(scale_from_default),
        lifter_(std::move(lifter)) {
    dist_.assign(static_cast<size_t>(options_.max_frames) * options_.max_frames, 0.0);
  }

  absl::Status AddFrame(const Keypoints2D& frame) override {
    for (int j = 0; j < kNumJoints; ++j) {
      if (!frame.Has(j)) continue;
      if (!frame.px[j].allFinite()) {
        return absl::InvalidArgumentError(absl::StrCat(
            "calibrator: joint ", j, " (", JointName(j), ") has a non-finite coordinate"));
      }
      const float c = frame.confidence[j];
      if (!std::isfinite(c) || c < 0 || c > 1) {
        return absl::InvalidArgumentError(absl::StrCat("calibrator: joint ", j, " (", JointName(j),
                                                       ") confidence must be in [0, 1], got ", c));
      }
    }
    if ((frame.present & ~kAllJointsMask) != 0) {
      return absl::InvalidArgumentError("calibrator: presence mask names joints beyond 20");
    }
    ++seen_;
    const bool mirror = handedness_ == Handedness::kLeft;
    Keypoints2D k;
    for (int j = 0; j < kNumJoints; ++j) {
      // Confidence 0 is "not seen" whatever min_confidence says.
      if (!frame.Has(j) || frame.confidence[j] <= 0 ||
          frame.confidence[j] < options_.min_confidence) {
        continue;
      }
      k.Set(j, mirror ? Mirror(camera_, frame.px[j]) : frame.px[j], frame.confidence[j]);
    }
    for (int j : kRequiredJoints) {
      if (!k.Has(j)) {
        ++rejected_missing_;
        return absl::OkStatus();
      }
    }
    Eigen::VectorXd desc = Descriptor(k);
    const int kept = static_cast<int>(kept_.size());
    int replace = -1;
    if (kept >= options_.max_frames) {
      // Farthest-point selection: the newcomer replaces the most redundant
      // kept frame if it is farther from the kept set than that one is.
      double d_new = kInf;
      for (int i = 0; i < kept; ++i) d_new = std::min(d_new, (kept_[i].desc - desc).norm());
      replace = static_cast<int>(std::min_element(nn_.begin(), nn_.end()) - nn_.begin());
      if (d_new <= nn_[replace]) {
        ++redundant_;
        return absl::OkStatus();
      }
    }
    auto lift = lifter_.Lift(k, camera_);
    if (!lift.ok()) {
      ++rejected_lift_;
      return absl::OkStatus();
    }
    if ((lift->flags & kRejectFlags) != 0) {
      ++rejected_ambiguous_;
      return absl::OkStatus();
    }
    KeptFrame f;
    f.kp = k;
    f.desc = std::move(desc);
    f.pose = lift->pose;
    f.residual_px = lift->residual_px;
    f.flags = lift->flags;
    if (replace < 0) {
      kept_.push_back(std::move(f));
      nn_.push_back(kInf);
      replace = kept;
    } else {
      kept_[replace] = std::move(f);
      ++replaced_;
    }
    UpdateDistances(replace);
    dirty_ = true;
    return absl::OkStatus();
  }

  CalibrationProgress Progress() const override {
    CalibrationProgress p;
    p.frames_seen = seen_;
    p.frames_used = static_cast<int>(kept_.size());
    p.frames_rejected = rejected_missing_ + rejected_ambiguous_ + rejected_lift_;
    p.diversity = Diversity();
    if (have_result_ && !dirty_) {
      p.frames_used = result_.frames_used;
      p.frames_rejected += outliers_;
      p.confidence = result_.confidence;
    } else {
      p.confidence = FrameFactor(static_cast<int>(kept_.size())) * p.diversity;
      if (static_cast<int>(kept_.size()) < options_.min_frames) p.confidence = 0;
    }
    return p;
  }

  HandProfile CurrentEstimate() const override {
    if (have_result_) return result_.profile;
    HandProfile p = start_;
    p.handedness = handedness_;
    return p;
  }

  absl::StatusOr<CalibrationResult> Solve() override;

 private:
  // Distances of frame i to every other kept frame, and the nearest-
  // neighbour distances that change with it.
  void UpdateDistances(int i) {
    const int n = static_cast<int>(kept_.size());
    const int cap = options_.max_frames;
    for (int j = 0; j < n; ++j) {
      const double d = j == i ? kInf : (kept_[i].desc - kept_[j].desc).norm();
      dist_[static_cast<size_t>(i) * cap + j] = d;
      dist_[static_cast<size_t>(j) * cap + i] = d;
    }
    for (int j = 0; j < n; ++j) {
      double m = kInf;
      for (int k = 0; k < n; ++k) {
        if (k != j) m = std::min(m, dist_[static_cast<size_t>(j) * cap + k]);
      }
      nn_[j] = m;
    }
  }

  double Diversity() const {
    const int n = static_cast<int>(kept_.size());
    if (n < 2) return 0;
    Eigen::VectorXd mean = Eigen::VectorXd::Zero(kept_[0].desc.size());
    for (const KeptFrame& f : kept_) mean += f.desc;
    mean /= n;
    double ss = 0;
    for (const KeptFrame& f : kept_) ss += (f.desc - mean).squaredNorm();
    const double spread = std::sqrt(ss / n);
    return 1 - std::exp(-spread / kDiversityScale);
  }

  static double FrameFactor(int used) { return 1 - std::exp(-used / 40.0); }

  std::string RejectionText() const {
    return absl::StrCat(seen_, " frames offered: ", kept_.size(), " usable, ", rejected_missing_,
                        " missing a required joint (or below confidence ",
                        options_.min_confidence, "), ", rejected_ambiguous_,
                        " ambiguous (palm collapsed to a point or wrist ray in its circle's "
                        "plane, paper §2.4), ",
                        rejected_lift_, " could not be lifted, ", redundant_,
                        " near-duplicates of kept frames, ", replaced_,
                        " kept then replaced by more varied ones");
  }

  // ---- Solve() pieces ----
  struct State {
    HandProfile profile;
    std::vector<HandPose> poses;
  };

  void PalmSweep(State* st, const std::vector<FrameObs>& obs, const std::vector<double>& fw);
  // The maximum-likelihood estimate over shape and per-frame poses is biased
  // by the noise (the poses absorb part of it, more so where a bone can tilt
  // to fit a shorter projection than where it cannot): every length except
  // kappa_I comes out long together, by about 2.5% at sigma = 2 px. This
  // estimates that common log-size offset by simulation — antithetic
  // replicas of the estimate (its poses, noise of the sigma the residuals
  // imply) re-adjusted from the estimate — and solves for the size whose
  // replicas would come out where the estimate is (a secant step over two
  // such evaluations: the offset found at the estimate itself is too small,
  // because the fitted poses have already absorbed some noise).
  struct SizeCorrection {
    bool applied = false;
    double log_bias = 0;   // estimated log(estimated size / true size)
    double sigma_px = 0;   // noise the residuals imply
    std::string why_not;   // when not applied
  };
  SizeCorrection SizeBiasCorrection(const State& best, const std::vector<FrameObs>& obs,
                                    const std::vector<FrameObs>& conf,
                                    const std::vector<double>& fw) const;
  // Log-size offset of the adjustment on an antithetic pair of replicas of
  // *st (left unchanged) with noise sigma_px / sqrt(confidence).
  double ReplicaSizeOffset(const State& st, const std::vector<FrameObs>& obs,
                           const std::vector<FrameObs>& conf, const std::vector<double>& fw,
                           double sigma_px, uint32_t seed) const;
  // Moves each finger's rest direction to the median of its plane angles
  // over the frames (the poses do not change: rest direction and gamma turn
  // about the same axis), so that the bounds of eq. (6) sit around this
  // user's fingers rather than the initial profile's.
  void RecentreRestDirections(State* st, const std::vector<double>& fw);
  // The thumb's scale by sweep: kappa_T and its bones together at several
  // sizes, every frame's thumb re-fitted; keeps the best (see Solve()).
  void ThumbSweep(State* st, const std::vector<FrameObs>& obs, const std::vector<double>& fw);
  // (b), (c) of a round: the sweep, then the joint adjustment.
  calib::BaReport Adjust(State* st, const std::vector<FrameObs>& obs,
                         const std::vector<double>& fw, bool first, int max_it);
  double TotalCost(const State& st, const std::vector<FrameObs>& obs) const;

  CameraIntrinsics camera_;
  Handedness handedness_;
  // Off in the other hand's calibration that a handedness suspicion runs.
  bool check_handedness_ = true;
  HandProfile start_;  // right-hand model, scaled to the known kappa_I
  CalibratorOptions options_;
  bool scale_from_default_;
  Lifter lifter_;      // start profile: ambiguity flags and first poses

  std::vector<KeptFrame> kept_;
  std::vector<double> dist_;  // max_frames x max_frames
  std::vector<double> nn_;
  int seen_ = 0, rejected_missing_ = 0, rejected_ambiguous_ = 0, rejected_lift_ = 0;
  int redundant_ = 0, replaced_ = 0, outliers_ = 0;
  bool dirty_ = true;
  bool have_result_ = false;
  CalibrationResult result_;
};

double CalibratorImpl::TotalCost(const State& st, const std::vector<FrameObs>& obs) const {
  double c = 0;
  for (size_t n = 0; n < obs.size(); ++n) {
    c += CappedCost(JointErrors(st.profile, st.poses[n], camera_, obs[n]), obs[n]);
  }
  return c;
}

// The palm (eq. 4): T_P's shape — kappa_L, the T_P angle, the MCP arch
// offsets and the thumb CMC (rigid with T_P) — by Gauss-Newton with every
// frame's rigid palm pose eliminated, after a sweep over (lambda, rho).
// kappa_I is the scale and stays fixed.
//
// The sweep: with the frame poses and the other shape parameters held (as
// §2.3 holds "the other length and pose-related parameters"), lambda moves
// only the middle MCP and rho only the ring MCP, so the cost of a pair is
// C_middle(lambda) + C_ring(rho) + const, each with its own small
// least-squares problem for that MCP's arch offset. Sweeping both on a grid
// and taking the best pair with lambda - rho >= 0.05 is then exact for the
// pair and costs two 1D sweeps.
void CalibratorImpl::PalmSweep(State* st, const std::vector<FrameObs>& obs,
                               const std::vector<double>& fw) {
  HandProfile& p = st->profile;
  const int frames = static_cast<int>(obs.size());
  const PalmShape palm = PalmShape::FromProfile(p);
  const Eigen::Vector3d x2 = palm.points[1], x5 = palm.points[4];
  const Eigen::Vector3d e3(0, 0, 1);
  const Eigen::Vector3d toward = (x5 - x2).normalized().cross(e3);
  // Best cost and offset for one MCP at line position t.
  auto cost_at = [&](int joint, double t, Eigen::Vector2d* off) {
    Eigen::Vector2d o = *off;
    double cost = 0;
    for (int it = 0; it < 3; ++it) {
      Eigen::Matrix2d h = Eigen::Matrix2d::Identity() * 1e-9;
      Eigen::Vector2d g = Eigen::Vector2d::Zero();
      cost = 0;
      for (int n = 0; n < frames; ++n) {
        const double w = fw[n] * obs[n].w[joint];
        if (w <= 0) continue;
        const HandPose& pose = st->poses[n];
        const Eigen::Vector3d ph = t * x2 + (1 - t) * x5 + o.x() * toward + o.y() * e3;
        const Eigen::Vector3d q = pose.hand_rotation * ph + pose.wrist;
        if (!(q.z() > 1e-3)) {
          cost += w * 1e6;
          continue;
        }
        const Eigen::Vector2d e(camera_.fx * q.x() / q.z() + camera_.cx - obs[n].px[joint].x(),
                                camera_.fy * q.y() / q.z() + camera_.cy - obs[n].px[joint].y());
        cost += w * e.squaredNorm();
        Eigen::Matrix<double, 2, 3> jp;
        jp << camera_.fx / q.z(), 0, -camera_.fx * q.x() / (q.z() * q.z()), 0,
            camera_.fy / q.z(), -camera_.fy * q.y() / (q.z() * q.z());
        Eigen::Matrix<double, 3, 2> b;
        b.col(0) = pose.hand_rotation * toward;
        b.col(1) = pose.hand_rotation * e3;
        const Eigen::Matrix2d j = jp * b;
        h += w * j.transpose() * j;
        g += w * j.transpose() * e;
      }
      // The same weak prior as the Gauss-Newton block.
      const double pw = kPriorPx2 / std::pow(0.1 * p.kappa_index, 2);
      const Eigen::Vector2d ref =
          joint == kMiddleMcp ? start_.middle_mcp_offset : start_.ring_mcp_offset;
      h += pw * Eigen::Matrix2d::Identity();
      g += pw * (o - ref);
      cost += pw * (o - ref).squaredNorm();
      if (it == 2) break;
      o -= h.ldlt().solve(g);
    }
    *off = o;
    return cost;
  };
  constexpr double kLo = 0.05, kHi = 0.97, kStep = 0.01;
  const int steps = static_cast<int>(std::round((kHi - kLo) / kStep)) + 1;
  std::vector<double> c_mid(steps), c_ring(steps);
  std::vector<Eigen::Vector2d> o_mid(steps, p.middle_mcp_offset), o_ring(steps, p.ring_mcp_offset);
  for (int i = 0; i < steps; ++i) {
    const double t = kLo + i * kStep;
    c_mid[i] = cost_at(kMiddleMcp, t, &o_mid[i]);
    c_ring[i] = cost_at(kRingMcp, t, &o_ring[i]);
  }
  double best = kInf;
  int bl = -1, br = -1;
  for (int i = 0; i < steps; ++i) {
    for (int k = 0; k < steps; ++k) {
      if ((i - k) * kStep < 0.05 - 1e-9) continue;  // lambda - rho >= 0.05
      const double c = c_mid[i] + c_ring[k];
      if (c < best) {
        best = c;
        bl = i;
        br = k;
      }
    }
  }
  if (bl < 0) return;
  p.lambda = kLo + bl * kStep;
  p.rho = kLo + br * kStep;
  p.middle_mcp_offset = o_mid[bl];
  p.ring_mcp_offset = o_ring[br];
}

// Why a sweep: with the thumb MCP on its ray, kappa_T shows only through
// the thumb chain's consistency across frames, and a thumb that starts too
// long settles in a second minimum (MCP on the far cut of its sphere, long
// phalanges) that Gauss-Newton cannot leave. Trying a few sizes, each with
// every frame's thumb re-fitted from both cuts, finds the right basin.
void CalibratorImpl::ThumbSweep(State* st, const std::vector<FrameObs>& obs,
                                const std::vector<double>& fw) {
  const int frames = static_cast<int>(obs.size());
  const double cap = 3 * kCapPx * kCapPx;
  auto fit_all = [&](const HandProfile& p, std::vector<HandPose>* poses, int stride) {
    double c = 0;
    for (int n = 0; n < frames; n += stride) {
      if (fw[n] <= 0) continue;
      c += std::min(calib::FitThumb(camera_, obs[n], p, &(*poses)[n]), cap);
    }
    return c;
  };
  // One Gauss-Newton step for the two thumb bones with the angles held
  // (eq. 1 is linear in them), within the block's ratio range.
  auto bones_step = [&](HandProfile* p, const std::vector<HandPose>& poses, int stride) {
    Eigen::Matrix2d h = Eigen::Matrix2d::Identity() * 1e-12;
    Eigen::Vector2d g = Eigen::Vector2d::Zero();
    const PalmShape palm = PalmShape::FromProfile(*p);
    for (int n = 0; n < frames; n += stride) {
      if (fw[n] <= 0) continue;
      const HandPose& pose = poses[n];
      const double th[2] = {pose.theta[kThumb][0], pose.theta[kThumb][1]};
      double b[2] = {p->bone_length[kThumb][0], p->bone_length[kThumb][1]};
      const auto p0 = calib::ThumbChainPoints(*p, palm, p->kappa_thumb, b, pose.thumb_tau,
                                              pose.thumb_spread, pose.gamma[kThumb], th);
      std::array<std::array<Eigen::Vector3d, 3>, 2> d;
      for (int i = 0; i < 2; ++i) {
        double bd[2] = {b[0], b[1]};
        bd[i] += 1e-6;
        const auto pd = calib::ThumbChainPoints(*p, palm, p->kappa_thumb, bd, pose.thumb_tau,
                                                pose.thumb_spread, pose.gamma[kThumb], th);
        for (int k = 0; k < 3; ++k) d[i][k] = (pd[k] - p0[k]) / 1e-6;
      }
      for (int k = 1; k < 3; ++k) {
        const int joint = kThumbMcp + k;
        const double w = obs[n].w[joint];
        const Eigen::Vector3d q = pose.hand_rotation * p0[k] + pose.wrist;
        if (w <= 0 || !(q.z() > 1e-3)) continue;
        Eigen::Matrix<double, 2, 3> jp;
        jp << camera_.fx / q.z(), 0, -camera_.fx * q.x() / (q.z() * q.z()), 0,
            camera_.fy / q.z(), -camera_.fy * q.y() / (q.z() * q.z());
        Eigen::Matrix2d j;
        j.col(0) = jp * (pose.hand_rotation * d[0][k]);
        j.col(1) = jp * (pose.hand_rotation * d[1][k]);
        const Eigen::Vector2d e = camera_.Project(q) - obs[n].px[joint];
        h += w * j.transpose() * j;
        g += w * j.transpose() * e;
      }
    }
    const Eigen::Vector2d step = -h.ldlt().solve(g);
    if (!step.allFinite()) return;
    // The adjustment's ratio ranges (calibrator_ba.cc).
    const double r0 = start_.bone_length[kThumb][0] / start_.kappa_thumb;
    const double r1 = start_.bone_length[kThumb][1] / start_.bone_length[kThumb][0];
    const double b0 = std::clamp(p->bone_length[kThumb][0] + step(0), 0.65 * r0 * p->kappa_thumb,
                                 1.35 * r0 * p->kappa_thumb);
    p->bone_length[kThumb][0] = b0;
    p->bone_length[kThumb][1] =
        std::clamp(p->bone_length[kThumb][1] + step(1), 0.7 * r1 * b0, 1.5 * r1 * b0);
  };
  // Rank on a third of the frames, then re-fit all with the winner.
  constexpr int kStride = 4;
  std::vector<HandPose> poses = st->poses;
  double best = fit_all(st->profile, &poses, kStride);
  HandProfile best_p = st->profile;
  for (double scale : {0.75, 0.85, 0.95, 1.05, 1.15, 1.3}) {
    HandProfile p = st->profile;
    p.kappa_thumb = scale * start_.kappa_thumb;
    p.bone_length[kThumb][0] = scale * start_.bone_length[kThumb][0];
    p.bone_length[kThumb][1] = scale * start_.bone_length[kThumb][1];
    std::vector<HandPose> trial = st->poses;
    double c = fit_all(p, &trial, kStride);
    for (int rep = 0; rep < 2; ++rep) {
      bones_step(&p, trial, kStride);
      c = fit_all(p, &trial, kStride);
    }
    if (c < best) {
      best = c;
      best_p = p;
    }
  }
  st->profile = best_p;
  fit_all(st->profile, &st->poses, 1);
}

double CalibratorImpl::ReplicaSizeOffset(const State& st, const std::vector<FrameObs>& obs,
                                         const std::vector<FrameObs>& conf,
                                         const std::vector<double>& fw, double sigma_px,
                                         uint32_t seed) const {
  const int frames = static_cast<int>(obs.size());
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0, 1);
  std::vector<FrameObs> plus = obs, minus = obs;
  for (int n = 0; n < frames; ++n) {
    if (fw[n] <= 0) continue;
    const Joints3 joints = ForwardKinematics(st.profile, st.poses[n]);
    for (int j = 0; j < kNumJoints; ++j) {
      if (obs[n].w[j] <= 0 || !(joints[j].z() > 1e-3)) continue;
      const Eigen::Vector2d clean = camera_.Project(joints[j]);
      const Eigen::Vector2d z(normal(rng), normal(rng));
      const Eigen::Vector2d d = (sigma_px / std::sqrt(conf[n].w[j])) * z;
      plus[n].px[j] = clean + d;
      minus[n].px[j] = clean - d;
    }
  }
  calib::BaOptions o;
  o.max_iterations = kReplicaIterations;
  o.prior_px2 = kPriorPx2;
  o.reference = &start_;
  const Eigen::VectorXd s0 = calib::PackShared(st.profile);
  double offset = 0;
  for (const std::vector<FrameObs>* replica : {&plus, &minus}) {
    State r = st;
    calib::AdjustBundle(camera_, *replica, fw, o, &r.profile, &r.poses);
    offset += 0.5 * LogSize(calib::PackShared(r.profile), s0);
  }
  return offset;
}

CalibratorImpl::SizeCorrection CalibratorImpl::SizeBiasCorrection(
    const State& best, const std::vector<FrameObs>& obs, const std::vector<FrameObs>& conf,
    const std::vector<double>& fw) const {
  SizeCorrection out;
  const int frames = static_cast<int>(obs.size());
  // sigma from the residuals: confidence-weighted squares over the
  // observed coordinates less the parameters that absorbed them.
  double rss = 0;
  int coords = 0, used = 0;
  for (int n = 0; n < frames; ++n) {
    if (fw[n] <= 0) continue;
    ++used;
    const auto e = JointErrors(best.profile, best.poses[n], camera_, conf[n]);
    for (int j = 0; j < kNumJoints; ++j) {
      if (obs[n].w[j] <= 0) continue;
      rss += conf[n].w[j] * e[j] * e[j];
      coords += 2;
    }
  }
  const int dof = coords - calib::kNumLocal * used - calib::kNumShared;
  if (dof < coords / 10) {
    out.why_not = "too few observations per frame to estimate the noise";
    return out;
  }
  out.sigma_px = std::sqrt(rss / dof);
  // The replicas use every other inlier frame: the bias is a per-frame
  // effect (the poses are per frame), so half the frames show the same
  // offset at half the cost.
  std::vector<double> half(fw.size(), 0.0);
  int k = 0;
  for (int n = 0; n < frames; ++n) {
    if (fw[n] > 0 && k++ % 2 == 0) half[n] = fw[n];
  }
  // g(x) = x + b(x) with x the log size relative to the estimate and b the
  // replicas' offset there; the corrected size solves g(x) = 0. First
  // evaluation at the estimate, the second at the first-order correction
  // with the poses re-fitted to the data for that size.
  const double b1 = ReplicaSizeOffset(best, obs, conf, half, out.sigma_px, kReplicaSeed);
  State s1{Rescaled(best.profile, std::exp(-b1)), best.poses};
  {
    calib::BaOptions o;
    o.max_iterations = kRefitIterations;
    o.hold_shape = true;
    calib::AdjustBundle(camera_, obs, half, o, &s1.profile, &s1.poses);
  }
  const double b2 = ReplicaSizeOffset(s1, obs, conf, half, out.sigma_px, kReplicaSeed);
  // Secant through (0, b1) and (-b1, b2 - b1); its slope 1 + db/dx is kept
  // within [1/3, 1.5] so that replica noise cannot blow the step up.
  const double slope = std::abs(b1) > 1e-6 ? std::clamp(2 - b2 / b1, 1.0 / 3, 1.5) : 1.0;
  out.log_bias = b1 / slope;
  if (!(std::abs(out.log_bias) <= kMaxLogSizeCorrection)) {
    out.why_not = absl::StrFormat("the simulated bias (%+.1f%%) is implausibly large",
                                  100 * out.log_bias);
    out.log_bias = 0;
    return out;
  }
  out.applied = true;
  return out;
}

void CalibratorImpl::RecentreRestDirections(State* st, const std::vector<double>& fw) {
  const ModelLimits& lim = st->profile.limits;
  for (int f = 0; f < kNumFingers; ++f) {
    std::vector<double> g;
    for (size_t n = 0; n < st->poses.size(); ++n) {
      if (fw[n] > 0) g.push_back(st->poses[n].gamma[f]);
    }
    const double m = Median(g);
    if (std::abs(m) < 0.5 * kDeg) continue;
    const double rest = std::clamp(st->profile.rest_direction[f] + m, -std::numbers::pi / 3,
                                   std::numbers::pi / 3);
    const double shift = rest - st->profile.rest_direction[f];
    st->profile.rest_direction[f] = rest;
    for (HandPose& pose : st->poses) {
      pose.gamma[f] = std::clamp(pose.gamma[f] - shift, lim.gamma_min, lim.gamma_max);
    }
  }
}

calib::BaReport CalibratorImpl::Adjust(State* st, const std::vector<FrameObs>& obs,
                                      const std::vector<double>& fw, bool first, int max_it) {
  PalmSweep(st, obs, fw);
  calib::BaOptions o;
  o.max_iterations = max_it;
  o.prior_px2 = kPriorPx2;
  o.reference = &start_;
  calib::BaReport rep = calib::AdjustBundle(camera_, obs, fw, o, &st->profile, &st->poses);
  if (first) {
    // The thumb sweep needs a palm that is already close: after the first
    // adjustment, then adjust again from the winner.
    ThumbSweep(st, obs, fw);
    const calib::BaReport again = calib::AdjustBundle(camera_, obs, fw, o, &st->profile, &st->poses);
    rep.cost_after = again.cost_after;
    rep.iterations += again.iterations;
    rep.qp_failed |= again.qp_failed;
  }
  return rep;
}

absl::StatusOr<CalibrationResult> CalibratorImpl::Solve() {
  const int kept = static_cast<int>(kept_.size());
  if (kept < options_.min_frames) {
    std::string why;
    if (seen_ == 0) {
      why = "calibration: no frames were offered";
    } else if (kept == 0 && rejected_ambiguous_ > 0 &&
               rejected_ambiguous_ == seen_ - rejected_missing_ - rejected_lift_) {
      why = absl::StrCat("calibration: all ", rejected_ambiguous_,
                         " frames that have the required joints are ambiguous");
    } else if (kept == 0 && rejected_missing_ == seen_) {
      why = "calibration: no frame has all required joints above the confidence threshold";
    } else {
      why = absl::StrCat("calibration needs at least ", options_.min_frames,
                         " usable frames, has ", kept);
    }
    return absl::FailedPreconditionError(absl::StrCat(why, " (", RejectionText(), ")"));
  }

  // Observations, confidence-weighted (mirrored already).
  std::vector<FrameObs> conf(kept);
  for (int n = 0; n < kept; ++n) {
    for (int j = 0; j < kNumJoints; ++j) {
      conf[n].px[j] = kept_[n].kp.px[j];
      conf[n].w[j] = kept_[n].kp.Has(j) ? std::max(1e-3, double(kept_[n].kp.confidence[j])) : 0.0;
    }
  }

  // Handedness: the same frames lifted as the other hand. A clearly better
  // fit there can mean the caller's handedness is wrong, or only that the
  // start profile's proportions are far from this hand's: a right hand seen
  // from the front, mirrored, is a right hand seen from behind, and with the
  // wrong proportions that can fit better. So a suspicion is judged again
  // after the solve, against this hand's own profile (below).
  std::string doubts;
  double hand_factor = 1.0;
  std::vector<int> hand_frames;  // the frames both hands were lifted on
  double other_hand_px = 0, start_profile_px = 0;
  {
    std::vector<double> same, other;
    const int step = std::max(1, kept / 24);
    for (int n = 0; n < kept; n += step) {
      auto r = lifter_.Lift(Mirrored(camera_, kept_[n].kp), camera_);
      if (!r.ok()) continue;
      hand_frames.push_back(n);
      same.push_back(kept_[n].residual_px);
      other.push_back(r->residual_px);
    }
    start_profile_px = Median(same);
    other_hand_px = Median(other);
  }
  const bool hand_suspect = check_handedness_ && !hand_frames.empty() &&
                            other_hand_px < 0.9 * start_profile_px && start_profile_px > 1.5;

  State st;
  st.profile = start_;
  st.poses.resize(kept);
  for (int n = 0; n < kept; ++n) st.poses[n] = kept_[n].pose;

  std::vector<FrameObs> obs = conf;
  std::vector<double> fw(kept, 1.0);
  double first_cost = TotalCost(st, conf);
  State best = st;
  double best_cost = first_cost;
  int rounds = 0;
  int outliers = 0;
  bool qp_failures = false;
  double frame_median_px = 0;
  LiftOptions lift_options = lifter_.options();
  lift_options.tables.cells_per_side = kSolveTableCells;
  lift_options.tables.samples_per_joint = kSolveTableSamples;
  for (int round = 0; round < options_.max_rounds; ++round) {
    rounds = round + 1;
    if (round > 0) {
      // (a) Lift every frame with the current profile; keep, per frame, the
      // better of the new lift and the pose carried from the last round.
      auto lifter = Lifter::Create(std::make_shared<const HandProfile>(st.profile), lift_options);
      if (lifter.ok()) {
        for (int n = 0; n < kept; ++n) {
          auto r = lifter->Lift(kept_[n].kp, camera_);
          if (!r.ok()) continue;
          const double c_new = CappedCost(JointErrors(st.profile, r->pose, camera_, conf[n]), conf[n]);
          const double c_old =
              CappedCost(JointErrors(st.profile, st.poses[n], camera_, conf[n]), conf[n]);
          if (c_new < c_old) st.poses[n] = r->pose;
        }
      }
    }
    // Robust weights: frames far off the rest are trimmed, single joints
    // down-weighted (Huber) by their residual under the current state.
    std::vector<std::array<double, kNumJoints>> err(kept);
    std::vector<double> frame_rms(kept), all;
    for (int n = 0; n < kept; ++n) {
      err[n] = JointErrors(st.profile, st.poses[n], camera_, conf[n]);
      double ss = 0, ws = 0;
      for (int j = 0; j < kNumJoints; ++j) {
        if (conf[n].w[j] <= 0) continue;
        ss += conf[n].w[j] * err[n][j] * err[n][j];
        ws += conf[n].w[j];
        all.push_back(err[n][j]);
      }
      frame_rms[n] = std::sqrt(ss / std::max(ws, 1e-9));
    }
    const double med = Median(frame_rms);
    frame_median_px = med;
    std::vector<double> dev(kept);
    for (int n = 0; n < kept; ++n) dev[n] = std::abs(frame_rms[n] - med);
    const double mad = 1.4826 * Median(dev);
    const double trim = std::max(med + 5 * mad + 1.0, 2.5 * med);
    const double sigma = Median(all) / 1.1774;  // Rayleigh median
    const double huber = std::max(2.5 * sigma, 0.5);
    outliers = 0;
    for (int n = 0; n < kept; ++n) {
      fw[n] = frame_rms[n] <= trim ? 1.0 : 0.0;
      if (fw[n] == 0) ++outliers;
      for (int j = 0; j < kNumJoints; ++j) {
        const double e = err[n][j];
        obs[n].w[j] = conf[n].w[j] * (e <= huber ? 1.0 : huber / e);
      }
    }
    // (b), (c): the palm, the thumb, the fingers.
    const calib::BaReport ba =
        Adjust(&st, obs, fw, round == 0, round == 0 ? kFirstIterations : kLaterIterations);
    if (ba.qp_failed) qp_failures = true;
    RecentreRestDirections(&st, fw);
    const double cost = TotalCost(st, conf);
    // Sum M_n must improve by 1% for another round to be worth its lift.
    const bool improved = cost < best_cost * (1 - 1e-2);
    if (cost < best_cost) {
      best = st;
      best_cost = cost;
    }
    if (!improved && round > 0) break;
  }

  // The noise bias of the lengths, by simulation (see SizeBiasCorrection).
  SizeCorrection size_fix = SizeBiasCorrection(best, obs, conf, fw);
  HandProfile corrected = best.profile;
  if (size_fix.applied) {
    corrected = Rescaled(best.profile, std::exp(-size_fix.log_bias));
    if (!corrected.Validate().ok()) {
      corrected = best.profile;
      size_fix.applied = false;
      size_fix.why_not = "the corrected profile would be invalid";
    }
  }

  if (hand_suspect) {
    // Judged again with both hands calibrated from these frames the same way:
    // each hand's better fit, with the start profile or its own calibrated
    // one, lifting the sampled frames (the other hand's mirrored).
    auto median_lift_px = [&](const HandProfile& profile, bool mirrored) {
      std::vector<double> px;
      auto lifter = Lifter::Create(std::make_shared<const HandProfile>(profile), lift_options);
      if (!lifter.ok()) return std::numeric_limits<double>::infinity();
      for (int n : hand_frames) {
        const Keypoints2D& k = kept_[n].kp;
        auto r = lifter->Lift(mirrored ? Mirrored(camera_, k) : k, camera_);
        if (r.ok()) px.push_back(r->residual_px);
      }
      return px.empty() ? std::numeric_limits<double>::infinity() : Median(px);
    };
    const double own_px = std::min(start_profile_px, median_lift_px(corrected, false));
    // The other hand's calibration, in this one's mirrored internal frame
    // (right-handed, as this one's), without a handedness check of its own.
    double other_px = other_hand_px;  // the start profile's, if it fails
    {
      CalibratorImpl other(camera_, Handedness::kRight, start_, options_, scale_from_default_,
                           lifter_);
      other.check_handedness_ = false;
      for (const KeptFrame& f : kept_) other.AddFrame(Mirrored(camera_, f.kp)).IgnoreError();
      auto r = other.Solve();
      if (r.ok()) other_px = std::min(other_px, median_lift_px(r->profile, true));
    }
    const Handedness other_hand =
        handedness_ == Handedness::kRight ? Handedness::kLeft : Handedness::kRight;
    if (other_px < 0.7 * own_px && own_px > 1.5) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "calibration: the frames fit a %s hand better than the %s hand this calibrator was "
          "created for (median lift residual %.2f px vs %.2f px over %d frames, each hand's "
          "profile calibrated from them): check the handedness",
          HandednessName(other_hand), HandednessName(handedness_), other_px, own_px,
          static_cast<int>(hand_frames.size())));
    }
    if (other_px < 0.9 * own_px && own_px > 1.5) {
      hand_factor = 0.5;
      absl::StrAppendFormat(&doubts,
                            " The frames fit a %s hand almost as well (%.2f px vs %.2f px): is the "
                            "handedness right?",
                            HandednessName(other_hand), other_px, own_px);
    }
  }

  // Agreement: the blocks re-solved on the even and the odd frames from the
  // converged state; half the difference estimates the lengths' uncertainty.
  double uncertainty_mm = 0;
  {
    std::vector<double> w_even(kept, 0.0), w_odd(kept, 0.0);
    for (int n = 0; n < kept; ++n) (n % 2 == 0 ? w_even : w_odd)[n] = fw[n];
    State a = best, b = best;
    for (auto [s, w] : {std::pair{&a, &w_even}, std::pair{&b, &w_odd}}) {
      Adjust(s, obs, *w, false, 2);
    }
    double ss = 0;
    int cnt = 0;
    auto add = [&](double x, double y) {
      ss += (x - y) * (x - y);
      ++cnt;
    };
    add(a.profile.kappa_little, b.profile.kappa_little);
    for (int i = 0; i < 3; ++i) add(a.profile.thumb_cmc(i), b.profile.thumb_cmc(i));
    add(a.profile.kappa_thumb, b.profile.kappa_thumb);
    for (int f = 0; f < kNumFingers; ++f) {
      for (int k = 0; k < NumBones(f); ++k) add(a.profile.bone_length[f][k], b.profile.bone_length[f][k]);
    }
    uncertainty_mm = 0.5 * std::sqrt(ss / cnt) * 1e3;
  }

  // Final residual over the inlier frames.
  double ss = 0, ws = 0;
  int used = 0;
  for (int n = 0; n < kept; ++n) {
    if (fw[n] <= 0) continue;
    ++used;
    const auto e = JointErrors(best.profile, best.poses[n], camera_, conf[n]);
    for (int j = 0; j < kNumJoints; ++j) {
      if (conf[n].w[j] <= 0) continue;
      ss += e[j] * e[j];
      ws += 1;
    }
  }
  const double rms = std::sqrt(ss / std::max(ws, 1.0));
  if (used < options_.min_frames) {
    return absl::FailedPreconditionError(absl::StrCat(
        "calibration: the frames are inconsistent: only ", used, " of ", kept,
        " agree with one hand (the rest were trimmed as outliers; median frame residual ",
        absl::StrFormat("%.1f", frame_median_px), " px)"));
  }

  const double c_frames = FrameFactor(used);
  const double c_div = Diversity();
  const double c_res = rms <= 3 ? 1.0 : std::exp(-(rms - 3) / 3);
  const double c_agree = 1 / (1 + std::pow(uncertainty_mm / 1.5, 2));
  const double out_frac = static_cast<double>(outliers) / kept;
  const double c_out = (1 - out_frac) * (1 - out_frac);
  const double confidence =
      std::clamp(c_frames * c_div * c_res * c_agree * c_out * hand_factor, 0.0, 1.0);
  std::vector<std::string> limits;
  if (c_frames < 0.8) limits.push_back(absl::StrCat("few frames (", used, ")"));
  if (c_div < 0.6) limits.push_back(absl::StrFormat("little pose variety (diversity %.2f)", c_div));
  if (c_res < 0.8) limits.push_back(absl::StrFormat("large residual (%.2f px)", rms));
  if (c_agree < 0.8) {
    limits.push_back(absl::StrFormat("halves of the frames disagree (+-%.1f mm)", uncertainty_mm));
  }
  if (c_out < 0.8) limits.push_back(absl::StrCat(outliers, " outlier frames"));
  if (hand_factor < 1) limits.push_back("handedness doubtful");
  if (qp_failures) {
    doubts += " A length step's quadratic program failed; the estimate stopped there.";
  }

  CalibrationResult res;
  res.profile = corrected;
  res.profile.handedness = handedness_;
  res.confidence = confidence;
  res.scale_from_default = scale_from_default_;
  res.frames_used = used;
  res.rms_residual_px = rms;
  const HandProfile& p = res.profile;
  auto mm = [](double v) { return absl::StrFormat("%.1f", v * 1e3); };
  std::vector<std::string> fingers;
  static constexpr const char* kName[] = {"thumb", "index", "middle", "ring", "pinky"};
  for (int f = 0; f < kNumFingers; ++f) {
    std::vector<std::string> b;
    for (int k = 0; k < NumBones(f); ++k) b.push_back(mm(p.bone_length[f][k]));
    fingers.push_back(absl::StrCat(kName[f], " ", absl::StrJoin(b, "/")));
  }
  res.summary = absl::StrCat(
      "Estimated the ", HandednessName(handedness_), " hand from ", used, " frames (",
      RejectionText(), "; ", outliers, " outlier frames trimmed). Scale: ",
      scale_from_default_
          ? absl::StrCat("kappa_I = ", mm(p.kappa_index),
                         " mm taken from the initial profile, NOT measured (2D fixes the shape, "
                         "not the size: every length scales with it)")
          : absl::StrCat("kappa_I = ", mm(p.kappa_index), " mm as given"),
      ". Palm: kappa_T ", mm(p.kappa_thumb), " mm, kappa_L ", mm(p.kappa_little),
      " mm, lambda ", absl::StrFormat("%.3f", p.lambda), ", rho ", absl::StrFormat("%.3f", p.rho),
      ", T_P angle ", absl::StrFormat("%.1f", p.palm_angle / kDeg), " deg, thumb CMC (",
      mm(p.thumb_cmc.x()), ", ", mm(p.thumb_cmc.y()), ", ", mm(p.thumb_cmc.z()),
      ") mm. Bones (mm): ",
      absl::StrJoin(fingers, ", "), ". ", rounds, " rounds, sum M_n ",
      absl::StrFormat("%.0f -> %.0f", first_cost, best_cost), " px^2, RMS residual ",
      absl::StrFormat("%.2f", rms), " px, length uncertainty +-",
      absl::StrFormat("%.1f", uncertainty_mm), " mm (half-split), ",
      size_fix.applied
          ? absl::StrFormat("noise-bias correction: lengths x %.3f (simulated at %.2f px)",
                            std::exp(-size_fix.log_bias), size_fix.sigma_px)
          : absl::StrCat("no noise-bias correction (", size_fix.why_not, ")"),
      ". Confidence ",
      absl::StrFormat("%.2f", confidence),
      limits.empty() ? "." : absl::StrCat(", limited by: ", absl::StrJoin(limits, "; "), "."),
      doubts);

  if (auto v = res.profile.Validate(); !v.ok()) {
    return absl::InternalError(
        absl::StrCat("calibration produced an invalid profile (a bug): ", v.message()));
  }
  result_ = res;
  have_result_ = true;
  dirty_ = false;
  outliers_ = outliers;
  return res;
}

}  // namespace

absl::StatusOr<std::unique_ptr<Calibrator>> Calibrator::Create(const CameraIntrinsics& camera,
                                                               Handedness handedness,
                                                               const HandProfile& initial,
                                                               const CalibratorOptions& options) {
  if (auto s = camera.Validate(); !s.ok()) return s;
  if (auto s = initial.Validate(); !s.ok()) return s;
  if (!std::isfinite(options.known_kappa_index_m)) {
    return absl::InvalidArgumentError(
        absl::StrCat("known_kappa_index_m: must be finite, got ", options.known_kappa_index_m));
  }
  if (options.max_frames < 2 || options.max_frames > 2000) {
    return absl::InvalidArgumentError("calibrator: max_frames must be in [2, 2000]");
  }
  if (options.min_frames < 1 || options.min_frames > options.max_frames) {
    return absl::InvalidArgumentError("calibrator: min_frames must be in [1, max_frames]");
  }
  if (!(options.min_confidence >= 0 && options.min_confidence <= 1)) {
    return absl::InvalidArgumentError("calibrator: min_confidence must be in [0, 1]");
  }
  if (options.max_rounds < 1 || options.max_rounds > 100) {
    return absl::InvalidArgumentError("calibrator: max_rounds must be in [1, 100]");
  }
  // The start: the initial shape, scaled so kappa_I is the known length.
  HandProfile start = initial;
  start.handedness = Handedness::kRight;
  bool scale_from_default = true;
  if (options.known_kappa_index_m > 0) {
    const double k = options.known_kappa_index_m / initial.kappa_index;
    start.kappa_thumb *= k;
    start.kappa_index *= k;
    start.kappa_little *= k;
    for (auto& f : start.bone_length) {
      for (double& b : f) b *= k;
    }
    start.thumb_cmc *= k;
    start.middle_mcp_offset *= k;
    start.ring_mcp_offset *= k;
    scale_from_default = false;
    if (absl::Status s = start.Validate(); !s.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("known_kappa_index_m: ", options.known_kappa_index_m,
                       " m scales the start profile beyond its bounds: ", s.message()));
    }
  }
  auto lifter = Lifter::Create(std::make_shared<const HandProfile>(start), CalibrationLiftOptions());
  if (!lifter.ok()) return lifter.status();
  return std::unique_ptr<Calibrator>(new CalibratorImpl(camera, handedness, std::move(start),
                                                        options, scale_from_default,
                                                        *std::move(lifter)));
}

absl::StatusOr<CalibrationResult> CalibrateFrom2D(absl::Span<const Keypoints2D> frames,
                                                  const CameraIntrinsics& camera,
                                                  Handedness handedness,
                                                  const HandProfile& initial,
                                                  const CalibratorOptions& options) {
  auto cal = Calibrator::Create(camera, handedness, initial, options);
  if (!cal.ok()) return cal.status();
  for (size_t i = 0; i < frames.size(); ++i) {
    if (auto s = (*cal)->AddFrame(frames[i]); !s.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("frame ", i, ": ", s.message()));
    }
  }
  return (*cal)->Solve();
}

}  // namespace handlift
