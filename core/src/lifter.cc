// Fast Lifting, Algorithm 1 of the paper, organised as the paper's algebra
// suggests (§2.4): the palm triangle T_P is a rigid body and is lifted
// first (its pose is what the 2D of o, x2..x5 determine); the thumb MCP then
// lies on a sphere of radius kappa_T about o, cut by its ray; each finger's
// tip then lies on its ray and, through the plane embedding, on the finger's
// lookup table. Every step minimises the reprojection error of the joints it
// owns, so the skeleton fit (Algorithm 1 steps 5-11) and the perspective
// constraint (step 13) are satisfied together rather than by alternating
// projections: Gauss-Newton is the iteration, capped by max_iterations.
#include "handlift/core/lifter.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <tuple>
#include <vector>

#include <Eigen/LU>
#include <Eigen/SVD>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "lift_internal.h"

namespace handlift {
namespace internal {

Chain MakeChain(const HandProfile& profile, const PalmShape& palm, const HandTables& tables, int f,
                const Eigen::Matrix3d& rotation, const Eigen::Vector3d& wrist,
                const Eigen::Vector3d& thumb_dir_in_hand) {
  Chain c;
  c.finger = f;
  c.num_bones = NumBones(f);
  c.bones = profile.bone_length[f].data();
  c.length = profile.FingerLength(f);
  c.table = tables.finger[f].get();
  Eigen::Vector3d rest, normal;
  FingerRestFrameInHand(profile, palm, f, thumb_dir_in_hand, &rest, &normal);
  const Eigen::Vector3d base_in_hand =
      f == kThumb ? Eigen::Vector3d(palm.cmc + profile.kappa_thumb * thumb_dir_in_hand)
                  : palm.points[f];
  c.base = rotation * base_in_hand + wrist;
  c.rest = rotation * rest;
  c.normal = rotation * normal;
  for (int k = 0; k < 3; ++k) {
    c.theta_min[k] = profile.limits.theta_min[f][k];
    c.theta_max[k] = profile.limits.theta_max[f][k];
  }
  c.gamma_min = profile.limits.gamma_min;
  c.gamma_max = profile.limits.gamma_max;
  return c;
}

}  // namespace internal

namespace {

using internal::Chain;
using internal::ExpSO3;
using internal::Skew;

constexpr double kMinDepth = 1e-3;
constexpr int kPalmJoints[5] = {kWrist, kIndexMcp, kMiddleMcp, kRingMcp, kPinkyMcp};

// Whether every joint is in front of the camera (z > kMinDepth), as every
// lifted result must be.
bool AllInFront(const Joints3& q) {
  // A min without branches (a NaN depth fails the test only if it is
  // q[0]'s; a finite pose has none): this runs on every accepted step.
  double nearest = q[0].z();
  for (int j = 1; j < kNumJoints; ++j) nearest = std::min(nearest, q[j].z());
  return nearest > kMinDepth;
}

struct Observations {
  std::array<Eigen::Vector2d, kNumJoints> px;
  std::array<Eigen::Vector3d, kNumJoints> ray;  // unit
  std::array<double, kNumJoints> w;
  JointMask mask = 0;
  bool Has(int j) const { return (mask >> j) & 1u; }
};

// The larger side of the box around the palm's keypoints (the wrist and
// the four MCPs), pixels.
double PalmSpanPx(const Observations& obs) {
  Eigen::Vector2d lo = obs.px[kWrist], hi = obs.px[kWrist];
  for (int j : kPalmJoints) {
    lo = lo.cwiseMin(obs.px[j]);
    hi = hi.cwiseMax(obs.px[j]);
  }
  return (hi - lo).maxCoeff();
}

struct Projector {
  double fx, fy, cx, cy;
  Eigen::Vector2d Residual(const Eigen::Vector3d& q, const Eigen::Vector2d& px) const {
    const double inv_z = 1.0 / std::max(q.z(), kMinDepth);
    return {fx * q.x() * inv_z + cx - px.x(), fy * q.y() * inv_z + cy - px.y()};
  }
  Eigen::Matrix<double, 2, 3> Jacobian(const Eigen::Vector3d& q) const {
    const double inv_z = 1.0 / std::max(q.z(), kMinDepth);
    Eigen::Matrix<double, 2, 3> j;
    j << fx * inv_z, 0, -fx * q.x() * inv_z * inv_z, 0, fy * inv_z, -fy * q.y() * inv_z * inv_z;
    return j;
  }
  // Both, with the one division they share.
  void ResidualAndJacobian(const Eigen::Vector3d& q, const Eigen::Vector2d& px,
                           Eigen::Vector2d* residual, Eigen::Matrix<double, 2, 3>* jacobian) const {
    const double inv_z = 1.0 / std::max(q.z(), kMinDepth);
    const double u = q.x() * inv_z, v = q.y() * inv_z;
    *residual = {fx * u + cx - px.x(), fy * v + cy - px.y()};
    *jacobian << fx * inv_z, 0, -fx * u * inv_z, 0, fy * inv_z, -fy * v * inv_z;
  }
};

// Observation model of the chain solver for 2D keypoints (pixels).
struct ImageModel {
  static constexpr int kDim = 2;
  const Observations* obs;
  const Projector* proj;
  bool use_all;
  bool Uses(int joint, bool is_tip) const {
    return obs->Has(joint) && (is_tip || use_all);
  }
  double Weight(int joint) const { return obs->w[joint]; }
  Eigen::Vector2d Residual(int joint, const Eigen::Vector3d& q) const {
    return proj->Residual(q, obs->px[joint]);
  }
  Eigen::Matrix<double, 2, 3> Jacobian(int, const Eigen::Vector3d& q) const {
    return proj->Jacobian(q);
  }
};

struct PalmSolution {
  Eigen::Matrix3d rotation;
  Eigen::Vector3d wrist;
  double cost = std::numeric_limits<double>::infinity();
  int iterations = 0;
};

struct ChainSolution {
  double gamma = 0;
  std::array<double, 3> theta{0, 0, 0};
  double cost = 0;     // reprojection + prior
  double reproj = 0;   // weighted squared pixels
  int used = 0;        // observed joints
};

struct HandSolution {
  HandPose pose;
  double cost = std::numeric_limits<double>::infinity();
  double reproj = 0;
  int used = 0;
  int iterations = 0;
  uint32_t flags = 0;
  // ForwardKinematics of `pose`, left by the joint refinement, which every
  // solution Track() or Solve() returns has been through (recomputing them
  // was a sixth of a tracked lift).
  Joints3 joints;
};

class FrameSolver {
 public:
  FrameSolver(const HandProfile& profile, const PalmShape& palm, const HandTables& tables,
              const LiftOptions& options, const Projector& proj, const Observations& obs,
              const HandPose* previous, const Joints3* previous_joints)
      : profile_(profile),
        palm_(palm),
        tables_(tables),
        options_(options),
        proj_(proj),
        obs_(obs),
        previous_(previous),
        previous_joints_(previous_joints),
        model_{&obs, &proj, options.use_all_joints},
        prior_w_(options.prior_px * options.prior_px),
        fit_mask_(obs.mask & (options.use_all_joints ? kAllJointsMask : RequiredJointsMask())) {
    palm_centroid_.setZero();
    for (const Eigen::Vector3d& p : palm_.points) palm_centroid_ += p / 5.0;
  }

  HandSolution Solve() {
    std::vector<PalmSolution> candidates;
    auto add = [&](const PalmSolution& s) {
      if (!std::isfinite(s.cost)) return;
      for (const PalmSolution& c : candidates) {
        if (SamePalm(c, s)) return;
      }
      candidates.push_back(s);
    };
    // With the tilt prior, the first pass only finds the candidates and the
    // noise level, and the refit below converges them: a looser tolerance
    // there saves iterations without changing the result.
    const double first_tolerance = options_.tilt_prior > 0
                                       ? std::max(options_.tolerance_px, kFirstPassTolerancePx)
                                       : options_.tolerance_px;
    if (previous_ != nullptr) {
      add(RefinePalm(previous_->hand_rotation, previous_->wrist, options_.max_iterations,
                     first_tolerance));
    }
    Eigen::Matrix3d r[2];
    Eigen::Vector3d o[2];
    const int n = WeakPerspectiveInit(r, o);
    for (int i = 0; i < n; ++i) {
      // In a sequence, the previous frame's palm, refined, is usually where
      // one of the two scaled-orthographic starts would converge too (the
      // duplicate is dropped by add()); that start is not refined again.
      if (previous_ != nullptr && !candidates.empty() &&
          internal::RotationDistance(candidates[0].rotation, r[i]) < kSameBasinRad) {
        continue;
      }
      add(RefinePalm(r[i], o[i], options_.max_iterations, first_tolerance));
    }
    // The palm's residual tells the noise level (its 2n - 6 degrees of
    // freedom). The priors are weighed by it, as MAP weights are: exact input
    // is barely biased, noisy input is steadied. The palms are refit with
    // the tilt prior.
    if (!candidates.empty()) {
      double best_palm = std::numeric_limits<double>::infinity();
      for (const PalmSolution& c : candidates) best_palm = std::min(best_palm, c.cost);
      SetNoiseWeights(best_palm);
      if (tilt_w_ > 0) {
        std::vector<PalmSolution> refit;
        refit.swap(candidates);
        for (const PalmSolution& c : refit) {
          PalmSolution again = RefinePalm(c.rotation, c.wrist, 4, options_.tolerance_px);
          again.iterations += c.iterations;
          add(again);
        }
      }
    }

    // A candidate's total is its palm's cost plus non-negative chain costs,
    // so the palm alone bounds it from below: taken best bound first, a
    // candidate whose bound does not beat the best total cannot win, and
    // its chains are solved only if the flip test needs its cost (exact).
    struct Bounded {
      const PalmSolution* palm;
      double temporal;
      double bound;
    };
    std::vector<Bounded> order;
    order.reserve(candidates.size());
    for (const PalmSolution& palm : candidates) {
      double temporal = 0;
      if (previous_ != nullptr) {
        const double d = internal::RotationDistance(previous_->hand_rotation, palm.rotation);
        temporal = kTemporalPxPerRad * kTemporalPxPerRad * d * d;
      }
      order.push_back({&palm, temporal, palm.cost + temporal});
    }
    std::stable_sort(order.begin(), order.end(),
                     [](const Bounded& a, const Bounded& b) { return a.bound < b.bound; });
    HandSolution best;
    double best_total = std::numeric_limits<double>::infinity();
    double runner_up_reproj = std::numeric_limits<double>::infinity();
    std::vector<const PalmSolution*> unsolved;
    for (const Bounded& cand : order) {
      if (cand.bound >= best_total) {
        unsolved.push_back(cand.palm);
        continue;
      }
      HandSolution s = SolveRest(*cand.palm);
      const double total = s.cost + cand.temporal;
      if (total < best_total) {
        runner_up_reproj = std::min(runner_up_reproj, best.cost);
        best_total = total;
        best = s;
      } else {
        runner_up_reproj = std::min(runner_up_reproj, s.cost);
      }
    }
    // Only the chosen decomposition is refined jointly: the candidates
    // differ by whole mirror flips, which the decomposed costs already tell
    // apart, and the joint step is the expensive one.
    if (std::isfinite(best.cost)) RefineJointly(&best);
    const double flip_below = FlipBelow(best);
    for (const PalmSolution* palm : unsolved) {
      if (runner_up_reproj >= flip_below && palm->cost < flip_below) {
        runner_up_reproj = std::min(runner_up_reproj, SolveRest(*palm).cost);
      }
    }
    if (std::isfinite(runner_up_reproj) && runner_up_reproj < flip_below) {
      best.flags |= kPalmFlipAmbiguous;
    }
    AddPalmFlags(best);
    if (previous_ != nullptr && (best.flags & kAmbiguityMask) != 0) {
      best.flags |= kResolvedFromPrevious;
    }
    return best;
  }

  // Tracking (LiftOptions::track): the previous frame's pose, every joint
  // (palm included) refined together from it, is the answer when it
  // fits this frame as well as the stream's noise allows: every finger's
  // and the palm's RMS re-projection within track_gate_sigmas times
  // `stream_noise_px`. That is the noise a search estimated on a recent
  // frame, not this frame's own estimate: a pose refined into a wrong basin
  // has a large residual, which would pass for noise and widen its own
  // gate. Otherwise (the hand jumped, a finger flicked into another basin)
  // false, and the full search has to run. The search's candidates are
  // mirror flips and table basins of which, at 60 Hz, the previous frame's
  // is almost always the one the search would pick: its temporal cost
  // favours it (Solve()).
  bool Track(double stream_noise_px, HandSolution* out) {
    // Solve() after a refused track must start as it would have: from the
    // priors' initial weights, not this frame's (its first palm pass runs
    // without the tilt prior).
    const double prior_w = prior_w_, tilt_w = tilt_w_;
    if (TrackOrFalse(stream_noise_px, out)) return true;
    prior_w_ = prior_w;
    tilt_w_ = tilt_w;
    noise_px_ = 0;
    return false;
  }

  // The frame's pixel noise estimated by the last Solve() or Track().
  double noise_px() const { return noise_px_; }

 private:
  bool TrackOrFalse(double stream_noise_px, HandSolution* out) {
    // No palm pass first: the joint refinement moves R_hand and the wrist
    // with everything else, and from the previous pose it converges to the
    // same basin. (Refitting the palm first cost a third of a tracked lift,
    // and on noisy STB sequences was less accurate unaligned: a palm fitted
    // to its 6 points alone follows their noise, docs/accuracy.md.) The
    // priors are weighed by the stream's noise instead of the palm's
    // residual.
    SetNoiseWeightsFromSigma(std::clamp(stream_noise_px, kMinNoisePx, kMaxNoisePx));
    HandSolution s;
    s.pose = *previous_;
    RefineJointly(&s, /*from_previous=*/true);
    if (!std::isfinite(s.cost) || !AllInFront(s.joints)) return false;
    // The gate, per group of joints: the palm's (wrist, MCPs, thumb CMC)
    // and each finger's own.
    const Joints3& q = s.joints;  // RefineJointly's
    double sum[kNumFingers + 1] = {0, 0, 0, 0, 0, 0};
    int count[kNumFingers + 1] = {0, 0, 0, 0, 0, 0};
    for (int j = 0; j < kNumJoints; ++j) {
      if (!JointInFit(j)) continue;
      // A finger's MCP is the palm's, the thumb's is its chain's.
      const int finger = FingerOfJoint(j);
      const bool own = finger == kThumb || (finger > kThumb && j != BaseJoint(finger));
      const int group = own ? finger : kNumFingers;
      sum[group] += obs_.w[j] * proj_.Residual(q[j], obs_.px[j]).squaredNorm();
      ++count[group];
    }
    const double gate =
        options_.track_gate_sigmas * std::clamp(stream_noise_px, kMinNoisePx, kMaxNoisePx);
    for (int g = 0; g <= kNumFingers; ++g) {
      if (count[g] > 0 && sum[g] > gate * gate * count[g]) return false;
    }
    const Eigen::Vector3d thumb_dir = ThumbDirection(palm_, s.pose.thumb_tau, s.pose.thumb_spread);
    for (int f = 0; f < kNumFingers; ++f) {
      FlagChain(internal::MakeChain(profile_, palm_, tables_, f, s.pose.hand_rotation, s.pose.wrist,
                                    thumb_dir),
                s.pose, &s.flags);
    }
    AddPalmFlags(s);
    // The palm's mirror pose, tested as the search tests it (Solve()):
    // both scaled-orthographic starts refined in the search's two passes
    // (without the tilt prior, then with it); if they are two poses, the
    // one nearer the tracked palm is its own, and the other is screened by
    // its palm cost, a lower bound of its total, before it is solved whole.
    if (options_.track_tests_palm_flip) {
      Eigen::Matrix3d r[2];
      Eigen::Vector3d o[2];
      PalmSolution palms[2];
      const int n = WeakPerspectiveInit(r, o);
      const double tilt_w = tilt_w_;
      for (int i = 0; i < n; ++i) {
        tilt_w_ = 0;
        const PalmSolution first =
            RefinePalm(r[i], o[i], options_.max_iterations,
                       std::max(options_.tolerance_px, kFirstPassTolerancePx));
        tilt_w_ = tilt_w;
        if (std::isfinite(first.cost)) {
          palms[i] = RefinePalm(first.rotation, first.wrist, 4, options_.tolerance_px);
        }
      }
      if (n == 2 && std::isfinite(palms[0].cost) && std::isfinite(palms[1].cost) &&
          !SamePalm(palms[0], palms[1])) {
        const Eigen::Matrix3d& tracked = s.pose.hand_rotation;
        const PalmSolution& mirror = internal::RotationDistance(tracked, palms[0].rotation) <
                                             internal::RotationDistance(tracked, palms[1].rotation)
                                         ? palms[1]
                                         : palms[0];
        const double flip_below = FlipBelow(s);
        if (mirror.cost < flip_below && SolveRest(mirror).cost < flip_below) {
          s.flags |= kPalmFlipAmbiguous;
        }
      }
    }
    // The thumb MCP's two sphere cuts, tested as the search tests them but
    // from the tracked palm pose (~1 % of a tracked lift).
    {
      PalmSolution palm_pose;
      palm_pose.rotation = s.pose.hand_rotation;
      palm_pose.wrist = s.pose.wrist;
      double tau[2], spread[2];
      bool ambiguous = false;
      ThumbCandidates(palm_pose, tau, spread, &ambiguous);
      if (ambiguous) s.flags |= kThumbMcpAmbiguous;
    }
    // The previous pose chose the basin, so whatever is ambiguous in this
    // frame was resolved from it.
    if ((s.flags & kAmbiguityMask) != 0) s.flags |= kResolvedFromPrevious;
    s.flags |= kTracked;
    *out = s;
    return true;
  }

  static constexpr double kTemporalPxPerRad = 5.0;
  static constexpr double kFirstPassTolerancePx = 0.05;
  static constexpr double kSameBasinRad = 0.25;
  // Noise estimates are kept within these (pixels): the floor keeps the
  // priors as tie-breakers where the data say nothing at all.
  static constexpr double kMinNoisePx = 0.1;
  static constexpr double kMaxNoisePx = 10.0;
  // The joint refinement's parameters: omega(3) t(3) tau spread, then
  // (gamma, theta_1..3) per finger from ChainParams(f); the thumb's fourth
  // slot is unused, so every chain block is 4 x 4.
  static constexpr int kJointParams = 28;
  static constexpr int kHandParams = 8;
  static constexpr int kTauParam = 6, kSpreadParam = 7;
  static constexpr int ChainParams(int f) { return kHandParams + 4 * f; }
  static constexpr uint32_t kAmbiguityMask = 0xffffu;

  // The palm's residual (its cost without the tilt prior) tells the
  // frame's pixel noise, by its 2n - 6 degrees of freedom; the priors are
  // weighed by it. Returns the noise estimate, pixels.
  double SetNoiseWeights(double palm_cost) {
    const Eigen::Vector3d* pts[6];
    int joints[6];
    const int dof = 2 * PalmPoints(pts, joints) - 6;
    return SetNoiseWeightsFromSigma(
        std::clamp(std::sqrt(palm_cost / dof), kMinNoisePx, kMaxNoisePx));
  }
  double SetNoiseWeightsFromSigma(double sigma) {
    prior_w_ = std::pow(options_.prior_px * sigma, 2);
    tilt_w_ = options_.tilt_prior * sigma;
    noise_px_ = sigma;
    return sigma;
  }

  // The cost below which another palm's solution ties with `best`'s, so
  // that the palm's mirror flip is ambiguous: LiftOptions::flip_ratio times
  // its cost, plus a quarter px^2 per joint used, which lets two near-exact
  // fits tie. The search's test and the tracked frames' (track_tests_palm_flip).
  double FlipBelow(const HandSolution& best) const {
    return options_.flip_ratio * best.cost + best.used * 0.25;
  }

  // Whether two palm fits are one pose (the search's duplicate test).
  static bool SamePalm(const PalmSolution& a, const PalmSolution& b) {
    return internal::RotationDistance(a.rotation, b.rotation) < 0.05 &&
           (a.wrist - b.wrist).norm() < 0.005;
  }

  // Scaled-orthographic pose of the planar palm: the two mirror solutions
  // of a planar shape seen from afar. Returns how many it produced.
  int WeakPerspectiveInit(Eigen::Matrix3d* r, Eigen::Vector3d* o) const {
    Eigen::Vector2d pbar = Eigen::Vector2d::Zero(), mbar = Eigen::Vector2d::Zero();
    double wsum = 0;
    Eigen::Vector2d m[5];
    for (int i = 0; i < 5; ++i) {
      const int j = kPalmJoints[i];
      m[i] = obs_.ray[j].head<2>() / obs_.ray[j].z();
      pbar += obs_.w[j] * palm_.points[i].head<2>();
      mbar += obs_.w[j] * m[i];
      wsum += obs_.w[j];
    }
    pbar /= wsum;
    mbar /= wsum;
    Eigen::Matrix2d spp = Eigen::Matrix2d::Zero(), smp = Eigen::Matrix2d::Zero();
    for (int i = 0; i < 5; ++i) {
      const double w = obs_.w[kPalmJoints[i]];
      const Eigen::Vector2d dp = palm_.points[i].head<2>() - pbar;
      const Eigen::Vector2d dm = m[i] - mbar;
      spp += w * dp * dp.transpose();
      smp += w * dm * dp.transpose();
    }
    if (std::abs(spp.determinant()) < 1e-18) return 0;
    const Eigen::Matrix2d a = smp * spp.inverse();
    const Eigen::Vector2d c1 = a.col(0), c2 = a.col(1);
    const double s = c1.squaredNorm() + c2.squaredNorm();
    const double d = c1.squaredNorm() * c2.squaredNorm() - std::pow(c1.dot(c2), 2);
    if (!(s > 0)) return 0;
    const double k = 2.0 / (s + std::sqrt(std::max(0.0, s * s - 4 * d)));  // z0^2
    const double z0 = std::sqrt(k);
    const double r1z = std::sqrt(std::max(0.0, 1 - k * c1.squaredNorm()));
    double r2z = std::sqrt(std::max(0.0, 1 - k * c2.squaredNorm()));
    if (c1.dot(c2) * r1z > 0) r2z = -r2z;
    for (int sol = 0; sol < 2; ++sol) {
      const double sign = sol == 0 ? 1.0 : -1.0;
      Eigen::Vector3d e1(c1.x() * z0, c1.y() * z0, sign * r1z);
      Eigen::Vector3d e2(c2.x() * z0, c2.y() * z0, sign * r2z);
      e1.normalize();
      e2 = (e2 - e2.dot(e1) * e1).normalized();
      r[sol].col(0) = e1;
      r[sol].col(1) = e2;
      r[sol].col(2) = e1.cross(e2);
      const Eigen::Vector3d centre = z0 * Eigen::Vector3d(mbar.x(), mbar.y(), 1.0);
      o[sol] = centre - r[sol] * Eigen::Vector3d(pbar.x(), pbar.y(), 0.0);
    }
    return 2;
  }

  // The rigid palm: o, x2..x5 and, when observed, the thumb CMC (T_T's
  // apex, rigid with T_P).
  int PalmPoints(const Eigen::Vector3d** pts, int* joints) const {
    int n = 0;
    for (int i = 0; i < 5; ++i) {
      pts[n] = &palm_.points[i];
      joints[n++] = kPalmJoints[i];
    }
    if (UseJoint(kThumbCmc)) {
      pts[n] = &palm_.cmc;
      joints[n++] = kThumbCmc;
    }
    return n;
  }

  double PalmCost(const Eigen::Matrix3d& r, const Eigen::Vector3d& o) const {
    const Eigen::Vector3d* pts[6];
    int joints[6];
    const int n = PalmPoints(pts, joints);
    double cost = 0;
    for (int i = 0; i < n; ++i) {
      cost += obs_.w[joints[i]] * proj_.Residual(r * *pts[i] + o, obs_.px[joints[i]]).squaredNorm();
    }
    return cost + TiltResidual(r, o).squaredNorm();
  }

  // The least-tilt prior's residual: tilt_prior_px times the part of the
  // palm normal across the viewing ray of the palm's centre.
  Eigen::Vector3d TiltResidual(const Eigen::Matrix3d& r, const Eigen::Vector3d& o) const {
    if (tilt_w_ <= 0) return Eigen::Vector3d::Zero();
    const Eigen::Vector3d c = (r * palm_centroid_ + o).normalized();
    const Eigen::Vector3d n = r.col(2);
    return tilt_w_ * (n - n.dot(c) * c);
  }
  // d TiltResidual / d omega (the viewing ray's own motion neglected).
  Eigen::Matrix3d TiltJacobian(const Eigen::Matrix3d& r, const Eigen::Vector3d& o) const {
    const Eigen::Vector3d c = (r * palm_centroid_ + o).normalized();
    return -tilt_w_ * (Eigen::Matrix3d::Identity() - c * c.transpose()) * Skew(r.col(2));
  }

  // Levenberg-Marquardt on the 6-dof rigid palm.
  PalmSolution RefinePalm(Eigen::Matrix3d r, Eigen::Vector3d o, int max_iterations,
                          double tolerance_px) const {
    PalmSolution s;
    if (!r.allFinite() || !o.allFinite() || o.z() <= kMinDepth) return s;
    double cost = PalmCost(r, o);
    double mu = 1e-3;
    int it = 0;
    for (; it < max_iterations; ++it) {
      Eigen::Matrix<double, 6, 6> h = Eigen::Matrix<double, 6, 6>::Zero();
      Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
      const Eigen::Vector3d* pts[6];
      int joints[6];
      const int np = PalmPoints(pts, joints);
      for (int i = 0; i < np; ++i) {
        const int jn = joints[i];
        const Eigen::Vector3d rp = r * *pts[i];
        const Eigen::Vector3d q = rp + o;
        Eigen::Vector2d res;
        Eigen::Matrix<double, 2, 3> jq;
        proj_.ResidualAndJacobian(q, obs_.px[jn], &res, &jq);
        Eigen::Matrix<double, 2, 6> j;
        j.leftCols<3>() = -jq * Skew(rp);
        j.rightCols<3>() = jq;
        h.noalias() += obs_.w[jn] * j.transpose() * j;
        g.noalias() += obs_.w[jn] * j.transpose() * res;
      }
      if (tilt_w_ > 0) {
        const Eigen::Matrix3d jt = TiltJacobian(r, o);
        h.topLeftCorner<3, 3>() += jt.transpose() * jt;
        g.head<3>() += jt.transpose() * TiltResidual(r, o);
      }
      bool accepted = false;
      Eigen::Matrix<double, 6, 1> step = Eigen::Matrix<double, 6, 1>::Zero();
      for (int tries = 0; tries < 6 && !accepted; ++tries) {
        Eigen::Matrix<double, 6, 6> hd = h;
        for (int k = 0; k < 6; ++k) hd(k, k) += mu * (h(k, k) + 1e-9);
        internal::SmallCholesky<6> chol;
        if (!chol.Factor(hd)) {
          mu *= 10;
          continue;
        }
        step = -chol.Solve(g);
        const Eigen::Matrix3d r2 = ExpSO3(step.head<3>()) * r;
        const Eigen::Vector3d o2 = o + step.tail<3>();
        const double c2 = o2.z() > kMinDepth ? PalmCost(r2, o2) : std::numeric_limits<double>::infinity();
        if (c2 <= cost) {
          r = r2;
          o = o2;
          cost = c2;
          mu = std::max(1e-7, mu * 0.3);
          accepted = true;
        } else {
          mu *= 10;
        }
      }
      // Stop once the update moves the palm by less than the tolerance in
      // the image (rotation times the palm size, translation over depth).
      const double move_px = proj_.fx * (step.head<3>().norm() * profile_.kappa_index +
                                         step.tail<3>().norm()) / std::max(o.z(), kMinDepth);
      if (!accepted || move_px < tolerance_px) {
        ++it;
        break;
      }
    }
    // Re-orthonormalise against drift.
    r = Eigen::Quaterniond(r).normalized().toRotationMatrix();
    s.rotation = r;
    s.wrist = o;
    s.cost = PalmCost(r, o);
    s.iterations = it;
    return s;
  }

  // Thumb MCP: cost of a thumb direction (hand frame).
  double ThumbCost(const PalmSolution& palm, double tau, double spread,
                   bool with_prior = true) const {
    const Eigen::Vector3d dir = ThumbDirection(palm_, tau, spread);
    const Eigen::Vector3d x1 =
        palm.rotation * (palm_.cmc + profile_.kappa_thumb * dir) + palm.wrist;
    const double cost = obs_.w[kThumbMcp] * proj_.Residual(x1, obs_.px[kThumbMcp]).squaredNorm();
    if (!with_prior) return cost;
    const double tau0 = previous_ ? previous_->thumb_tau : profile_.thumb_rest_tau;
    const double spread0 = previous_ ? previous_->thumb_spread : profile_.thumb_rest_spread;
    const double pw = options_.prior_px * options_.prior_px;
    return cost + pw * ((tau - tau0) * (tau - tau0) + (spread - spread0) * (spread - spread0));
  }

  bool UseJoint(int j) const { return options_.use_all_joints && obs_.Has(j); }

  void ClampThumb(double* tau, double* spread) const {
    *tau = std::clamp(*tau, profile_.limits.tau_min, profile_.limits.tau_max);
    *spread = std::clamp(*spread, profile_.limits.thumb_spread_min, profile_.limits.thumb_spread_max);
  }

  // The thumb candidates: the two cuts of the MCP ray with the sphere of
  // radius kappa_T around T_T's apex (or the nearest point if it misses);
  // each is exact for the MCP, so no further refinement is needed.
  int ThumbCandidates(const PalmSolution& palm, double tau[2], double spread[2], bool* ambiguous) const {
    const Eigen::Vector3d& d = obs_.ray[kThumbMcp];
    const Eigen::Vector3d o = palm.rotation * palm_.cmc + palm.wrist;
    const double dotp = d.dot(o);
    const double disc = dotp * dotp - o.squaredNorm() + profile_.kappa_thumb * profile_.kappa_thumb;
    double s[2];
    int n = 0;
    if (disc > 0) {
      const double r = std::sqrt(disc);
      s[n++] = dotp - r;
      s[n++] = dotp + r;
    } else {
      s[n++] = dotp;
    }
    int feasible = 0, m = 0;
    for (int i = 0; i < n; ++i) {
      if (s[i] <= kMinDepth) continue;
      const Eigen::Vector3d dir_cam = (s[i] * d - o).normalized();
      double t, sp;
      ThumbAnglesFromDirection(palm_, palm.rotation.transpose() * dir_cam, &t, &sp);
      const double t0 = t, s0 = sp;
      ClampThumb(&t, &sp);
      if (std::abs(t - t0) < 1e-9 && std::abs(sp - s0) < 1e-9) ++feasible;
      tau[m] = t;
      spread[m] = sp;
      ++m;
    }
    if (m == 0) {  // ray behind the camera: fall back to the rest pose
      tau[0] = profile_.thumb_rest_tau;
      spread[0] = profile_.thumb_rest_spread;
      ClampThumb(&tau[0], &spread[0]);
      m = 1;
    }
    *ambiguous = feasible == 2 && n == 2 && (s[1] - s[0]) > 0.005;
    return m;
  }

  // ---- finger chains ----

  // Whether the chain's only observed joint (in the fit) is its tip.
  bool TipOnly(const Chain& c) const {
    for (int k = 1; k < c.num_bones; ++k) {
      if (UseJoint(ChainJoint(c.finger, k))) return false;
    }
    return true;
  }

  // Tip-ray search: the depth of the tip along its ray decides the plane
  // angle and the plane point, whose LUT pose is scored. Returns the best
  // sample's angles.
  void SearchTipDepth(const Chain& c, const double* center, double* gamma, double* theta) const {
    const int tip = TipJoint(c.finger);
    const Eigen::Vector3d& d = obs_.ray[tip];
    const double s0 = d.dot(c.base);
    const double h2 = c.length * c.length - (c.base.squaredNorm() - s0 * s0);
    constexpr int kSamples = 14;
    int count = 1;
    double lo = s0, step = 0;
    if (h2 > 0) {
      const double h = std::sqrt(h2);
      lo = std::max(kMinDepth, s0 - h);
      step = (s0 + h - lo) / (kSamples - 1);
      count = kSamples;
    }
    // Only the tip is scored when the intermediate joints are not observed:
    // the table's stored tip then saves the chain's trigonometry.
    const bool tip_only = TipOnly(c);
    const Eigen::Vector3d side = c.normal.cross(c.rest);
    // The plane-angle limits as directions: most samples along a ray fall
    // outside them, and the clamped ones need no trigonometry.
    const double inv_length = 1.0 / c.length;
    const internal::SinCos lo_dir = internal::FastSinCos(c.gamma_min);
    const internal::SinCos hi_dir = internal::FastSinCos(c.gamma_max);
    // First every sample's plane point, its table cell announced to the
    // cache (a server's tables, one set per user, are mostly not in it),
    // then the lookups and scores.
    struct Sample {
      double gamma, cx, sy, a, b;
    };
    Sample samples[kSamples];
    for (int i = 0; i < count; ++i) {
      const Eigen::Vector3d q = (lo + i * step) * d;
      const Eigen::Vector3d e = q - c.base;
      const double b = e.dot(c.normal);
      const double x = e.dot(c.rest), y = e.dot(side);
      // Plane angle psi, folded into [-pi/2, pi/2] with a signed a, as the
      // direction (cx, sy); limits (within (-pi/2, pi/2]) compared by the
      // sign of a cross product.
      double r = std::sqrt(x * x + y * y);
      double cx = r > 0 ? x / r : 1.0, sy = r > 0 ? y / r : 0.0;
      if (cx < 0) {
        cx = -cx;
        sy = -sy;
        r = -r;
      }
      double g, a = r;
      if (sy * lo_dir.cos - cx * lo_dir.sin < 0) {
        g = c.gamma_min;
        cx = lo_dir.cos;
        sy = lo_dir.sin;
        a = x * cx + y * sy;
      } else if (sy * hi_dir.cos - cx * hi_dir.sin > 0) {
        g = c.gamma_max;
        cx = hi_dir.cos;
        sy = hi_dir.sin;
        a = x * cx + y * sy;
      } else {
        g = std::atan2(sy, cx);
      }
      samples[i] = {g, cx, sy, a * inv_length, b * inv_length};
      c.table->Prefetch(samples[i].a, samples[i].b);
    }
    double best = std::numeric_limits<double>::infinity();
    for (int i = 0; i < count; ++i) {
      const Sample& sm = samples[i];
      double th[3], ta, tb;
      double cost;
      const Eigen::Vector3d v = sm.cx * c.rest + sm.sy * side;
      if (tip_only) {
        c.table->LookupWithTip(sm.a, sm.b, th, &ta, &tb);
        const Eigen::Vector3d tip3 = c.base + c.length * (ta * v + tb * c.normal);
        cost = obs_.w[tip] * proj_.Residual(tip3, obs_.px[tip]).squaredNorm();
      } else {
        c.table->Lookup(sm.a, sm.b, th);
        cost = internal::ChainReprojAlong(c, model_, v, th, nullptr);
      }
      cost += internal::ChainPrior(c, prior_w_, sm.gamma, th, center);
      if (cost < best) {
        best = cost;
        *gamma = sm.gamma;
        for (int k = 0; k < c.num_bones; ++k) theta[k] = th[k];
      }
    }
  }

  ChainSolution SolveChain(const Chain& c, int f) const {
    // Prior centre: the previous frame's angles in a sequence (temporal
    // coherence resolves the depth ambiguity of a tip ray), else the
    // straight finger (the paper's least-l1 choice).
    double center[4];
    PriorCenter(f, center);
    ChainSolution s;
    // A chain seen only at its tip is not refined here: the sampled tip
    // already fits its one point, and the joint refinement of the winning
    // palm candidate polishes every chain (refining here cost a fifth of an
    // 11-keypoint lift and changed the AUC on STB by less than 0.003). With
    // middle joints observed the table's pose is not their best fit; the
    // thumb's is refined, since its two MCP candidates are told apart by
    // it, the other fingers' by default only jointly, which does better
    // than refining them against a palm it then moves
    // (LiftOptions::refine_finger_chains).
    SearchTipDepth(c, center, &s.gamma, s.theta.data());
    if (options_.chain_iterations > 0 && !TipOnly(c) &&
        (f == kThumb || options_.refine_finger_chains)) {
      internal::RefineChain(c, model_, prior_w_, center, &s.gamma, s.theta.data(),
                            options_.chain_iterations);
    }
    s.reproj = internal::ChainReproj(c, model_, s.gamma, s.theta.data(), &s.used);
    s.cost = s.reproj + internal::ChainPrior(c, prior_w_, s.gamma, s.theta.data(), center);
    return s;
  }

  // Prior centre of finger f's (gamma, theta): the previous frame's angles in
  // a sequence (temporal coherence resolves the depth ambiguity of a tip
  // ray), else the least-bent finger (the paper's least-l1 choice).
  void PriorCenter(int f, double* center) const {
    center[0] = previous_ != nullptr ? previous_->gamma[f] : 0.0;
    for (int k = 0; k < 3; ++k) {
      center[k + 1] = previous_ != nullptr
                          ? previous_->theta[f][k]
                          : std::max(0.0, profile_.limits.theta_min[f][std::min(k, 2)]);
    }
  }

  // Everything the data and priors say about a whole pose; its joints into
  // *joints_out if given.
  double TotalCost(const HandPose& pose, double* reproj_out, int* used_out,
                   Joints3* joints_out = nullptr) const {
    const Joints3 j = ForwardKinematics(profile_, palm_, pose);
    if (joints_out != nullptr) *joints_out = j;
    return TotalCostWithJoints(pose, j, reproj_out, used_out);
  }
  // The same, given the pose's joints `j`.
  double TotalCostWithJoints(const HandPose& pose, const Joints3& j, double* reproj_out,
                             int* used_out) const {
    double reproj = 0;
    int used = 0;
    for (int i = 0; i < kNumJoints; ++i) {
      if (!JointInFit(i)) continue;
      reproj += obs_.w[i] * proj_.Residual(j[i], obs_.px[i]).squaredNorm();
      ++used;
    }
    double prior = 0;
    for (int f = 0; f < kNumFingers; ++f) {
      double center[4];
      PriorCenter(f, center);
      prior += (pose.gamma[f] - center[0]) * (pose.gamma[f] - center[0]);
      for (int k = 0; k < NumBones(f); ++k) {
        prior += (pose.theta[f][k] - center[k + 1]) * (pose.theta[f][k] - center[k + 1]);
      }
    }
    const double tau0 = previous_ ? previous_->thumb_tau : profile_.thumb_rest_tau;
    const double spread0 = previous_ ? previous_->thumb_spread : profile_.thumb_rest_spread;
    prior += (pose.thumb_tau - tau0) * (pose.thumb_tau - tau0) +
             (pose.thumb_spread - spread0) * (pose.thumb_spread - spread0);
    if (reproj_out != nullptr) *reproj_out = reproj;
    if (used_out != nullptr) *used_out = used;
    return reproj + prior_w_ * prior + TiltResidual(pose.hand_rotation, pose.wrist).squaredNorm();
  }

  bool JointInFit(int j) const { return (fit_mask_ >> j) & 1u; }

  // The joint problem's normal equations, kept in the block-arrow form
  // SolveBlockArrow uses: the 8 hand-wide parameters (palm 0..5, thumb
  // 6..7) couple to everything, each chain's 4 only to them. The dense
  // 28 x 28 matrix would be two thirds zeros.
  struct ArrowSystem {
    Eigen::Matrix<double, kHandParams, kHandParams> hand;         // H_GG
    Eigen::Matrix4d chain[kNumFingers];                           // H_bb
    // H_Gb, stored so that SolveBlockArrow's eliminations run along its
    // contiguous columns.
    Eigen::Matrix<double, kHandParams, 4> coupling[kNumFingers];
    Eigen::Matrix<double, kJointParams, 1> g;
  };

  // The active set of the bounds: an angle at a limit whose gradient
  // pushes it outward is held there for this step (its row and column
  // taken out of the normal equations). Clamping the full step instead
  // would take a step the quadratic model did not predict, and the
  // Levenberg-Marquardt test would reject it.
  void FreezeAtBounds(const HandPose& pose, ArrowSystem* a) const {
    const ModelLimits& l = profile_.limits;
    auto outward = [a](int k, double v, double lo, double hi) {
      const double gk = a->g(k);
      return (v <= lo && gk > 0) || (v >= hi && gk < 0);
    };
    for (const auto& [k, v, lo, hi] :
         {std::tuple{kTauParam, pose.thumb_tau, l.tau_min, l.tau_max},
          std::tuple{kSpreadParam, pose.thumb_spread, l.thumb_spread_min, l.thumb_spread_max}}) {
      if (!outward(k, v, lo, hi)) continue;
      a->hand.row(k).setZero();
      a->hand.col(k).setZero();
      a->hand(k, k) = 1;
      for (int f = 0; f < kNumFingers; ++f) a->coupling[f].row(k).setZero();
      a->g(k) = 0;
    }
    for (int f = 0; f < kNumFingers; ++f) {
      const int o = ChainParams(f);
      auto freeze = [a, f, o](int i) {
        a->chain[f].row(i).setZero();
        a->chain[f].col(i).setZero();
        a->chain[f](i, i) = 1;
        a->coupling[f].col(i).setZero();
        a->g(o + i) = 0;
      };
      if (outward(o, pose.gamma[f], l.gamma_min, l.gamma_max)) freeze(0);
      for (int k = 0; k < NumBones(f); ++k) {
        if (outward(o + 1 + k, pose.theta[f][k], l.theta_min[f][k], l.theta_max[f][k])) {
          freeze(1 + k);
        }
      }
    }
  }

  // Added to diag(H) in the damping, so a parameter the data do not move
  // (a zero column) is still damped.
  static constexpr double kDampingFloor = 1e-12;

  // Solves (H + mu diag(H)) x = -g for the block-arrow H. With each chain
  // block factorised as L L^T, X = L^-1 H_bG makes the Schur complement
  // H_GG - X^T X: five 4 x 4 factorisations and one 8 x 8 instead of a
  // dense 28 x 28 one. NaN if a block is not positive definite.
  static Eigen::Matrix<double, kJointParams, 1> SolveBlockArrow(const ArrowSystem& a, double mu) {
    constexpr int kG = kHandParams;
    Eigen::Matrix<double, kJointParams, 1> x;
    auto damp = [mu](auto* m) {
      m->diagonal() += mu * (m->diagonal().array() + kDampingFloor).matrix();
    };
    Eigen::Matrix<double, kG, kG> schur = a.hand;
    damp(&schur);
    Eigen::Matrix<double, kG, 1> rhs = a.g.head<kG>();
    internal::SmallCholesky<4> chol[kNumFingers];
    Eigen::Matrix<double, kG, 4> x_gb[kNumFingers];  // H_Gb L^-T
    Eigen::Vector4d y[kNumFingers];                  // L^-1 g_b
    // The five factorisations first: they are independent chains of
    // square roots and divisions, which the processor overlaps only when
    // no other work stands between them.
    bool positive = true;
    for (int f = 0; f < kNumFingers; ++f) {
      Eigen::Matrix4d hbb = a.chain[f];
      damp(&hbb);
      positive &= chol[f].Factor(hbb);
    }
    if (!positive) {
      x.setConstant(std::numeric_limits<double>::quiet_NaN());
      return x;
    }
    for (int f = 0; f < kNumFingers; ++f) {
      const internal::SmallCholesky<4>& c = chol[f];
      // X^T = H_Gb L^-T, a column at a time (the forward substitution of
      // L X = H_bG, transposed so that each step is one 8-vector). Written
      // out: as a SmallCholesky method it cost 4.7 % more instructions per
      // lift (scripts/lift_instructions.sh, session 21).
      Eigen::Matrix<double, kG, 4>& xt = x_gb[f];
      const Eigen::Matrix<double, kG, 4>& hgb = a.coupling[f];
      xt.col(0) = hgb.col(0) * c.inv_diag[0];
      xt.col(1) = (hgb.col(1) - c.l(1, 0) * xt.col(0)) * c.inv_diag[1];
      xt.col(2) = (hgb.col(2) - c.l(2, 0) * xt.col(0) - c.l(2, 1) * xt.col(1)) * c.inv_diag[2];
      xt.col(3) =
          (hgb.col(3) - c.l(3, 0) * xt.col(0) - c.l(3, 1) * xt.col(1) - c.l(3, 2) * xt.col(2)) *
          c.inv_diag[3];
      y[f] = a.g.segment<4>(ChainParams(f));
      c.SolveLower<1>(&y[f]);
      schur.triangularView<Eigen::Lower>() -= xt.lazyProduct(xt.transpose());
      rhs -= xt.lazyProduct(y[f]);
    }
    internal::SmallCholesky<kG> schur_chol;
    if (!schur_chol.Factor(schur)) {
      x.setConstant(std::numeric_limits<double>::quiet_NaN());
      return x;
    }
    const Eigen::Matrix<double, kG, 1> x_g = -schur_chol.Solve(rhs);
    x.head<kG>() = x_g;
    for (int f = 0; f < kNumFingers; ++f) {
      // H_bb x_b = -(g_b + H_bG x_G)  =>  x_b = -L^-T (y + X x_G).
      Eigen::Vector4d t = y[f] + x_gb[f].transpose().lazyProduct(x_g);
      chol[f].SolveUpper(&t);
      x.segment<4>(ChainParams(f)) = -t;
    }
    return x;
  }

  // The decrease of the cost that the Gauss-Newton model of `a` predicts
  // for `step`, the solution of (H + mu diag(H)) step = -g: the cost is
  // modelled as c + 2 g.step + step.H.step (a.g is half its gradient), so
  // the decrease is -g.step + mu step.diag(H).step.
  static double PredictedDecrease(const ArrowSystem& a,
                                  const Eigen::Matrix<double, kJointParams, 1>& step, double mu) {
    double damped = 0;
    for (int i = 0; i < kHandParams; ++i) {
      damped += (a.hand(i, i) + kDampingFloor) * step(i) * step(i);
    }
    for (int f = 0; f < kNumFingers; ++f) {
      const auto s = step.segment<4>(ChainParams(f));
      damped += s.dot((a.chain[f].diagonal().array() + kDampingFloor).matrix().cwiseProduct(s));
    }
    return -a.g.dot(step) + mu * damped;
  }

  // ForwardKinematics restricted to what the thumb angles move: the thumb
  // MCP, IP and tip (camera frame) into (*out)[kThumbMcp..kThumbTip].
  void ThumbJoints(const HandPose& pose, Joints3* out) const {
    const Eigen::Vector3d dir = ThumbDirection(palm_, pose.thumb_tau, pose.thumb_spread);
    const Eigen::Vector3d mcp = palm_.cmc + profile_.kappa_thumb * dir;
    Eigen::Vector3d chain[3];
    FingerChainInHand(profile_, palm_, pose, kThumb, dir, mcp, chain);
    (*out)[kThumbMcp] = pose.hand_rotation * mcp + pose.wrist;
    for (int k = 0; k < NumBones(kThumb); ++k) {
      (*out)[ChainJoint(kThumb, k + 1)] = pose.hand_rotation * chain[k] + pose.wrist;
    }
  }

  // Algorithm 1's coupling, done as one least-squares problem: the rotation
  // R_hand is fitted to every joint (step 5 fits it to X and F), not only
  // to the palm, so the fingers' bounded planes steady the palm under
  // noise. Levenberg-Marquardt over all 27 pose parameters from the
  // decomposed solution; bounds by an active set (LiftOptions::hold_bounds)
  // and projection.
  void RefineJointly(HandSolution* sol, bool from_previous = false) const {
    constexpr int kN = kJointParams;
    HandPose pose = sol->pose;
    Joints3 q;  // the joints of `pose`
    double cost;
    if (from_previous && previous_joints_ != nullptr) {
      // The previous frame's own joints: its forward kinematics again
      // would be ~5 % of a tracked lift.
      q = *previous_joints_;
      cost = TotalCostWithJoints(pose, q, nullptr, nullptr);
    } else {
      cost = TotalCost(pose, nullptr, nullptr, &q);
    }
    std::array<double, kNumJoints> sqrt_w;
    for (int j = 0; j < kNumJoints; ++j) sqrt_w[j] = std::sqrt(std::max(0.0, obs_.w[j]));
    double mu = 1e-3;
    double last_decrease = 0;
    for (int it = 0; it < options_.max_iterations; ++it) {
      ++sol->iterations;
      // Thumb angles move x1 and the thumb chain: numeric derivatives.
      Joints3 dq_tau, dq_spread;
      {
        const double e = 1e-6;
        HandPose a = pose;
        a.thumb_tau += e;
        ThumbJoints(a, &dq_tau);
        a = pose;
        a.thumb_spread += e;
        ThumbJoints(a, &dq_spread);
        for (int j = kThumbMcp; j <= kThumbTip; ++j) {
          dq_tau[j] = (dq_tau[j] - q[j]) / e;
          dq_spread[j] = (dq_spread[j] - q[j]) / e;
        }
      }
      const Eigen::Vector3d thumb_dir =
          ThumbDirection(palm_, pose.thumb_tau, pose.thumb_spread);
      // Per chain, what its joints' derivatives share: d(joint)/d(gamma)
      // is the plane's turn direction times the joint's in-plane reach
      // a_k, and dl[l] = d(bone l)/d(phi_l) moves every joint after it.
      struct ChainDerivatives {
        Eigen::Vector3d turn;  // normal x v
        double reach[3];       // a_k
        Eigen::Vector3d dl[3];
      };
      ChainDerivatives chain_d[kNumFingers];
      for (int f = 0; f < kNumFingers; ++f) {
        const Chain c = internal::MakeChain(profile_, palm_, tables_, f, pose.hand_rotation,
                                            pose.wrist, thumb_dir);
        const Eigen::Vector3d v = c.Direction(pose.gamma[f]);
        ChainDerivatives& d = chain_d[f];
        d.turn = c.normal.cross(v);
        double acc = 0, reach = 0;
        for (int l = 0; l < c.num_bones; ++l) {
          acc += pose.theta[f][l];
          const internal::SinCos sc = internal::FastSinCos(acc);
          reach += c.bones[l] * sc.cos;
          d.reach[l] = reach;
          d.dl[l] = c.bones[l] * (-sc.sin * v + sc.cos * c.normal);
        }
      }
      // The whole Jacobian, rows scaled by sqrt(w) (joints out of the fit
      // are zero rows): hand-wide columns for every joint, and each
      // chain's 4 columns for its own joints after the base, whose rows
      // are contiguous. The normal equations are then a few small dense
      // products rather than 21 rank-2 updates of a 28 x 28 matrix.
      Eigen::Matrix<double, 2 * kNumJoints, kHandParams> jg;
      Eigen::Matrix<double, 2 * kNumJoints, 1> res;
      Eigen::Matrix<double, 6, 4> jb[kNumFingers];
      for (int f = 0; f < kNumFingers; ++f) jb[f].setZero();
      for (int j = 0; j < kNumJoints; ++j) {
        auto rows = jg.middleRows<2>(2 * j);
        if (!JointInFit(j)) {
          rows.setZero();
          res.segment<2>(2 * j).setZero();
          continue;
        }
        const double sw = sqrt_w[j];
        Eigen::Vector2d r;
        Eigen::Matrix<double, 2, 3> jq;
        proj_.ResidualAndJacobian(q[j], obs_.px[j], &r, &jq);
        jq *= sw;
        res.segment<2>(2 * j) = sw * r;
        rows.leftCols<3>() = -jq * Skew(q[j] - pose.wrist);
        rows.middleCols<3>(3) = jq;
        const int finger = FingerOfJoint(j);
        const int k_in_chain = finger >= 0 ? j - BaseJoint(finger) : 0;
        if (finger == kThumb) {
          rows.col(kTauParam) = jq * dq_tau[j];
          rows.col(kSpreadParam) = jq * dq_spread[j];
        } else {
          rows.rightCols<2>().setZero();
        }
        if (finger >= 0 && k_in_chain >= 1) {
          const ChainDerivatives& d = chain_d[finger];
          auto b = jb[finger].middleRows<2>(2 * (k_in_chain - 1));
          b.col(0) = jq * (d.turn * d.reach[k_in_chain - 1]);
          Eigen::Vector3d col = Eigen::Vector3d::Zero();
          for (int m = k_in_chain - 1; m >= 0; --m) {
            col += d.dl[m];
            b.col(1 + m) = jq * col;
          }
        }
      }
      ArrowSystem sys;
      // Lower triangles only: the factorisations read nothing else.
      sys.hand.setZero();
      sys.hand.triangularView<Eigen::Lower>() = jg.transpose().lazyProduct(jg);
      sys.g.head<kHandParams>().noalias() = jg.transpose().lazyProduct(res);
      for (int f = 0; f < kNumFingers; ++f) {
        // Rows of joints BaseJoint(f) + 1 .. + 3; the thumb's third is
        // another finger's, against zero rows of jb.
        const int r0 = 2 * (BaseJoint(f) + 1);
        const auto g_rows = jg.middleRows<6>(r0);
        sys.chain[f].noalias() = jb[f].transpose().lazyProduct(jb[f]);
        sys.coupling[f].noalias() = g_rows.transpose().lazyProduct(jb[f]);
        sys.g.segment<4>(ChainParams(f)).noalias() =
            jb[f].transpose().lazyProduct(res.segment<6>(r0));
      }
      // Priors (diagonal).
      {
        const double tau0 = previous_ ? previous_->thumb_tau : profile_.thumb_rest_tau;
        const double spread0 = previous_ ? previous_->thumb_spread : profile_.thumb_rest_spread;
        sys.hand(kTauParam, kTauParam) += prior_w_;
        sys.g(kTauParam) += prior_w_ * (pose.thumb_tau - tau0);
        sys.hand(kSpreadParam, kSpreadParam) += prior_w_;
        sys.g(kSpreadParam) += prior_w_ * (pose.thumb_spread - spread0);
        for (int f = 0; f < kNumFingers; ++f) {
          double center[4];
          PriorCenter(f, center);
          const int o = ChainParams(f);
          sys.chain[f](0, 0) += prior_w_;
          sys.g(o) += prior_w_ * (pose.gamma[f] - center[0]);
          for (int k = 0; k < NumBones(f); ++k) {
            sys.chain[f](1 + k, 1 + k) += prior_w_;
            sys.g(o + 1 + k) += prior_w_ * (pose.theta[f][k] - center[k + 1]);
          }
        }
        if (tilt_w_ > 0) {
          const Eigen::Matrix3d jt = TiltJacobian(pose.hand_rotation, pose.wrist);
          sys.hand.topLeftCorner<3, 3>() += jt.transpose() * jt;
          sys.g.head<3>() += jt.transpose() * TiltResidual(pose.hand_rotation, pose.wrist);
        }
      }
      sys.chain[kThumb](3, 3) = 1;  // the thumb's unused slot
      if (options_.hold_bounds) FreezeAtBounds(pose, &sys);
      bool accepted = false;
      double max_step = 0;
      for (int tries = 0; tries < 3 && !accepted; ++tries) {
        const Eigen::Matrix<double, kN, 1> step = SolveBlockArrow(sys, mu);
        if (!step.allFinite()) break;
        HandPose cand = pose;
        cand.hand_rotation = ExpSO3(step.segment<3>(0)) * pose.hand_rotation;
        cand.wrist = pose.wrist + step.segment<3>(3);
        cand.thumb_tau += step(kTauParam);
        cand.thumb_spread += step(kSpreadParam);
        for (int f = 0; f < kNumFingers; ++f) {
          cand.gamma[f] += step(ChainParams(f));
          for (int k = 0; k < NumBones(f); ++k) cand.theta[f][k] += step(ChainParams(f) + 1 + k);
        }
        ClampToLimits(profile_, &cand);
        if (cand.wrist.z() <= kMinDepth) {  // without the joints' cost
          mu *= 10;
          continue;
        }
        Joints3 q2;
        const double c2 = TotalCost(cand, nullptr, nullptr, &q2);
        // The projection clamps a joint's depth, so the cost alone would
        // let a step carry a joint behind the camera.
        if (c2 <= cost && !AllInFront(q2)) {
          mu *= 10;
          continue;
        }
        if (c2 <= cost) {
          max_step = step.cwiseAbs().maxCoeff();
          // Converged when this step's decrease, or the next one's as the
          // last two predict it (the iteration converges about linearly,
          // each decrease a roughly constant fraction of the one before),
          // is within the tolerance: the iteration it would take to find
          // out was a quarter of a tracked lift.
          const double decrease = cost - c2;
          const double tolerance = options_.refine_tolerance * cost;
          // LiftOptions::track_model_agreement.
          const bool model_agrees = from_previous && options_.track_model_agreement > 0 &&
                                    mu <= 1e-2 &&
                                    std::abs(decrease - PredictedDecrease(sys, step, mu)) <=
                                        options_.track_model_agreement * tolerance;
          if (model_agrees || decrease <= tolerance ||
              (last_decrease > 0 && decrease * decrease <= tolerance * last_decrease)) {
            max_step = 0;
          }
          last_decrease = decrease;
          pose = cand;
          q = q2;
          cost = c2;
          mu = std::max(1e-7, mu * 0.3);
          accepted = true;
        } else {
          mu *= 10;
        }
      }
      if (!accepted || max_step < 1e-6) break;
    }
    sol->pose = pose;
    sol->cost = TotalCostWithJoints(pose, q, &sol->reproj, &sol->used);
    sol->joints = q;
  }

  HandSolution SolveRest(const PalmSolution& palm) const {
    HandSolution out;
    out.pose.hand_rotation = palm.rotation;
    out.pose.wrist = palm.wrist;
    out.iterations = palm.iterations;
    out.reproj = palm.cost;
    out.used = 5;

    // Thumb: each sphere cut, with its chain, competes.
    double tau[2], spread[2];
    bool ambiguous = false;
    const int m = ThumbCandidates(palm, tau, spread, &ambiguous);
    double best = std::numeric_limits<double>::infinity();
    ChainSolution thumb_chain;
    for (int i = 0; i < m; ++i) {
      const double t = tau[i], sp = spread[i];
      const Eigen::Vector3d dir = ThumbDirection(palm_, t, sp);
      const Chain c = internal::MakeChain(profile_, palm_, tables_, kThumb, palm.rotation,
                                          palm.wrist, dir);
      const ChainSolution cs = SolveChain(c, kThumb);
      const double cost = ThumbCost(palm, t, sp) + cs.cost;
      if (cost < best) {
        best = cost;
        out.pose.thumb_tau = t;
        out.pose.thumb_spread = sp;
        thumb_chain = cs;
      }
    }
    if (ambiguous) out.flags |= kThumbMcpAmbiguous;
    out.pose.gamma[kThumb] = thumb_chain.gamma;
    out.pose.theta[kThumb] = thumb_chain.theta;
    const Eigen::Vector3d thumb_dir =
        ThumbDirection(palm_, out.pose.thumb_tau, out.pose.thumb_spread);
    out.cost = palm.cost + best;
    out.reproj += ThumbCost(palm, out.pose.thumb_tau, out.pose.thumb_spread, false) +
                  thumb_chain.reproj;
    out.used += 1 + (UseJoint(kThumbCmc) ? 1 : 0) + thumb_chain.used;  // CMC: in palm.cost
    FlagChain(internal::MakeChain(profile_, palm_, tables_, kThumb, palm.rotation, palm.wrist,
                                  thumb_dir),
              out.pose, &out.flags);

    for (int f = kIndex; f < kNumFingers; ++f) {
      const Chain c =
          internal::MakeChain(profile_, palm_, tables_, f, palm.rotation, palm.wrist, thumb_dir);
      const ChainSolution cs = SolveChain(c, f);
      out.pose.gamma[f] = cs.gamma;
      out.pose.theta[f] = cs.theta;
      out.cost += cs.cost;
      out.reproj += cs.reproj;
      out.used += cs.used;
      FlagChain(c, out.pose, &out.flags);
    }
    return out;
  }

  void FlagChain(const Chain& c, const HandPose& pose, uint32_t* flags) const {
    const Eigen::Vector3d plane_normal = c.normal.cross(c.Direction(pose.gamma[c.finger]));
    const double sin_angle = std::abs(obs_.ray[TipJoint(c.finger)].dot(plane_normal));
    if (sin_angle < std::sin(options_.ray_plane_angle_deg * std::numbers::pi / 180)) {
      *flags |= FingerPlaneFlag(c.finger);
    }
  }

  void AddPalmFlags(HandSolution& s) const {
    if (PalmSpanPx(obs_) < options_.collapse_px) s.flags |= kPalmCollapsed;
    const Eigen::Vector3d line =
        (s.pose.hand_rotation * (palm_.points[4] - palm_.points[1])).normalized();
    if (std::abs(obs_.ray[kWrist].dot(line)) <
        std::sin(options_.ray_plane_angle_deg * std::numbers::pi / 180)) {
      s.flags |= kWristRayInCirclePlane;
    }
  }

  const HandProfile& profile_;
  const PalmShape& palm_;
  const HandTables& tables_;
  const LiftOptions& options_;
  const Projector& proj_;
  const Observations& obs_;
  const HandPose* previous_;
  const Joints3* previous_joints_;  // previous_'s, when the caller has them
  const ImageModel model_;
  double prior_w_;  // prior_px times the frame's noise estimate, squared
  Eigen::Vector3d palm_centroid_;
  double tilt_w_ = 0;  // tilt_prior times the noise estimated for this frame
  double noise_px_ = 0;  // that estimate, pixels
  // The observed joints the fit uses: the required ones, and the others
  // when LiftOptions::use_all_joints.
  JointMask fit_mask_;
};

}  // namespace

absl::StatusOr<Lifter> Lifter::Create(std::shared_ptr<const HandProfile> profile,
                                      const LiftOptions& options) {
  if (profile == nullptr) return absl::InvalidArgumentError("lifter: profile is null");
  if (auto s = profile->Validate(); !s.ok()) return s;
  if (options.max_iterations < 1 || options.max_iterations > 1000) {
    return absl::InvalidArgumentError("lifter: max_iterations must be in [1, 1000]");
  }
  if (options.chain_iterations < 0 || options.chain_iterations > 1000) {
    return absl::InvalidArgumentError("lifter: chain_iterations must be in [0, 1000]");
  }
  // Every bound closed unless marked open; each value finite (an infinite
  // weight or threshold passes ">= 0" and then fails every lift).
  constexpr double kInf = std::numeric_limits<double>::infinity();
  struct Range {
    const char* name;
    double value, lo, hi;
    bool lo_open = false, hi_open = false;
  };
  for (const Range& r : std::initializer_list<Range>{
           {"tolerance_px", options.tolerance_px, 0, kInf, false, true},
           {"prior_px", options.prior_px, 0, kInf, false, true},
           {"tilt_prior", options.tilt_prior, 0, kInf, false, true},
           {"collapse_px", options.collapse_px, 0, kInf, false, true},
           {"ray_plane_angle_deg", options.ray_plane_angle_deg, 0, 90},
           {"flip_ratio", options.flip_ratio, 1, kInf, false, true},
           {"refine_tolerance", options.refine_tolerance, 0, 1, false, true},
           {"track_gate_sigmas", options.track_gate_sigmas, 0, kInf, true, true},
           {"track_model_agreement", options.track_model_agreement, 0, 1e6, false, true}}) {
    const bool ok = std::isfinite(r.value) && (r.lo_open ? r.value > r.lo : r.value >= r.lo) &&
                    (r.hi_open ? r.value < r.hi : r.value <= r.hi);
    if (!ok) {
      return absl::InvalidArgumentError(absl::StrCat("lifter: ", r.name, " must be finite and in ",
                                                     r.lo_open ? "(" : "[", r.lo, ", ", r.hi,
                                                     r.hi_open ? ")" : "]", ", got ", r.value));
    }
  }
  if (options.track_search_every < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("lifter: track_search_every must be >= 0, got ", options.track_search_every));
  }
  auto tables = GetHandTables(*profile, options.tables);
  if (!tables.ok()) return tables.status();
  return Lifter(std::move(profile), *std::move(tables), options);
}

namespace {

// A caller's previous pose, checked: every parameter finite, the wrist in
// front of the camera, hand_rotation a rotation to within 1e-3 (a pose
// stored in floats is one only to ~1e-7). What passes is returned as a
// rotation to double precision within the profile's limits, since the
// refinement keeps the skeleton rigid only from a rigid start.
absl::StatusOr<HandPose> CheckedPreviousPose(const HandProfile& profile, const HandPose& pose,
                                             absl::string_view name) {
  auto bad = [name](auto&&... what) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": ", what...));
  };
  if (!pose.hand_rotation.allFinite()) return bad("hand_rotation has a non-finite entry");
  if (!pose.wrist.allFinite()) return bad("wrist has a non-finite coordinate");
  if (!(pose.wrist.z() > kMinDepth)) {
    return bad("wrist must be in front of the camera (z > ", kMinDepth,
               " m), got z = ", pose.wrist.z());
  }
  if (!std::isfinite(pose.thumb_tau)) return bad("thumb_tau is not finite");
  if (!std::isfinite(pose.thumb_spread)) return bad("thumb_spread is not finite");
  for (int f = 0; f < kNumFingers; ++f) {
    if (!std::isfinite(pose.gamma[f])) return bad("gamma[", f, "] is not finite");
    for (int k = 0; k < NumBones(f); ++k) {
      if (!std::isfinite(pose.theta[f][k])) return bad("theta[", f, "][", k, "] is not finite");
    }
  }
  const Eigen::Matrix3d& r = pose.hand_rotation;
  const double off = (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (!(off <= 1e-3) || !(r.determinant() > 0)) {
    return bad("hand_rotation is not a rotation (max |R^T R - I| = ", off,
               ", det = ", r.determinant(), ")");
  }
  HandPose out = pose;
  if (off > 1e-12) {
    // The nearest rotation.
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(r, Eigen::ComputeFullU | Eigen::ComputeFullV);
    out.hand_rotation = svd.matrixU() * svd.matrixV().transpose();
  }
  ClampToLimits(profile, &out);
  return out;
}

}  // namespace

absl::StatusOr<LiftResult> Lifter::Lift(const Keypoints2D& keypoints, const CameraIntrinsics& camera,
                                        const HandPose* warm_start) const {
  if (warm_start == nullptr) return LiftFrame(keypoints, camera, nullptr, /*stream_noise_px=*/-1);
  absl::StatusOr<HandPose> start = CheckedPreviousPose(*profile_, *warm_start, "warm_start");
  if (!start.ok()) return start.status();
  return LiftFrame(keypoints, camera, &*start, /*stream_noise_px=*/-1);
}

absl::StatusOr<LiftResult> Lifter::Track(const Keypoints2D& keypoints,
                                         const CameraIntrinsics& camera, const HandPose& previous,
                                         double stream_noise_px) const {
  if (!std::isfinite(stream_noise_px) || stream_noise_px < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("track: stream_noise_px must be finite and >= 0, got ", stream_noise_px));
  }
  absl::StatusOr<HandPose> start = CheckedPreviousPose(*profile_, previous, "previous");
  if (!start.ok()) return start.status();
  return LiftFrame(keypoints, camera, &*start, stream_noise_px);
}

absl::StatusOr<LiftResult> Lifter::LiftFrame(const Keypoints2D& keypoints,
                                             const CameraIntrinsics& camera,
                                             const HandPose* previous, double stream_noise_px,
                                             const Joints3* previous_joints,
                                             Joints3* model_joints) const {
  if (auto s = camera.Validate(); !s.ok()) return s;
  for (int j : kRequiredJoints) {
    if (!keypoints.Has(j)) {
      return absl::InvalidArgumentError(
          absl::StrCat("keypoints: required joint ", j, " (", JointName(j), ") is missing"));
    }
  }
  const bool left = profile_->handedness == Handedness::kLeft;
  Observations obs;
  obs.mask = keypoints.present & kAllJointsMask;
  const auto absent = [&obs](int j) {
    obs.mask &= ~(JointMask{1} << j);
    obs.px[j] = Eigen::Vector2d::Zero();
    obs.ray[j] = Eigen::Vector3d::UnitZ();
    obs.w[j] = 0;
  };
  for (int j = 0; j < kNumJoints; ++j) {
    if (!obs.Has(j)) {
      absent(j);
      continue;
    }
    const Eigen::Vector2d& p = keypoints.px[j];
    const float conf = keypoints.confidence[j];
    // One test for both (a NaN fails it too).
    if (!(std::abs(p.x()) <= CameraIntrinsics::kMaxPixelCoordinate &&
          std::abs(p.y()) <= CameraIntrinsics::kMaxPixelCoordinate)) {
      if (!p.allFinite()) {
        return absl::InvalidArgumentError(absl::StrCat("keypoints: joint ", j, " (", JointName(j),
                                                       ") has a non-finite coordinate"));
      }
      return absl::InvalidArgumentError(
          absl::StrCat("keypoints: joint ", j, " (", JointName(j), ") is at (", p.x(), ", ", p.y(),
                       ") px, beyond +-", CameraIntrinsics::kMaxPixelCoordinate, " px"));
    }
    if (!std::isfinite(conf) || conf < 0 || conf > 1) {
      return absl::InvalidArgumentError(absl::StrCat("keypoints: joint ", j, " (", JointName(j),
                                                     ") confidence must be in [0, 1], got ", conf));
    }
    if (conf == 0.0f) {
      absent(j);  // a detector's "not seen", as on the wire (server/convert.cc)
      continue;
    }
    // A left hand is lifted as the right hand of the mirrored image.
    obs.px[j] = left ? Eigen::Vector2d(2 * camera.cx - p.x(), p.y()) : p;
    obs.ray[j] = camera.Ray(obs.px[j]).normalized();
    obs.w[j] = std::max(1e-3, static_cast<double>(conf));
  }
  for (int j : kRequiredJoints) {
    if (!obs.Has(j)) {  // present (checked above), so at confidence 0
      return absl::InvalidArgumentError(
          absl::StrCat("keypoints: required joint ", j, " (", JointName(j),
                       ") has confidence 0: the detector did not see it"));
    }
  }
  const Projector proj{camera.fx, camera.fy, camera.cx, camera.cy};
  FrameSolver solver(*profile_, palm_, *tables_, options_, proj, obs, previous,
                     previous != nullptr ? previous_joints : nullptr);
  HandSolution sol;
  if (stream_noise_px < 0 || !solver.Track(stream_noise_px, &sol)) sol = solver.Solve();
  if (!std::isfinite(sol.cost)) {
    // The palm's candidates all failed: its five keypoints fit no view of
    // the profile's palm (typically they nearly coincide).
    return absl::InvalidArgumentError(absl::StrCat(
        "keypoints: no view of the hand's palm projects onto the wrist and the four MCPs (they "
        "span ",
        PalmSpanPx(obs), " px; collapse_px is ", options_.collapse_px, ")"));
  }
  if (!AllInFront(sol.joints)) {
    int j = 0;
    while (sol.joints[j].z() > kMinDepth) ++j;
    return absl::InvalidArgumentError(absl::StrCat(
        "keypoints: the hand that fits them best is not in front of the camera (joint ", j, " (",
        JointName(j), ") at z = ", sol.joints[j].z(), " m): they are not a hand's projection"));
  }
  if (model_joints != nullptr) *model_joints = sol.joints;
  LiftResult r;
  r.pose = sol.pose;
  r.joints = sol.joints;
  r.hand_rotation = sol.pose.hand_rotation;
  r.relative_rotation = RelativeRotation(*profile_, palm_, sol.pose);
  r.wrist = sol.pose.wrist;
  r.iterations = sol.iterations;
  r.residual_px = std::sqrt(sol.reproj / std::max(1, sol.used));
  r.noise_px = solver.noise_px();
  r.flags = sol.flags;
  if (r.residual_px > 1.0) {
    HandPose clamped = sol.pose;
    if (!WithinLimits(*profile_, sol.pose, 0) || ClampToLimits(*profile_, &clamped)) {
      r.flags |= kHitLimits;
    }
    const ModelLimits& l = profile_->limits;
    for (int f = 0; f < kNumFingers; ++f) {
      if (sol.pose.gamma[f] <= l.gamma_min + 1e-9 || sol.pose.gamma[f] >= l.gamma_max - 1e-9) {
        r.flags |= kHitLimits;
      }
      for (int k = 0; k < NumBones(f); ++k) {
        if (sol.pose.theta[f][k] >= l.theta_max[f][k] - 1e-9) r.flags |= kHitLimits;
      }
    }
  }
  if (left) {
    MirrorJoints(&r.joints);
    r.hand_rotation = MirrorRotation(r.hand_rotation);
    r.relative_rotation = MirrorRotation(r.relative_rotation);
    r.wrist = MirrorX(r.wrist);
  }
  return r;
}

PendingSearch::Outcome PendingSearch::Compute() const {
  Outcome o;
  o.result = lifter_.LiftFrame(keypoints_, camera_, &previous_, /*stream_noise_px=*/-1, nullptr,
                               &o.joints);
  return o;
}

bool PendingSearch::Run() {
  int expected = kQueued;
  if (!state_.compare_exchange_strong(expected, kRunning, std::memory_order_acq_rel)) return false;
  outcome_ = Compute();
  state_.store(kDone, std::memory_order_release);
  return true;
}

PendingSearch::Outcome PendingSearch::Resolve() {
  if (done() || Run()) return outcome_;
  // Another thread is running it: the same search, computed again here,
  // rather than waiting for a thread that may be at a lower priority.
  return Compute();
}

void SequenceLifter::AdoptPendingSearch() {
  if (pending_ == nullptr) return;
  const PendingSearch::Outcome o = pending_->Resolve();
  pending_.reset();
  if (!o.result.ok()) return;  // the frame's tracked pose stands; the next frame is due again
  previous_ = o.result->pose;
  previous_joints_ = o.joints;
  tracked_in_a_row_ = 0;
  searched_noise_px_ = o.result->noise_px;
  // The periodic search is where a tracked stream learns of a palm flip
  // (LiftOptions::track_tests_palm_flip off): its frame was answered before
  // it ran, so the next frame reports it.
  carried_flags_ = o.result->flags & kPalmFlipAmbiguous;
}

absl::StatusOr<LiftResult> SequenceLifter::Lift(const Keypoints2D& keypoints,
                                                const CameraIntrinsics& camera) {
  AdoptPendingSearch();
  const LiftOptions& o = lifter_.options();
  const bool can_track = previous_.has_value() && o.track;
  const bool search_due =
      o.track_search_every != 0 && tracked_in_a_row_ + 1 >= o.track_search_every;
  const bool defer = can_track && search_due && o.defer_periodic_search;
  const bool track = can_track && (!search_due || defer);
  // Tracking's stream noise is a searched frame's noise_px, finite and
  // >= 0, as Lifter::Track requires of it.
  Joints3 joints;
  auto r = lifter_.LiftFrame(keypoints, camera, previous_ ? &*previous_ : nullptr,
                             track ? searched_noise_px_ : -1,
                             previous_joints_ ? &*previous_joints_ : nullptr, &joints);
  if (r.ok()) {
    if (defer && (r->flags & kTracked) != 0) {
      pending_ = std::make_shared<PendingSearch>(lifter_, keypoints, camera, *previous_);
    }
    if (carried_flags_ != 0 && (r->flags & kTracked) != 0) {
      r->flags |= carried_flags_ | kResolvedFromPrevious;
    }
    carried_flags_ = 0;
    previous_ = r->pose;
    previous_joints_ = joints;
    if ((r->flags & kTracked) != 0) {
      ++tracked_in_a_row_;
    } else {
      tracked_in_a_row_ = 0;
      searched_noise_px_ = r->noise_px;
    }
  } else {
    Reset();
  }
  return r;
}

}  // namespace handlift
