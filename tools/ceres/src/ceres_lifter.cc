#include "handlift/ceres_lifter.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <numbers>
#include <vector>

#include <Eigen/SVD>
#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include "absl/strings/str_cat.h"

namespace handlift {
namespace {

// Parameter blocks, in the order every cost function takes them: R_hand as
// angle-axis, the wrist o, the thumb triangle (tau, spread), then one block
// per finger: gamma followed by its thetas.
constexpr int kRotationSize = 3;
constexpr int kWristSize = 3;
constexpr int kThumbSize = 2;
constexpr int FingerBlockSize(int f) { return 1 + NumBones(f); }
// Iteration cap of each digit's solve in the finger initialisation.
constexpr int kFingerInitIterations = 20;

constexpr std::array<int, 5> kPalmJoints = {kWrist, kIndexMcp, kMiddleMcp, kRingMcp, kPinkyMcp};

template <typename T>
using V3 = Eigen::Matrix<T, 3, 1>;

// The parts of the model that depend only on the profile (hand frame).
struct ModelConstants {
  explicit ModelConstants(const HandProfile& p)
      : profile(p), palm(PalmShape::FromProfile(p)) {
    for (int f = 1; f < kNumFingers; ++f) {
      // As FingerRestFrameInHand: the radial direction turned about v_P.
      const Eigen::Vector3d e3(0, 0, 1);
      const Eigen::Vector3d radial = palm.points[f].normalized();
      const double c = std::cos(p.rest_direction[f]), s = std::sin(p.rest_direction[f]);
      rest_direction[f] = radial * c + e3.cross(radial) * s + e3 * (e3.dot(radial) * (1 - c));
    }
  }
  const HandProfile& profile;
  PalmShape palm;
  std::array<Eigen::Vector3d, kNumFingers> rest_direction{};  // fingers 1..4
};

// Rotation of v about the unit axis a by angle t (Rodrigues).
template <typename T>
V3<T> Rotate(const V3<T>& a, const T& t, const V3<T>& v) {
  using std::cos;
  using std::sin;
  const T c = cos(t), s = sin(t);
  return v * c + a.cross(v) * s + a * (a.dot(v) * (T(1) - c));
}

// Forward kinematics in pieces, written once for doubles and Ceres jets:
// the same equations as handlift::ForwardKinematics (hand_model.cc), split
// so that each residual group is differentiated only with respect to the
// blocks it depends on (a finger's joints do not move with another finger).

// R_hand h + o.
template <typename T>
V3<T> ToCamera(const T* aa, const T* wrist, const V3<T>& h) {
  const T point[3] = {h.x(), h.y(), h.z()};
  T rotated[3];
  ceres::AngleAxisRotatePoint(aa, point, rotated);
  return V3<T>(rotated[0] + wrist[0], rotated[1] + wrist[1], rotated[2] + wrist[2]);
}

// Eq. (1): the chain of finger f from its base in its plane (direction,
// normal), hand frame; out[k] is ChainJoint(f, k + 1).
template <typename T>
void Chain(const HandProfile& p, int f, const V3<T>& base, const V3<T>& direction,
           const V3<T>& normal, const T* theta, V3<T>* out) {
  using std::cos;
  using std::sin;
  T phi(0), a(0), b(0);
  for (int k = 0; k < NumBones(f); ++k) {
    phi += theta[k];
    a += T(p.bone_length[f][k]) * cos(phi);
    b += T(p.bone_length[f][k]) * sin(phi);
    out[k] = base + direction * a + normal * b;
  }
}

// Fingers 1..4, hand frame: block = (gamma, theta...).
template <typename T>
void FingerHand(const ModelConstants& m, int f, const T* block, V3<T>* chain) {
  const V3<T> normal(T(0), T(0), T(1));
  const V3<T> direction = Rotate<T>(normal, block[0], m.rest_direction[f].cast<T>());
  Chain<T>(m.profile, f, m.palm.points[f].cast<T>(), direction, normal, block + 1, chain);
}

// The thumb, hand frame: its MCP from (tau, spread), then its chain.
template <typename T>
void ThumbHand(const ModelConstants& m, const T* thumb, const T* block, V3<T>* mcp,
               V3<T>* chain) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  const HandProfile& p = m.profile;
  const PalmShape& palm = m.palm;
  const T& tau = thumb[0];
  const T& spread = thumb[1];
  const V3<T> u_root = palm.u_root.cast<T>();
  const V3<T> thumb_dir =
      u_root * cos(spread) +
      (palm.radial_root.cast<T>() * cos(tau) + palm.normal_root.cast<T>() * sin(tau)) * sin(spread);
  *mcp = palm.cmc.cast<T>() + thumb_dir * T(p.kappa_thumb);
  V3<T> n_t = thumb_dir.cross(u_root);
  n_t /= sqrt(n_t.squaredNorm());
  const V3<T> toward_index = n_t.cross(thumb_dir);
  const double tilt = p.limits.thumb_plane_tilt;
  const V3<T> normal = n_t * T(std::cos(tilt)) + toward_index * T(std::sin(tilt));
  const V3<T> rest = Rotate<T>(normal, T(p.rest_direction[kThumb]), thumb_dir);
  const V3<T> direction = Rotate<T>(normal, block[0], rest);
  Chain<T>(p, kThumb, *mcp, direction, normal, block + 1, chain);
}

// All 21 joints, camera frame, right-hand model.
template <typename T>
void ModelJoints(const ModelConstants& m, const T* aa, const T* wrist, const T* thumb,
                 const T* const* finger, std::array<V3<T>, kNumJoints>* out) {
  std::array<V3<T>, kNumJoints>& h = *out;  // hand frame first
  h[kWrist] = m.palm.points[0].cast<T>();
  h[kIndexMcp] = m.palm.points[1].cast<T>();
  h[kMiddleMcp] = m.palm.points[2].cast<T>();
  h[kRingMcp] = m.palm.points[3].cast<T>();
  h[kPinkyMcp] = m.palm.points[4].cast<T>();
  h[kThumbCmc] = m.palm.cmc.cast<T>();
  ThumbHand<T>(m, thumb, finger[kThumb], &h[kThumbMcp], &h[kThumbIp]);
  for (int f = 1; f < kNumFingers; ++f) FingerHand<T>(m, f, finger[f], &h[ChainJoint(f, 1)]);
  for (int i = 0; i < kNumJoints; ++i) h[i] = ToCamera<T>(aa, wrist, h[i]);
}

// What the residuals compare with: the used joints' pixels (mirrored for a
// left hand) and sqrt(confidence) weights.
struct Observed {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  std::vector<int> joints;
  std::vector<Eigen::Vector2d> px;
  std::vector<double> sqrt_w;
};

// Projection residuals of the joints in `obs`; false (an invalid step for
// Ceres) when a joint is not in front of the camera.
template <typename T>
bool ProjectResiduals(const Observed& obs, const std::array<V3<T>, kNumJoints>& joints,
                      const std::vector<int>& which, T* residuals) {
  for (size_t i = 0; i < which.size(); ++i) {
    const size_t k = static_cast<size_t>(which[i]);
    const V3<T>& q = joints[obs.joints[k]];
    if (!(q.z() > T(1e-4))) return false;
    const T u = T(obs.fx) * q.x() / q.z() + T(obs.cx);
    const T v = T(obs.fy) * q.y() / q.z() + T(obs.cy);
    residuals[2 * i] = T(obs.sqrt_w[k]) * (u - T(obs.px[k].x()));
    residuals[2 * i + 1] = T(obs.sqrt_w[k]) * (v - T(obs.px[k].y()));
  }
  return true;
}

// The same residuals through handlift::ForwardKinematics, for numeric
// differentiation.
struct NumericReprojectionCost {
  NumericReprojectionCost(const ModelConstants* m, const Observed* o) : model(m), obs(o) {
    for (size_t i = 0; i < o->joints.size(); ++i) all.push_back(static_cast<int>(i));
  }
  bool operator()(const double* aa, const double* wrist, const double* thumb, const double* f0,
                  const double* f1, const double* f2, const double* f3, const double* f4,
                  double* residuals) const {
    const double* fingers[kNumFingers] = {f0, f1, f2, f3, f4};
    HandPose pose;
    ceres::AngleAxisToRotationMatrix(aa, ceres::ColumnMajorAdapter3x3(pose.hand_rotation.data()));
    pose.wrist = Eigen::Vector3d(wrist[0], wrist[1], wrist[2]);
    pose.thumb_tau = thumb[0];
    pose.thumb_spread = thumb[1];
    for (int f = 0; f < kNumFingers; ++f) {
      pose.gamma[f] = fingers[f][0];
      for (int k = 0; k < NumBones(f); ++k) pose.theta[f][k] = fingers[f][1 + k];
    }
    const Joints3 j = ForwardKinematics(model->profile, pose);
    std::array<V3<double>, kNumJoints> joints;
    for (int i = 0; i < kNumJoints; ++i) joints[i] = j[i];
    return ProjectResiduals<double>(*obs, joints, all, residuals);
  }
  const ModelConstants* model;
  const Observed* obs;
  std::vector<int> all;
};

// Indices into Observed of the used joints among `joints`.
std::vector<int> Used(const Observed& obs, std::initializer_list<int> joints) {
  std::vector<int> out;
  for (size_t i = 0; i < obs.joints.size(); ++i) {
    if (std::find(joints.begin(), joints.end(), obs.joints[i]) != joints.end()) {
      out.push_back(static_cast<int>(i));
    }
  }
  return out;
}

// Reprojection of the rigid palm joints (wrist, finger MCPs, CMC when used):
// blocks (R_hand, o). Alone it is the first stage, 6 unknowns.
struct PalmCost {
  PalmCost(const ModelConstants* m, const Observed* o)
      : model(m), obs(o),
        used(Used(*o, {kWrist, kIndexMcp, kMiddleMcp, kRingMcp, kPinkyMcp, kThumbCmc})) {}
  template <typename T>
  bool operator()(const T* aa, const T* wrist, T* residuals) const {
    std::array<V3<T>, kNumJoints> joints;
    joints[kWrist] = ToCamera<T>(aa, wrist, model->palm.points[0].cast<T>());
    joints[kIndexMcp] = ToCamera<T>(aa, wrist, model->palm.points[1].cast<T>());
    joints[kMiddleMcp] = ToCamera<T>(aa, wrist, model->palm.points[2].cast<T>());
    joints[kRingMcp] = ToCamera<T>(aa, wrist, model->palm.points[3].cast<T>());
    joints[kPinkyMcp] = ToCamera<T>(aa, wrist, model->palm.points[4].cast<T>());
    joints[kThumbCmc] = ToCamera<T>(aa, wrist, model->palm.cmc.cast<T>());
    return ProjectResiduals<T>(*obs, joints, used, residuals);
  }
  const ModelConstants* model;
  const Observed* obs;
  std::vector<int> used;
};

// The thumb's MCP, IP and tip: blocks (R_hand, o, (tau, spread), thumb).
struct ThumbCost {
  ThumbCost(const ModelConstants* m, const Observed* o)
      : model(m), obs(o), used(Used(*o, {kThumbMcp, kThumbIp, kThumbTip})) {}
  template <typename T>
  bool operator()(const T* aa, const T* wrist, const T* thumb, const T* block,
                  T* residuals) const {
    std::array<V3<T>, kNumJoints> joints;
    ThumbHand<T>(*model, thumb, block, &joints[kThumbMcp], &joints[kThumbIp]);
    for (int j = kThumbMcp; j <= kThumbTip; ++j) joints[j] = ToCamera<T>(aa, wrist, joints[j]);
    return ProjectResiduals<T>(*obs, joints, used, residuals);
  }
  const ModelConstants* model;
  const Observed* obs;
  std::vector<int> used;
};

// Finger f's PIP, DIP and tip: blocks (R_hand, o, finger f).
struct FingerCost {
  FingerCost(const ModelConstants* m, const Observed* o, int finger)
      : model(m), obs(o), f(finger),
        used(Used(*o, {ChainJoint(finger, 1), ChainJoint(finger, 2), ChainJoint(finger, 3)})) {}
  template <typename T>
  bool operator()(const T* aa, const T* wrist, const T* block, T* residuals) const {
    std::array<V3<T>, kNumJoints> joints;
    const int first = ChainJoint(f, 1);
    FingerHand<T>(*model, f, block, &joints[first]);
    for (int j = first; j < first + NumBones(f); ++j) joints[j] = ToCamera<T>(aa, wrist, joints[j]);
    return ProjectResiduals<T>(*obs, joints, used, residuals);
  }
  const ModelConstants* model;
  const Observed* obs;
  int f;
  std::vector<int> used;
};

// prior_px * (gamma, theta...) of one finger.
template <int N>
struct PriorCost {
  explicit PriorCost(double w) : weight(w) {}
  template <typename T>
  bool operator()(const T* block, T* residuals) const {
    for (int i = 0; i < N; ++i) residuals[i] = T(weight) * block[i];
    return true;
  }
  double weight;
};

// All unknowns of one solve, laid out as Ceres blocks.
struct Params {
  std::array<double, kRotationSize> rotation{};
  std::array<double, kWristSize> wrist{};
  std::array<double, kThumbSize> thumb{};
  std::array<std::array<double, 4>, kNumFingers> finger{};

  static Params FromPose(const HandPose& pose) {
    Params p;
    const Eigen::Matrix3d r = pose.hand_rotation;
    ceres::RotationMatrixToAngleAxis(ceres::ColumnMajorAdapter3x3(r.data()), p.rotation.data());
    for (int i = 0; i < 3; ++i) p.wrist[i] = pose.wrist[i];
    p.thumb = {pose.thumb_tau, pose.thumb_spread};
    for (int f = 0; f < kNumFingers; ++f) {
      p.finger[f][0] = pose.gamma[f];
      for (int k = 0; k < NumBones(f); ++k) p.finger[f][1 + k] = pose.theta[f][k];
    }
    return p;
  }
  HandPose ToPose() const {
    HandPose pose;
    ceres::AngleAxisToRotationMatrix(rotation.data(),
                                     ceres::ColumnMajorAdapter3x3(pose.hand_rotation.data()));
    pose.wrist = Eigen::Vector3d(wrist[0], wrist[1], wrist[2]);
    pose.thumb_tau = thumb[0];
    pose.thumb_spread = thumb[1];
    for (int f = 0; f < kNumFingers; ++f) {
      pose.gamma[f] = finger[f][0];
      for (int k = 0; k < NumBones(f); ++k) pose.theta[f][k] = finger[f][1 + k];
    }
    return pose;
  }
};

ceres::Solver::Options SolverOptions(const CeresLifterOptions& o) {
  ceres::Solver::Options s;
  s.minimizer_type = ceres::TRUST_REGION;
  s.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  s.linear_solver_type = ceres::DENSE_QR;
  s.max_num_iterations = o.max_iterations;
  s.function_tolerance = o.function_tolerance;
  s.gradient_tolerance = o.gradient_tolerance;
  s.parameter_tolerance = o.parameter_tolerance;
  s.num_threads = 1;
  s.logging_type = ceres::SILENT;
  s.minimizer_progress_to_stdout = false;
  return s;
}

// Weak-perspective (scaled orthographic) pose of the planar palm from the
// normalised image points of the wrist and finger MCPs: the affine map from
// the palm plane to the image is z0^-1 times the top-left 2x2 block B of
// R_hand; B's larger singular value is 1, which fixes z0, and B's columns
// complete to R_hand's first two up to one sign: the two mirror solutions.
// Returns how many candidates it wrote (0 for a degenerate palm).
int WeakPerspectivePalm(const ModelConstants& m, const Observed& obs, Params* out) {
  Eigen::Vector2d mi[5], pi[5];
  double w[5];
  int n = 0;
  for (int i = 0; i < 5; ++i) {
    const auto it = std::find(obs.joints.begin(), obs.joints.end(), kPalmJoints[i]);
    if (it == obs.joints.end()) return 0;
    const size_t k = static_cast<size_t>(it - obs.joints.begin());
    mi[n] = Eigen::Vector2d((obs.px[k].x() - obs.cx) / obs.fx, (obs.px[k].y() - obs.cy) / obs.fy);
    pi[n] = m.palm.points[i].head<2>();
    w[n] = obs.sqrt_w[k] * obs.sqrt_w[k];
    ++n;
  }
  Eigen::Vector2d mbar = Eigen::Vector2d::Zero(), pbar = Eigen::Vector2d::Zero();
  double wsum = 0;
  for (int i = 0; i < n; ++i) {
    mbar += w[i] * mi[i];
    pbar += w[i] * pi[i];
    wsum += w[i];
  }
  mbar /= wsum;
  pbar /= wsum;
  Eigen::Matrix2d spp = Eigen::Matrix2d::Zero(), smp = Eigen::Matrix2d::Zero();
  for (int i = 0; i < n; ++i) {
    spp += w[i] * (pi[i] - pbar) * (pi[i] - pbar).transpose();
    smp += w[i] * (mi[i] - mbar) * (pi[i] - pbar).transpose();
  }
  if (std::abs(spp.determinant()) < 1e-16) return 0;
  const Eigen::Matrix2d a = smp * spp.inverse();
  Eigen::JacobiSVD<Eigen::Matrix2d> svd(a);
  const double s1 = svd.singularValues()(0);
  if (!(s1 > 1e-9) || !std::isfinite(s1)) return 0;
  const double z0 = 1.0 / s1;
  const Eigen::Matrix2d b = z0 * a;
  const double r31 = std::sqrt(std::max(0.0, 1 - b.col(0).squaredNorm()));
  double r32 = std::sqrt(std::max(0.0, 1 - b.col(1).squaredNorm()));
  // Orthogonal columns: b1.b2 + r31 r32 = 0.
  if (b.col(0).dot(b.col(1)) * r31 > 0) r32 = -r32;
  for (int sol = 0; sol < 2; ++sol) {
    const double sign = sol == 0 ? 1.0 : -1.0;
    Eigen::Vector3d e1(b(0, 0), b(1, 0), sign * r31), e2(b(0, 1), b(1, 1), sign * r32);
    e1.normalize();
    e2 = (e2 - e2.dot(e1) * e1).normalized();
    Eigen::Matrix3d r;
    r.col(0) = e1;
    r.col(1) = e2;
    r.col(2) = e1.cross(e2);
    HandPose pose;
    pose.hand_rotation = r;
    pose.wrist = z0 * Eigen::Vector3d(mbar.x(), mbar.y(), 1.0) - r * Eigen::Vector3d(pbar.x(), pbar.y(), 0);
    out[sol] = Params::FromPose(pose);
  }
  return 2;
}

// Clamps into [lo, hi] (the initial point must be feasible for Ceres).
double Clamp(double v, double lo, double hi) { return std::min(hi, std::max(lo, v)); }

struct Solved {
  Params params;
  double cost = std::numeric_limits<double>::infinity();
  int iterations = 0;
};

Solved SolvePalm(const ModelConstants& m, const Observed& obs, const Params& start,
                 const ceres::Solver::Options& options) {
  Solved s;
  s.params = start;
  auto* functor = new PalmCost(&m, &obs);
  const int residuals = 2 * static_cast<int>(functor->used.size());
  ceres::Problem problem;
  problem.AddResidualBlock(
      new ceres::AutoDiffCostFunction<PalmCost, ceres::DYNAMIC, kRotationSize, kWristSize>(
          functor, residuals),
      nullptr, s.params.rotation.data(), s.params.wrist.data());
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  s.iterations = static_cast<int>(summary.iterations.size());
  if (summary.IsSolutionUsable() && std::isfinite(summary.final_cost) && s.params.wrist[2] > 0) {
    s.cost = summary.final_cost;
  }
  return s;
}

Solved SolveFull(const ModelConstants& m, const Observed& obs, const Params& start,
                 const CeresLifterOptions& o, const ceres::Solver::Options& options) {
  const ModelLimits& l = m.profile.limits;
  Solved s;
  s.params = start;
  Params& p = s.params;
  p.thumb[0] = Clamp(p.thumb[0], l.tau_min, l.tau_max);
  p.thumb[1] = Clamp(p.thumb[1], l.thumb_spread_min, l.thumb_spread_max);
  for (int f = 0; f < kNumFingers; ++f) {
    p.finger[f][0] = Clamp(p.finger[f][0], l.gamma_min, l.gamma_max);
    for (int k = 0; k < NumBones(f); ++k) {
      p.finger[f][1 + k] = Clamp(p.finger[f][1 + k], l.theta_min[f][k], l.theta_max[f][k]);
    }
  }
  ceres::Problem problem;
  if (o.numeric_derivatives) {
    // One residual block through handlift::ForwardKinematics itself.
    std::vector<double*> blocks = {p.rotation.data(), p.wrist.data(), p.thumb.data()};
    for (int f = 0; f < kNumFingers; ++f) blocks.push_back(p.finger[f].data());
    problem.AddResidualBlock(
        new ceres::NumericDiffCostFunction<NumericReprojectionCost, ceres::CENTRAL,
                                           ceres::DYNAMIC, kRotationSize, kWristSize, kThumbSize,
                                           FingerBlockSize(0), FingerBlockSize(1),
                                           FingerBlockSize(2), FingerBlockSize(3),
                                           FingerBlockSize(4)>(
            new NumericReprojectionCost(&m, &obs), ceres::TAKE_OWNERSHIP,
            2 * static_cast<int>(obs.joints.size())),
        nullptr, blocks);
  } else {
    auto* palm = new PalmCost(&m, &obs);
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<PalmCost, ceres::DYNAMIC, kRotationSize, kWristSize>(
            palm, 2 * static_cast<int>(palm->used.size())),
        nullptr, p.rotation.data(), p.wrist.data());
    auto* thumb = new ThumbCost(&m, &obs);
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<ThumbCost, ceres::DYNAMIC, kRotationSize, kWristSize,
                                        kThumbSize, FingerBlockSize(kThumb)>(
            thumb, 2 * static_cast<int>(thumb->used.size())),
        nullptr, p.rotation.data(), p.wrist.data(), p.thumb.data(), p.finger[kThumb].data());
    for (int f = 1; f < kNumFingers; ++f) {
      auto* finger = new FingerCost(&m, &obs, f);
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<FingerCost, ceres::DYNAMIC, kRotationSize, kWristSize,
                                          FingerBlockSize(1)>(
              finger, 2 * static_cast<int>(finger->used.size())),
          nullptr, p.rotation.data(), p.wrist.data(), p.finger[f].data());
    }
  }
  if (o.prior_px > 0) {
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<PriorCost<3>, 3, 3>(new PriorCost<3>(o.prior_px)), nullptr,
        p.finger[kThumb].data());
    for (int f = 1; f < kNumFingers; ++f) {
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<PriorCost<4>, 4, 4>(new PriorCost<4>(o.prior_px)),
          nullptr, p.finger[f].data());
    }
  }
  problem.SetParameterLowerBound(p.thumb.data(), 0, l.tau_min);
  problem.SetParameterUpperBound(p.thumb.data(), 0, l.tau_max);
  problem.SetParameterLowerBound(p.thumb.data(), 1, l.thumb_spread_min);
  problem.SetParameterUpperBound(p.thumb.data(), 1, l.thumb_spread_max);
  for (int f = 0; f < kNumFingers; ++f) {
    problem.SetParameterLowerBound(p.finger[f].data(), 0, l.gamma_min);
    problem.SetParameterUpperBound(p.finger[f].data(), 0, l.gamma_max);
    for (int k = 0; k < NumBones(f); ++k) {
      problem.SetParameterLowerBound(p.finger[f].data(), 1 + k, l.theta_min[f][k]);
      problem.SetParameterUpperBound(p.finger[f].data(), 1 + k, l.theta_max[f][k]);
    }
  }
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  s.iterations = static_cast<int>(summary.iterations.size());
  if (summary.IsSolutionUsable() && std::isfinite(summary.final_cost)) s.cost = summary.final_cost;
  return s;
}

// Starts the thumb and every finger from the palm pose `p`: each digit on
// its own (the palm held), from finger_starts evenly spread bends (all its
// joints at the same fraction of their range; the first is initial_theta),
// keeping the lowest cost. Fingers are independent given the palm, so this
// is a cheap multi-start that keeps the joint solve out of the local minima
// a curled finger has when started straight. Returns the iterations spent.
int InitialiseFingers(const ModelConstants& m, const Observed& obs, const CeresLifterOptions& o,
                      const ceres::Solver::Options& options, Params* p) {
  const HandProfile& profile = m.profile;
  const ModelLimits& l = profile.limits;
  int iterations = 0;
  // Only a start: the joint solve refines it.
  ceres::Solver::Options init = options;
  init.max_num_iterations = std::min(options.max_num_iterations, kFingerInitIterations);
  p->thumb = {Clamp(profile.thumb_rest_tau, l.tau_min, l.tau_max),
              Clamp(profile.thumb_rest_spread, l.thumb_spread_min, l.thumb_spread_max)};
  for (int f = 0; f < kNumFingers; ++f) {
    double best_cost = std::numeric_limits<double>::infinity();
    std::array<double, 4> best_block{};
    std::array<double, kThumbSize> best_thumb = p->thumb;
    for (int start = 0; start < o.finger_starts; ++start) {
      std::array<double, 4> block{};
      std::array<double, kThumbSize> thumb = p->thumb;
      block[0] = Clamp(0.0, l.gamma_min, l.gamma_max);
      for (int k = 0; k < NumBones(f); ++k) {
        const double lo = l.theta_min[f][k], hi = l.theta_max[f][k];
        const double frac = o.finger_starts == 1 ? 0.0 : (0.1 + 0.7 * start / (o.finger_starts - 1));
        block[1 + k] = Clamp(start == 0 ? o.initial_theta : lo + frac * (hi - lo), lo, hi);
      }
      Params q = *p;
      ceres::Problem problem;
      if (f == kThumb) {
        auto* cost = new ThumbCost(&m, &obs);
        problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<ThumbCost, ceres::DYNAMIC, kRotationSize, kWristSize,
                                            kThumbSize, FingerBlockSize(kThumb)>(
                cost, 2 * static_cast<int>(cost->used.size())),
            nullptr, q.rotation.data(), q.wrist.data(), thumb.data(), block.data());
        problem.SetParameterLowerBound(thumb.data(), 0, l.tau_min);
        problem.SetParameterUpperBound(thumb.data(), 0, l.tau_max);
        problem.SetParameterLowerBound(thumb.data(), 1, l.thumb_spread_min);
        problem.SetParameterUpperBound(thumb.data(), 1, l.thumb_spread_max);
      } else {
        auto* cost = new FingerCost(&m, &obs, f);
        if (cost->used.empty()) {
          delete cost;
          break;
        }
        problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<FingerCost, ceres::DYNAMIC, kRotationSize, kWristSize,
                                            FingerBlockSize(1)>(
                cost, 2 * static_cast<int>(cost->used.size())),
            nullptr, q.rotation.data(), q.wrist.data(), block.data());
      }
      problem.SetParameterBlockConstant(q.rotation.data());
      problem.SetParameterBlockConstant(q.wrist.data());
      if (o.prior_px > 0 && f == kThumb) {
        problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<PriorCost<3>, 3, 3>(new PriorCost<3>(o.prior_px)),
            nullptr, block.data());
      } else if (o.prior_px > 0) {
        problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<PriorCost<4>, 4, 4>(new PriorCost<4>(o.prior_px)),
            nullptr, block.data());
      }
      problem.SetParameterLowerBound(block.data(), 0, l.gamma_min);
      problem.SetParameterUpperBound(block.data(), 0, l.gamma_max);
      for (int k = 0; k < NumBones(f); ++k) {
        problem.SetParameterLowerBound(block.data(), 1 + k, l.theta_min[f][k]);
        problem.SetParameterUpperBound(block.data(), 1 + k, l.theta_max[f][k]);
      }
      ceres::Solver::Summary summary;
      ceres::Solve(init, &problem, &summary);
      iterations += static_cast<int>(summary.iterations.size());
      if (summary.IsSolutionUsable() && summary.final_cost < best_cost) {
        best_cost = summary.final_cost;
        best_block = block;
        best_thumb = thumb;
      }
    }
    if (std::isfinite(best_cost)) {
      p->finger[f] = best_block;
      if (f == kThumb) p->thumb = best_thumb;
    } else {
      p->finger[f] = {0, o.initial_theta, o.initial_theta, o.initial_theta};
    }
  }
  return iterations;
}

bool AtBound(double v, double lo, double hi) {
  constexpr double kEps = 1e-7;
  return v <= lo + kEps || v >= hi - kEps;
}

}  // namespace

absl::StatusOr<CeresLifter> CeresLifter::Create(std::shared_ptr<const HandProfile> profile,
                                                const CeresLifterOptions& options) {
  if (profile == nullptr) return absl::InvalidArgumentError("profile: null");
  if (absl::Status s = profile->Validate(); !s.ok()) return s;
  if (options.full_starts < 1 || options.full_starts > 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("full_starts: must be 1 or 2, got ", options.full_starts));
  }
  if (!(options.prior_px >= 0) || !std::isfinite(options.prior_px)) {
    return absl::InvalidArgumentError("prior_px: must be finite and >= 0");
  }
  if (options.max_iterations < 1) {
    return absl::InvalidArgumentError("max_iterations: must be >= 1");
  }
  if (options.finger_starts < 1 || options.finger_starts > 8) {
    return absl::InvalidArgumentError(
        absl::StrCat("finger_starts: must be in 1..8, got ", options.finger_starts));
  }
  if (!std::isfinite(options.initial_theta)) {
    return absl::InvalidArgumentError("initial_theta: must be finite");
  }
  return CeresLifter(std::move(profile), options);
}

absl::StatusOr<LiftResult> CeresLifter::Lift(const Keypoints2D& keypoints,
                                             const CameraIntrinsics& camera,
                                             const HandPose* warm_start) const {
  if (absl::Status s = camera.Validate(); !s.ok()) return s;
  for (int j : kRequiredJoints) {
    if (!keypoints.Has(j)) {
      return absl::InvalidArgumentError(
          absl::StrCat("keypoints: required joint ", j, " (", JointName(j), ") is missing"));
    }
  }
  const bool left = profile_->handedness == Handedness::kLeft;
  const JointMask use = options_.use_all_joints ? kAllJointsMask : RequiredJointsMask();
  Observed obs;
  obs.fx = camera.fx;
  obs.fy = camera.fy;
  obs.cx = camera.cx;
  obs.cy = camera.cy;
  for (int j = 0; j < kNumJoints; ++j) {
    if (!keypoints.Has(j)) continue;
    const Eigen::Vector2d& p = keypoints.px[j];
    const float conf = keypoints.confidence[j];
    if (!p.allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("keypoints: joint ", j, " (", JointName(j),
                                                     ") has a non-finite coordinate"));
    }
    if (!std::isfinite(conf) || conf < 0 || conf > 1) {
      return absl::InvalidArgumentError(absl::StrCat("keypoints: joint ", j, " (", JointName(j),
                                                     ") confidence must be in [0, 1], got ", conf));
    }
    if (((use >> j) & 1u) == 0) continue;
    obs.joints.push_back(j);
    // A left hand is lifted as the right hand of the mirrored image.
    obs.px.push_back(left ? Eigen::Vector2d(2 * camera.cx - p.x(), p.y()) : p);
    obs.sqrt_w.push_back(std::sqrt(std::max(1e-3, static_cast<double>(conf))));
  }

  const ModelConstants model(*profile_);
  const ceres::Solver::Options solver = SolverOptions(options_);
  const ModelLimits& l = profile_->limits;
  int iterations = 0;

  // Palm candidates: the warm start (if any), then the refined
  // weak-perspective mirror pair, best palm cost first.
  std::vector<Params> starts;
  if (warm_start != nullptr) starts.push_back(Params::FromPose(*warm_start));
  Params weak[2];
  const int nweak = WeakPerspectivePalm(model, obs, weak);
  std::vector<Solved> palms;
  for (int i = 0; i < nweak; ++i) {
    Solved s = SolvePalm(model, obs, weak[i], solver);
    iterations += s.iterations;
    if (std::isfinite(s.cost)) palms.push_back(s);
  }
  if (palms.empty()) {
    // Degenerate palm: face the camera at the wrist's ray, 0.5 m away.
    Params p;
    const auto it = std::find(obs.joints.begin(), obs.joints.end(), kWrist);
    const Eigen::Vector3d ray = camera.Ray(obs.px[static_cast<size_t>(it - obs.joints.begin())]);
    p.rotation = {std::numbers::pi, 0, 0};  // palm normal toward the camera
    for (int i = 0; i < 3; ++i) p.wrist[i] = 0.5 * ray[i];
    Solved s = SolvePalm(model, obs, p, solver);
    iterations += s.iterations;
    palms.push_back(std::isfinite(s.cost) ? s : Solved{p, 0, 0});
  }
  std::sort(palms.begin(), palms.end(),
            [](const Solved& a, const Solved& b) { return a.cost < b.cost; });
  for (size_t i = 0; i < palms.size() && static_cast<int>(i) < options_.full_starts; ++i) {
    Params p = palms[i].params;
    iterations += InitialiseFingers(model, obs, options_, solver, &p);
    starts.push_back(p);
  }

  Solved best;
  double runner_up = std::numeric_limits<double>::infinity();
  int weak_solves = 0;
  for (size_t i = 0; i < starts.size(); ++i) {
    Solved s = SolveFull(model, obs, starts[i], options_, solver);
    iterations += s.iterations;
    const bool from_weak = warm_start == nullptr || i > 0;
    if (from_weak) ++weak_solves;
    if (s.cost < best.cost) {
      runner_up = best.cost;
      best = s;
    } else {
      runner_up = std::min(runner_up, s.cost);
    }
  }
  if (!std::isfinite(best.cost)) {
    return absl::InternalError("ceres lift: no start converged to a pose in front of the camera");
  }

  LiftResult r;
  r.pose = best.params.ToPose();
  r.joints = ForwardKinematics(*profile_, r.pose);
  r.hand_rotation = r.pose.hand_rotation;
  r.relative_rotation = RelativeRotation(*profile_, r.pose);
  r.wrist = r.pose.wrist;
  r.iterations = iterations;
  double sq = 0;
  for (size_t k = 0; k < obs.joints.size(); ++k) {
    sq += (camera.Project(r.joints[obs.joints[k]]) - obs.px[k]).squaredNorm();
  }
  r.residual_px = std::sqrt(sq / static_cast<double>(std::max<size_t>(1, obs.joints.size())));
  if (weak_solves >= 2 && std::isfinite(runner_up) &&
      runner_up < options_.flip_ratio * best.cost + 1e-6) {
    r.flags |= kPalmFlipAmbiguous;
  }
  if (r.residual_px > 1.0) {
    bool bound = AtBound(r.pose.thumb_tau, l.tau_min, l.tau_max) ||
                 AtBound(r.pose.thumb_spread, l.thumb_spread_min, l.thumb_spread_max);
    for (int f = 0; f < kNumFingers; ++f) {
      bound = bound || AtBound(r.pose.gamma[f], l.gamma_min, l.gamma_max);
      for (int k = 0; k < NumBones(f); ++k) {
        // theta at its minimum (0 by default) is a straight joint, not a
        // sign of non-compliant input.
        bound = bound || r.pose.theta[f][k] >= l.theta_max[f][k] - 1e-7;
      }
    }
    if (bound) r.flags |= kHitLimits;
  }
  if (left) {
    MirrorJoints(&r.joints);
    r.hand_rotation = MirrorRotation(r.hand_rotation);
    r.relative_rotation = MirrorRotation(r.relative_rotation);
    r.wrist = MirrorX(r.wrist);
  }
  return r;
}

Joints3 CeresModelForwardKinematics(const HandProfile& profile, const HandPose& pose) {
  const ModelConstants model(profile);
  const Params p = Params::FromPose(pose);
  const double* fingers[kNumFingers];
  for (int f = 0; f < kNumFingers; ++f) fingers[f] = p.finger[f].data();
  std::array<V3<double>, kNumJoints> joints;
  ModelJoints<double>(model, p.rotation.data(), p.wrist.data(), p.thumb.data(), fingers, &joints);
  Joints3 out;
  for (int i = 0; i < kNumJoints; ++i) out[i] = joints[i];
  return out;
}

}  // namespace handlift
