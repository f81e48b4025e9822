#include "handlift/core/hand_model.h"

#include <algorithm>
#include <cmath>

#include "fast_math.h"

namespace handlift {
namespace {

// Rotation about axis `a` (unit) by angle t, applied to v (Rodrigues).
Eigen::Vector3d Rotate(const Eigen::Vector3d& a, double t, const Eigen::Vector3d& v) {
  const double c = std::cos(t), s = std::sin(t);
  return v * c + a.cross(v) * s + a * (a.dot(v) * (1 - c));
}

}  // namespace

PalmShape PalmShape::FromProfile(const HandProfile& p) {
  PalmShape s;
  const double h = 0.5 * p.palm_angle;
  s.u_index = Eigen::Vector3d(std::sin(h), std::cos(h), 0.0);
  s.u_little = Eigen::Vector3d(-std::sin(h), std::cos(h), 0.0);
  const Eigen::Vector3d x2 = p.kappa_index * s.u_index;
  const Eigen::Vector3d x5 = p.kappa_little * s.u_little;
  s.points[0] = Eigen::Vector3d::Zero();
  s.points[1] = x2;
  const Eigen::Vector3d e3(0, 0, 1);
  const Eigen::Vector3d toward_fingers = (x5 - x2).normalized().cross(e3);
  s.points[2] = p.lambda * x2 + (1 - p.lambda) * x5 + p.middle_mcp_offset.x() * toward_fingers +
                p.middle_mcp_offset.y() * e3;
  s.points[3] = p.rho * x2 + (1 - p.rho) * x5 + p.ring_mcp_offset.x() * toward_fingers +
                p.ring_mcp_offset.y() * e3;
  s.points[4] = x5;
  s.cmc = p.thumb_cmc;
  s.u_root = (x2 - s.cmc).normalized();
  s.normal_root = (e3 - e3.dot(s.u_root) * s.u_root).normalized();
  // Radial side: for the paper's apex (cmc = 0) this is (cos, -sin, 0) of
  // half the palm angle, the in-plane perpendicular of u_I.
  s.radial_root = s.u_root.cross(s.normal_root);
  for (int f = kIndex; f < kNumFingers; ++f) {
    s.finger_rest[f] = Rotate(e3, p.rest_direction[f], s.points[f].normalized());
  }
  s.finger_rest[kThumb] = Eigen::Vector3d::Zero();
  s.thumb_rest_cos = std::cos(p.rest_direction[kThumb]);
  s.thumb_rest_sin = std::sin(p.rest_direction[kThumb]);
  s.tilt_cos = std::cos(p.limits.thumb_plane_tilt);
  s.tilt_sin = std::sin(p.limits.thumb_plane_tilt);
  return s;
}

Eigen::Vector3d ThumbDirection(const PalmShape& palm, double tau, double spread) {
  const internal::SinCos s = internal::FastSinCos(spread), t = internal::FastSinCos(tau);
  return s.cos * palm.u_root + s.sin * (t.cos * palm.radial_root + t.sin * palm.normal_root);
}

Eigen::Vector3d ThumbDirectionInHand(const HandProfile& profile, double tau, double spread) {
  return ThumbDirection(PalmShape::FromProfile(profile), tau, spread);
}

void ThumbAnglesFromDirection(const HandProfile& profile, const Eigen::Vector3d& dir,
                              double* tau, double* spread) {
  ThumbAnglesFromDirection(PalmShape::FromProfile(profile), dir, tau, spread);
}

void ThumbAnglesFromDirection(const PalmShape& palm, const Eigen::Vector3d& dir, double* tau,
                              double* spread) {
  const Eigen::Vector3d d = dir.normalized();
  const double c = d.dot(palm.u_root);
  const Eigen::Vector3d w = d - c * palm.u_root;
  *spread = std::atan2(w.norm(), c);
  *tau = std::atan2(w.dot(palm.normal_root), w.dot(palm.radial_root));
}

Eigen::Matrix3d RelativeRotation(const HandProfile& profile, const HandPose& pose) {
  return RelativeRotation(profile, PalmShape::FromProfile(profile), pose);
}

Eigen::Matrix3d RelativeRotation(const HandProfile& profile, const PalmShape& palm,
                                 const HandPose& pose) {
  auto r = [&](double tau, double spread) {
    // Spread turns u_root toward radial_root, tau about u_root toward v_P.
    const Eigen::Matrix3d r_tau = Eigen::AngleAxisd(-tau, palm.u_root).toRotationMatrix();
    const Eigen::Matrix3d r_spread =
        Eigen::AngleAxisd(-spread, palm.normal_root).toRotationMatrix();
    return Eigen::Matrix3d(r_tau * r_spread);
  };
  return r(pose.thumb_tau, pose.thumb_spread) *
         r(profile.thumb_rest_tau, profile.thumb_rest_spread).transpose();
}

void FingerRestFrameInHand(const HandProfile&, const PalmShape& palm, int f,
                           const Eigen::Vector3d& thumb_dir, Eigen::Vector3d* rest_direction,
                           Eigen::Vector3d* normal) {
  if (f == kThumb) {
    // T_T's palm-side normal, then v_T tilted from it toward the index side
    // by constraint (v). The thumb edge is perpendicular to both, so it is
    // the rest direction as it stands (turned by the profile's rest angle).
    const Eigen::Vector3d n_t = thumb_dir.cross(palm.u_root).normalized();
    const Eigen::Vector3d toward_index = n_t.cross(thumb_dir);
    *normal = palm.tilt_cos * n_t + palm.tilt_sin * toward_index;
    *rest_direction = palm.thumb_rest_cos * thumb_dir + palm.thumb_rest_sin * normal->cross(thumb_dir);
    return;
  }
  *normal = Eigen::Vector3d::UnitZ();
  *rest_direction = palm.finger_rest[f];
}

void PlanarChain(const FingerFrame& frame, const double* bone_length, const double* theta, int n,
                 Eigen::Vector3d* out) {
  double phi = 0, a = 0, b = 0;
  for (int k = 0; k < n; ++k) {
    phi += theta[k];
    const internal::SinCos sc = internal::FastSinCos(phi);
    a += bone_length[k] * sc.cos;
    b += bone_length[k] * sc.sin;
    out[k] = frame.base + a * frame.direction + b * frame.normal;
  }
}

Joints3 ForwardKinematics(const HandProfile& profile, const HandPose& pose) {
  return ForwardKinematics(profile, PalmShape::FromProfile(profile), pose);
}

void FingerChainInHand(const HandProfile& profile, const PalmShape& palm, const HandPose& pose,
                       int f, const Eigen::Vector3d& thumb_dir_in_hand,
                       const Eigen::Vector3d& base, Eigen::Vector3d* out) {
  FingerFrame frame;
  Eigen::Vector3d rest;
  FingerRestFrameInHand(profile, palm, f, thumb_dir_in_hand, &rest, &frame.normal);
  frame.base = base;
  const internal::SinCos g = internal::FastSinCos(pose.gamma[f]);
  frame.direction = g.cos * rest + g.sin * frame.normal.cross(rest);
  PlanarChain(frame, profile.bone_length[f].data(), pose.theta[f].data(), NumBones(f), out);
}

Joints3 ForwardKinematics(const HandProfile& profile, const PalmShape& palm, const HandPose& pose) {
  Joints3 h;  // hand frame first
  h[kWrist] = palm.points[0];
  h[kIndexMcp] = palm.points[1];
  h[kMiddleMcp] = palm.points[2];
  h[kRingMcp] = palm.points[3];
  h[kPinkyMcp] = palm.points[4];
  const Eigen::Vector3d thumb_dir = ThumbDirection(palm, pose.thumb_tau, pose.thumb_spread);
  h[kThumbCmc] = palm.cmc;
  h[kThumbMcp] = palm.cmc + profile.kappa_thumb * thumb_dir;
  for (int f = 0; f < kNumFingers; ++f) {
    Eigen::Vector3d chain[3];
    FingerChainInHand(profile, palm, pose, f, thumb_dir, h[BaseJoint(f)], chain);
    for (int k = 0; k < NumBones(f); ++k) h[ChainJoint(f, k + 1)] = chain[k];
  }
  Joints3 out;
  for (int i = 0; i < kNumJoints; ++i) out[i] = pose.hand_rotation * h[i] + pose.wrist;
  return out;
}

bool ClampToLimits(const HandProfile& profile, HandPose* pose) {
  const ModelLimits& l = profile.limits;
  bool changed = false;
  auto clamp = [&changed](double* v, double lo, double hi) {
    const double c = std::clamp(*v, lo, hi);
    if (c != *v) {
      *v = c;
      changed = true;
    }
  };
  for (int f = 0; f < kNumFingers; ++f) {
    clamp(&pose->gamma[f], l.gamma_min, l.gamma_max);
    for (int k = 0; k < NumBones(f); ++k) {
      clamp(&pose->theta[f][k], l.theta_min[f][k], l.theta_max[f][k]);
    }
  }
  clamp(&pose->thumb_tau, l.tau_min, l.tau_max);
  clamp(&pose->thumb_spread, l.thumb_spread_min, l.thumb_spread_max);
  return changed;
}

bool WithinLimits(const HandProfile& profile, const HandPose& pose, double eps) {
  const ModelLimits& l = profile.limits;
  auto in = [eps](double v, double lo, double hi) { return v >= lo - eps && v <= hi + eps; };
  for (int f = 0; f < kNumFingers; ++f) {
    if (!in(pose.gamma[f], l.gamma_min, l.gamma_max)) return false;
    for (int k = 0; k < NumBones(f); ++k) {
      if (!in(pose.theta[f][k], l.theta_min[f][k], l.theta_max[f][k])) return false;
    }
  }
  return in(pose.thumb_tau, l.tau_min, l.tau_max) &&
         in(pose.thumb_spread, l.thumb_spread_min, l.thumb_spread_max);
}

void MirrorJoints(Joints3* joints) {
  for (auto& p : *joints) p.x() = -p.x();
}

Eigen::Matrix3d MirrorRotation(const Eigen::Matrix3d& r) {
  Eigen::Matrix3d m = r;
  m.row(0) = -m.row(0);
  m.col(0) = -m.col(0);
  return m;
}

}  // namespace handlift
