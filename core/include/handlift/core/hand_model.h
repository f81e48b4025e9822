// The per-frame unknowns of the two-triangle model and its forward kinematics
// (paper §2.1, eq. 1-4).
//
// The model is built for a right hand. A left hand is the mirror image of a
// right hand through the camera's x = 0 plane, so left-hand data is mirrored
// at the edges (Mirror* below) and every algorithm sees a right hand.
//
// Hand frame (right hand): e1 radial (toward the thumb), e2 distal (the
// bisector of u_I and u_L), e3 = e1 x e2, the palm-side normal v_P. The wrist
// o is its origin and T_P lies in its e1-e2 plane.
#ifndef HANDLIFT_CORE_HAND_MODEL_H_
#define HANDLIFT_CORE_HAND_MODEL_H_

#include <array>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "handlift/core/hand_profile.h"
#include "handlift/core/joints.h"

namespace handlift {

// What changes from frame to frame. Angles in radians, positions in metres,
// camera frame.
struct HandPose {
  // R_hand: hand frame -> camera frame.
  Eigen::Matrix3d hand_rotation = Eigen::Matrix3d::Identity();
  // o: the wrist (the model's root vertex), camera frame.
  Eigen::Vector3d wrist = Eigen::Vector3d(0, 0, 0.5);
  // T_T's pose relative to T_P (R_rel of eq. 3): dihedral angle tau about the
  // wrist->index MCP edge (eq. 7) and the angle at the wrist between the
  // thumb and index edges.
  double thumb_tau = 0.35;
  double thumb_spread = 0.6;
  // gamma_j of eq. (6), relative to the profile's rest direction.
  std::array<double, kNumFingers> gamma{};
  // theta_{j,k} of eq. (1)/(5); thumb uses the first two.
  std::array<std::array<double, 3>, kNumFingers> theta{};
};

// The geometric frame of one finger's embedding plane: base joint x_j, the
// in-plane direction v_j and the bending normal (v_P or v_T). Camera frame.
struct FingerFrame {
  Eigen::Vector3d base;
  Eigen::Vector3d direction;  // v_j (unit)
  Eigen::Vector3d normal;     // v_P or v_T (unit), the side fingers bend to
};

// Palm-triangle points in the hand frame: o, x2, x3, x4, x5 (eq. 4 with
// R_hand = I, o = 0).
struct PalmShape {
  std::array<Eigen::Vector3d, 5> points;  // wrist, index, middle, ring, little MCP
  Eigen::Vector3d u_index, u_little;      // unit edge directions
  // T_T's apex (the thumb CMC) and its hinge: u_root = unit(x2 - cmc); the
  // thumb edge is cos(spread) u_root + sin(spread) (cos(tau) radial_root +
  // sin(tau) normal_root), with normal_root the part of v_P normal to
  // u_root and radial_root = normal_root x u_root's radial-side partner.
  Eigen::Vector3d cmc, u_root, normal_root, radial_root;
  // Rest directions of fingers 1-4 in T_P (hand frame), and the cos/sin of
  // the thumb's rest angle and plane tilt: what every pose shares.
  std::array<Eigen::Vector3d, kNumFingers> finger_rest;
  double thumb_rest_cos = 1, thumb_rest_sin = 0, tilt_cos = 1, tilt_sin = 0;
  static PalmShape FromProfile(const HandProfile& p);
};

// Forward kinematics: the pose's 21 joints (right-hand model; mirror the
// result for a left hand). Does not clamp: a pose outside the limits gives
// the points the equations give.
Joints3 ForwardKinematics(const HandProfile& profile, const HandPose& pose);
// The same with the profile's PalmShape precomputed (the hot path).
Joints3 ForwardKinematics(const HandProfile& profile, const PalmShape& palm,
                          const HandPose& pose);
// Unit thumb edge direction in the hand frame from a precomputed palm.
Eigen::Vector3d ThumbDirection(const PalmShape& palm, double tau, double spread);

// Unit thumb edge direction u = R_hand R_rel u_T in the hand frame.
Eigen::Vector3d ThumbDirectionInHand(const HandProfile& profile, double tau,
                                     double spread);
// Inverse of ThumbDirectionInHand for any unit vector (no clamping).
void ThumbAnglesFromDirection(const HandProfile& profile,
                              const Eigen::Vector3d& dir_in_hand, double* tau,
                              double* spread);
// The same with the profile's PalmShape precomputed.
void ThumbAnglesFromDirection(const PalmShape& palm,
                              const Eigen::Vector3d& dir_in_hand, double* tau,
                              double* spread);

// R_rel of eq. (3) for a pose: the rotation taking the rest thumb direction
// (thumb_rest_tau/spread) to the pose's, composed about u_I and v_P.
Eigen::Matrix3d RelativeRotation(const HandProfile& profile,
                                 const HandPose& pose);
Eigen::Matrix3d RelativeRotation(const HandProfile& profile,
                                 const PalmShape& palm, const HandPose& pose);

// The rest (gamma = 0) in-plane direction and bending normal of finger f, in
// the hand frame, given the thumb direction for f == kThumb.
void FingerRestFrameInHand(const HandProfile& profile, const PalmShape& palm,
                           int f, const Eigen::Vector3d& thumb_dir_in_hand,
                           Eigen::Vector3d* rest_direction,
                           Eigen::Vector3d* normal);

// Finger f's joints beyond its base, in the hand frame, for the plane angle
// and bends of `pose`, the base at `base` (for the thumb: its MCP, which
// thumb_dir_in_hand places): NumBones(f) points into `out`.
void FingerChainInHand(const HandProfile& profile, const PalmShape& palm,
                       const HandPose& pose, int f,
                       const Eigen::Vector3d& thumb_dir_in_hand,
                       const Eigen::Vector3d& base, Eigen::Vector3d* out);

// Points of a planar chain: f_k = base + dir * sum_l d_l cos(phi_l) +
// normal * sum_l d_l sin(phi_l) (eq. 1), k = 1..n.
void PlanarChain(const FingerFrame& frame, const double* bone_length,
                 const double* theta, int n, Eigen::Vector3d* out);

// Clamps every angle of `pose` into the profile's limits; returns true if
// anything changed.
bool ClampToLimits(const HandProfile& profile, HandPose* pose);
// True iff every angle of `pose` is within the limits (with tolerance eps).
bool WithinLimits(const HandProfile& profile, const HandPose& pose,
                  double eps = 1e-9);

// Mirroring through the camera's x = 0 plane: turns left-hand data into the
// right-hand data the model works with, and back.
inline Eigen::Vector3d MirrorX(const Eigen::Vector3d& p) {
  return {-p.x(), p.y(), p.z()};
}
void MirrorJoints(Joints3* joints);
// M R M with M = diag(-1, 1, 1): the hand rotation reported for a left hand.
// The left hand's own frame is the mirror of the right model's (its x axis
// points away from the thumb), so that joints = M R M (M p) + M o.
Eigen::Matrix3d MirrorRotation(const Eigen::Matrix3d& r);

}  // namespace handlift

#endif  // HANDLIFT_CORE_HAND_MODEL_H_
