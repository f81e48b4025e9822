// The model fitted to 3D keypoints (eq. 8): the palm by weighted Kabsch, the
// thumb edge by its direction, each finger by the LUT then Levenberg-
// Marquardt on the 3D distances of its joints. Calibration from 3D frames
// takes each user constant as the robust (median) estimate over frames of
// the quantity eq. (1)-(4) make it equal to, then reports the fit.
#include "handlift/core/skeleton_fit.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/SVD>

#include "absl/strings/str_cat.h"
#include "lift_internal.h"

namespace handlift {
namespace {

using internal::Chain;

constexpr int kPalmJoints[5] = {kWrist, kIndexMcp, kMiddleMcp, kRingMcp, kPinkyMcp};
// Prior of the 3D fit: a tie-breaker only (0.1 mm per radian).
constexpr double kPriorWeight = 1e-8;

struct SpaceModel {
  static constexpr int kDim = 3;
  const Keypoints3D* obs;
  bool Uses(int joint, bool) const { return obs->Has(joint); }
  double Weight(int) const { return 1.0; }
  Eigen::Vector3d Residual(int joint, const Eigen::Vector3d& q) const { return q - obs->xyz[joint]; }
  Eigen::Matrix3d Jacobian(int, const Eigen::Vector3d&) const { return Eigen::Matrix3d::Identity(); }
};

// Rigid (R, t) minimising sum |R p_i + t - q_i|^2.
void Kabsch(const Eigen::Vector3d* p, const Eigen::Vector3d* q, int n, Eigen::Matrix3d* r,
            Eigen::Vector3d* t) {
  Eigen::Vector3d pc = Eigen::Vector3d::Zero(), qc = Eigen::Vector3d::Zero();
  for (int i = 0; i < n; ++i) {
    pc += p[i];
    qc += q[i];
  }
  pc /= n;
  qc /= n;
  Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
  for (int i = 0; i < n; ++i) h += (p[i] - pc) * (q[i] - qc).transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0) d(2, 2) = -1;
  *r = svd.matrixV() * d * svd.matrixU().transpose();
  *t = qc - *r * pc;
}

absl::Status CheckFrame(const Keypoints3D& k) {
  for (int j : kRequiredJoints) {
    if (!k.Has(j)) {
      return absl::InvalidArgumentError(
          absl::StrCat("keypoints: required joint ", j, " (", JointName(j), ") is missing"));
    }
  }
  for (int j = 0; j < kNumJoints; ++j) {
    if (k.Has(j) && !k.xyz[j].allFinite()) {
      return absl::InvalidArgumentError(
          absl::StrCat("keypoints: joint ", j, " (", JointName(j), ") has a non-finite coordinate"));
    }
  }
  return absl::OkStatus();
}

// Of the finite entries: a frame whose geometry is degenerate for one
// statistic (coincident index and pinky MCPs make lambda 0/0) leaves it
// out, and a NaN would break nth_element's ordering.
// Values but none finite give NaN, which the profile's validation then
// names, rather than a made-up 0.
double Median(std::vector<double> v) {
  const bool had_values = !v.empty();
  std::erase_if(v, [](double d) { return !std::isfinite(d); });
  if (v.empty()) return had_values ? std::numeric_limits<double>::quiet_NaN() : 0;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  double m = v[mid];
  if (v.size() % 2 == 0) {
    m = 0.5 * (m + *std::max_element(v.begin(), v.begin() + mid));
  }
  return m;
}

// Circular mean of angles (radians).
double MeanAngle(const std::vector<double>& a, const std::vector<double>& w) {
  double s = 0, c = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    s += w[i] * std::sin(a[i]);
    c += w[i] * std::cos(a[i]);
  }
  return (s == 0 && c == 0) ? 0.0 : std::atan2(s, c);
}

}  // namespace

absl::StatusOr<SkeletonFitter> SkeletonFitter::Create(std::shared_ptr<const HandProfile> profile,
                                                      const FingerTableOptions& tables) {
  if (profile == nullptr) return absl::InvalidArgumentError("fitter: profile is null");
  if (auto s = profile->Validate(); !s.ok()) return s;
  auto t = GetHandTables(*profile, tables);
  if (!t.ok()) return t.status();
  return SkeletonFitter(std::move(profile), *std::move(t));
}

absl::StatusOr<LiftResult> SkeletonFitter::Fit(const Keypoints3D& observed_in) const {
  if (auto s = CheckFrame(observed_in); !s.ok()) return s;
  const HandProfile& p = *profile_;
  const bool left = p.handedness == Handedness::kLeft;
  Keypoints3D obs = observed_in;
  if (left) MirrorJoints(&obs.xyz);
  const PalmShape palm = PalmShape::FromProfile(p);

  HandPose pose;
  {
    Eigen::Vector3d pm[6], q[6];
    int n = 0;
    for (int i = 0; i < 5; ++i) {
      pm[n] = palm.points[i];
      q[n++] = obs.xyz[kPalmJoints[i]];
    }
    if (obs.Has(kThumbCmc)) {
      pm[n] = palm.cmc;
      q[n++] = obs.xyz[kThumbCmc];
    }
    Kabsch(pm, q, n, &pose.hand_rotation, &pose.wrist);
  }
  const Eigen::Matrix3d& r = pose.hand_rotation;
  const Eigen::Vector3d& o = pose.wrist;
  const SpaceModel model{&obs};

  // Thumb edge: direction from T_T's apex to the observed MCP, within the
  // limits of eq. (7).
  {
    auto cost = [&](double tau, double spread) {
      const Eigen::Vector3d dir = ThumbDirectionInHand(p, tau, spread);
      return (r * (palm.cmc + p.kappa_thumb * dir) + o - obs.xyz[kThumbMcp]).squaredNorm();
    };
    double tau, spread;
    ThumbAnglesFromDirection(p, r.transpose() * (obs.xyz[kThumbMcp] - o) - palm.cmc, &tau, &spread);
    auto clamp = [&](double* t, double* s) {
      *t = std::clamp(*t, p.limits.tau_min, p.limits.tau_max);
      *s = std::clamp(*s, p.limits.thumb_spread_min, p.limits.thumb_spread_max);
    };
    clamp(&tau, &spread);
    // Coordinate descent with shrinking steps: two smooth parameters.
    double c0 = cost(tau, spread);
    for (double step = 0.05; step > 1e-6; step *= 0.5) {
      bool moved = true;
      while (moved) {
        moved = false;
        const double cand[4][2] = {{tau + step, spread}, {tau - step, spread}, {tau, spread + step},
                                   {tau, spread - step}};
        for (const auto& cd : cand) {
          double t = cd[0], s = cd[1];
          clamp(&t, &s);
          const double c = cost(t, s);
          if (c < c0 - 1e-15) {
            c0 = c;
            tau = t;
            spread = s;
            moved = true;
          }
        }
      }
    }
    pose.thumb_tau = tau;
    pose.thumb_spread = spread;
  }
  const Eigen::Vector3d thumb_dir = ThumbDirectionInHand(p, pose.thumb_tau, pose.thumb_spread);

  double sq = 0;
  int used = 0;
  for (int f = 0; f < kNumFingers; ++f) {
    const Chain c = internal::MakeChain(p, palm, *tables_, f, r, o, thumb_dir);
    double psi, a, b;
    c.Decompose(obs.xyz[TipJoint(f)], &psi, &a, &b);
    double gamma = std::clamp(psi, c.gamma_min, c.gamma_max);
    if (gamma != psi) a = (obs.xyz[TipJoint(f)] - c.base).dot(c.Direction(gamma));
    double theta[3] = {0, 0, 0};
    c.Lookup(a, b, theta);
    const double center[4] = {0, 0, 0, 0};
    internal::RefineChain(c, model, kPriorWeight, center, &gamma, theta);
    pose.gamma[f] = gamma;
    for (int k = 0; k < NumBones(f); ++k) pose.theta[f][k] = theta[k];
  }

  LiftResult out;
  out.pose = pose;
  out.joints = ForwardKinematics(p, pose);
  for (int j = 0; j < kNumJoints; ++j) {
    if (!obs.Has(j)) continue;
    sq += (out.joints[j] - obs.xyz[j]).squaredNorm();
    ++used;
  }
  out.hand_rotation = pose.hand_rotation;
  out.relative_rotation = RelativeRotation(p, pose);
  out.wrist = pose.wrist;
  out.iterations = 1;
  out.residual_px = std::sqrt(sq / std::max(1, used));
  if (left) {
    MirrorJoints(&out.joints);
    out.hand_rotation = MirrorRotation(out.hand_rotation);
    out.relative_rotation = MirrorRotation(out.relative_rotation);
    out.wrist = MirrorX(out.wrist);
  }
  return out;
}

absl::StatusOr<HandProfile> CalibrateFrom3D(absl::Span<const Keypoints3D> frames_in,
                                            Handedness handedness, const HandProfile& base,
                                            CalibrationFrom3DReport* report) {
  std::vector<Keypoints3D> frames;
  frames.reserve(frames_in.size());
  for (size_t n = 0; n < frames_in.size(); ++n) {
    const Keypoints3D& k = frames_in[n];
    if (k.present != kAllJointsMask) continue;  // calibration needs every joint
    if (auto s = CheckFrame(k); !s.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("frame ", n, ": ", s.message()));
    }
    frames.push_back(k);
    if (handedness == Handedness::kLeft) MirrorJoints(&frames.back().xyz);
  }
  if (frames.empty()) {
    return absl::InvalidArgumentError("calibrate from 3D: no frame has all 21 joints");
  }
  HandProfile p = base;
  p.handedness = Handedness::kRight;  // work on the mirrored right hand

  std::vector<double> kt, ki, kl, ang, lam, rho, off[4];
  std::array<std::array<std::vector<double>, 3>, kNumFingers> bones;
  for (const Keypoints3D& k : frames) {
    const Joints3& x = k.xyz;
    const Eigen::Vector3d e2 = x[kIndexMcp] - x[kWrist], e5 = x[kPinkyMcp] - x[kWrist];
    kt.push_back((x[kThumbMcp] - x[kThumbCmc]).norm());
    ki.push_back(e2.norm());
    kl.push_back(e5.norm());
    ang.push_back(std::acos(std::clamp(e2.normalized().dot(e5.normalized()), -1.0, 1.0)));
    const Eigen::Vector3d line = x[kPinkyMcp] - x[kIndexMcp];
    lam.push_back(1 - (x[kMiddleMcp] - x[kIndexMcp]).dot(line) / line.squaredNorm());
    rho.push_back(1 - (x[kRingMcp] - x[kIndexMcp]).dot(line) / line.squaredNorm());
    const Eigen::Vector3d normal = e2.cross(e5).normalized();
    const Eigen::Vector3d toward_fingers = line.normalized().cross(normal);
    off[0].push_back((x[kMiddleMcp] - x[kIndexMcp]).dot(toward_fingers));
    off[1].push_back((x[kMiddleMcp] - x[kIndexMcp]).dot(normal));
    off[2].push_back((x[kRingMcp] - x[kIndexMcp]).dot(toward_fingers));
    off[3].push_back((x[kRingMcp] - x[kIndexMcp]).dot(normal));
    for (int f = 0; f < kNumFingers; ++f) {
      Eigen::Vector3d prev = x[BaseJoint(f)];
      for (int b = 0; b < NumBones(f); ++b) {
        bones[f][b].push_back((x[ChainJoint(f, b + 1)] - prev).norm());
        prev = x[ChainJoint(f, b + 1)];
      }
    }
  }
  p.kappa_thumb = Median(kt);
  p.kappa_index = Median(ki);
  p.kappa_little = Median(kl);
  p.palm_angle = Median(ang);
  p.lambda = std::clamp(Median(lam), 0.02, 0.98);
  p.rho = std::clamp(Median(rho), 0.01, p.lambda - 0.01);
  p.middle_mcp_offset = Eigen::Vector2d(Median(off[0]), Median(off[1]));
  p.ring_mcp_offset = Eigen::Vector2d(Median(off[2]), Median(off[3]));
  // T_T's apex: the CMC in the palm's frame.
  {
    p.thumb_cmc = Eigen::Vector3d::Zero();
    const PalmShape palm0 = PalmShape::FromProfile(p);
    std::vector<double> c[3];
    for (const Keypoints3D& k : frames) {
      Eigen::Vector3d q[5];
      for (int i = 0; i < 5; ++i) q[i] = k.xyz[kPalmJoints[i]];
      Eigen::Matrix3d r;
      Eigen::Vector3d o;
      Kabsch(palm0.points.data(), q, 5, &r, &o);
      const Eigen::Vector3d h = r.transpose() * (k.xyz[kThumbCmc] - o);
      for (int i = 0; i < 3; ++i) c[i].push_back(h[i]);
    }
    p.thumb_cmc = Eigen::Vector3d(Median(c[0]), Median(c[1]), Median(c[2]));
  }
  for (int f = 0; f < kNumFingers; ++f) {
    for (int b = 0; b < NumBones(f); ++b) p.bone_length[f][b] = Median(bones[f][b]);
  }

  // With the palm fixed, the frame-dependent quantities whose typical value
  // is a user constant: thumb CMC in T_T's frame, thumb rest angles, and the
  // fingers' rest plane directions.
  const PalmShape palm = PalmShape::FromProfile(p);
  std::vector<double> taus, spreads;
  std::array<std::vector<double>, kNumFingers> dir_angle, dir_weight;
  for (const Keypoints3D& k : frames) {
    const Joints3& x = k.xyz;
    Eigen::Vector3d q[5];
    for (int i = 0; i < 5; ++i) q[i] = x[kPalmJoints[i]];
    Eigen::Matrix3d r;
    Eigen::Vector3d o;
    Kabsch(palm.points.data(), q, 5, &r, &o);
    auto to_hand = [&](const Eigen::Vector3d& v) -> Eigen::Vector3d { return r.transpose() * (v - o); };
    const Eigen::Vector3d dir = (to_hand(x[kThumbMcp]) - palm.cmc).normalized();
    double tau, spread;
    ThumbAnglesFromDirection(p, dir, &tau, &spread);
    taus.push_back(tau);
    spreads.push_back(spread);
    for (int f = 0; f < kNumFingers; ++f) {
      // Rest direction measured from the radial (profile rest 0) frame.
      HandProfile zero = p;
      zero.rest_direction[f] = 0;
      Eigen::Vector3d rest, normal;
      FingerRestFrameInHand(zero, palm, f, dir, &rest, &normal);
      const Eigen::Vector3d base_h =
          f == kThumb ? Eigen::Vector3d(palm.cmc + p.kappa_thumb * dir) : palm.points[f];
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (int b = 1; b <= NumBones(f); ++b) sum += to_hand(x[ChainJoint(f, b)]) - base_h;
      const Eigen::Vector3d in_plane = sum - sum.dot(normal) * normal;
      const Eigen::Vector3d side = normal.cross(rest);
      const double len = in_plane.norm();
      if (len < 1e-9) continue;
      double angle = std::atan2(in_plane.dot(side), in_plane.dot(rest));
      // A curled finger's chain sum can point backwards: fold as the
      // lifter does (the plane is the same).
      if (angle > std::numbers::pi / 2) angle -= std::numbers::pi;
      if (angle < -std::numbers::pi / 2) angle += std::numbers::pi;
      dir_angle[f].push_back(angle);
      dir_weight[f].push_back(len);
    }
  }
  // The thumb plane's tilt from T_T's normal (constraint (v)); the paper
  // fixes it at pi/8 but allows estimating it per user. Measured where the
  // thumb is bent enough to define its plane.
  {
    std::vector<double> tilts;
    for (const Keypoints3D& k : frames) {
      const Joints3& x = k.xyz;
      Eigen::Vector3d q[5];
      for (int i = 0; i < 5; ++i) q[i] = x[kPalmJoints[i]];
      Eigen::Matrix3d r;
      Eigen::Vector3d o;
      Kabsch(palm.points.data(), q, 5, &r, &o);
      auto to_hand = [&](const Eigen::Vector3d& v) -> Eigen::Vector3d { return r.transpose() * (v - o); };
      const Eigen::Vector3d mcp = to_hand(x[kThumbMcp]);
      const Eigen::Vector3d dir = (mcp - palm.cmc).normalized();
      const Eigen::Vector3d n_t = dir.cross(palm.u_root).normalized();
      const Eigen::Vector3d toward_index = n_t.cross(dir);
      Eigen::Vector3d n = (to_hand(x[kThumbIp]) - mcp).cross(to_hand(x[kThumbTip]) - mcp);
      const double bend = n.norm() / ((to_hand(x[kThumbIp]) - mcp).norm() *
                                      (to_hand(x[kThumbTip]) - mcp).norm() + 1e-12);
      if (bend < 0.2) continue;  // nearly straight: the plane is undefined
      n.normalize();
      // The plane contains the bending normal v_T; its normal is
      // perpendicular to v_T, i.e. v_T = n x (in-plane direction).
      const Eigen::Vector3d along = (to_hand(x[kThumbTip]) - mcp).normalized();
      Eigen::Vector3d v_t = n.cross(along);
      if (v_t.dot(n_t) < 0) v_t = -v_t;
      tilts.push_back(std::atan2(v_t.dot(toward_index), v_t.dot(n_t)));
    }
    if (tilts.size() >= 10) {
      p.limits.thumb_plane_tilt = std::clamp(Median(tilts), -1.2, 1.2);
    }
  }
  p.thumb_rest_tau = Median(taus);
  p.thumb_rest_spread = Median(spreads);
  for (int f = 0; f < kNumFingers; ++f) {
    p.rest_direction[f] = std::clamp(MeanAngle(dir_angle[f], dir_weight[f]), -std::numbers::pi / 2,
                                     std::numbers::pi / 2);
  }
  p.handedness = handedness;
  if (auto s = p.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("calibrate from 3D: the frames give an invalid profile: ", s.message()));
  }
  if (report != nullptr) {
    report->frames_used = static_cast<int>(frames.size());
    auto fitter = SkeletonFitter::Create(std::make_shared<const HandProfile>(p));
    if (!fitter.ok()) return fitter.status();
    double sq = 0;
    int count = 0;
    for (const Keypoints3D& k : frames_in) {
      if (k.present != kAllJointsMask) continue;
      auto fit = fitter->Fit(k);
      if (!fit.ok()) continue;
      for (int j = 0; j < kNumJoints; ++j) sq += (fit->joints[j] - k.xyz[j]).squaredNorm();
      count += kNumJoints;
    }
    report->rms_fit_error_m = std::sqrt(sq / std::max(1, count));
  }
  return p;
}

}  // namespace handlift
