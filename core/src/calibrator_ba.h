// Private to core/: the length estimation of the calibrator (paper §2.3) as
// a Gauss-Newton bundle adjustment of sum_n M_n over the kept frames.
//
// Unknowns: the profile's shape (shared by all frames; lambda and rho are
// swept outside, kappa_I is the scale and stays fixed) and every frame's
// pose (rigid palm pose, thumb and finger angles). Each iteration linearises
// the reprojection residuals, eliminates every frame's pose parameters
// (Schur complement, frame by frame), and solves the quadratic program of
// §2.3 for the shape step: bone lengths with positivity and relative-size
// rows, palm sides within anatomical ranges, a trust region (SolveQp). The
// poses follow by back-substitution. Why jointly: the palm's shape is all
// but invisible in the palm's own five points (a planar shape seen nearly
// orthographically is known only up to an affine map); the fingers, whose
// planes stand perpendicular to T_P, pin it down, and only a joint step
// lets them.
#ifndef HANDLIFT_CORE_SRC_CALIBRATOR_BA_H_
#define HANDLIFT_CORE_SRC_CALIBRATOR_BA_H_

#include <array>
#include <vector>

#include <Eigen/Core>

#include "handlift/core/camera.h"
#include "handlift/core/hand_model.h"
#include "handlift/core/hand_profile.h"
#include "handlift/core/joints.h"

namespace handlift::calib {

// One kept frame as the right-hand model sees it (left hands mirrored about
// the principal point), with per-joint weights (confidence times a robust
// factor; 0 = not used).
struct FrameObs {
  std::array<Eigen::Vector2d, kNumJoints> px;
  std::array<double, kNumJoints> w;
};

// Shared parameter layout (kNumShared): palm [kappa_L, T_P angle, middle
// MCP offset (2), ring MCP offset (2), thumb CMC (3)], thumb [kappa_T, two
// bones], then three bones per finger, index to pinky.
inline constexpr int kNumShared = 24;
// Per-frame layout (kNumLocal): rotation increment (3), wrist (3), thumb
// [tau, spread, gamma, theta1, theta2], then [gamma, theta1..3] per finger.
inline constexpr int kNumLocal = 27;

Eigen::VectorXd PackShared(const HandProfile& p);
void UnpackShared(const Eigen::VectorXd& s, HandProfile* p);

struct BaOptions {
  int max_iterations = 10;
  // Weak prior toward `reference`: a change of 10% of kappa_I in a length
  // (0.1 rad in the angle) costs prior_px2 squared pixels.
  double prior_px2 = 2.0;
  const HandProfile* reference = nullptr;
  // Only the poses move (the profile is held).
  bool hold_shape = false;
};

struct BaReport {
  double cost_before = 0;
  double cost_after = 0;
  int iterations = 0;
  bool qp_failed = false;
};

// Minimises sum_n frame_w[n] M_n + prior over the shape of *profile (not
// kappa_I, lambda, rho, handedness, limits) and the poses of the frames with
// frame_w[n] > 0 (the others are left as they are).
BaReport AdjustBundle(const CameraIntrinsics& camera, const std::vector<FrameObs>& obs,
                      const std::vector<double>& frame_w, const BaOptions& options,
                      HandProfile* profile, std::vector<HandPose>* poses);

// Re-fits one frame's thumb (tau, spread, gamma, theta) to its MCP, IP and
// tip with the palm pose and the profile held: Levenberg-Marquardt from the
// current angles and from both cuts of the MCP ray with the sphere of
// radius kappa_T about the CMC (the two lifts of §2.4). Returns the thumb's
// sum_j w_j |error|^2 and writes the best angles into *pose.
double FitThumb(const CameraIntrinsics& camera, const FrameObs& obs, const HandProfile& p,
                HandPose* pose);

// sum_j w_j |projection - observation|^2 of one frame (pixels^2), from
// ForwardKinematics.
double FrameCost(const CameraIntrinsics& camera, const FrameObs& obs, const HandProfile& p,
                 const HandPose& pose);

// ---- the model pieces the adjustment evaluates: compositions of the public
// hand-model functions in ForwardKinematics' order (tests/core/
// calibrator_test.cc checks they agree exactly) ----

// Thumb MCP, IP and tip in the hand frame.
std::array<Eigen::Vector3d, 3> ThumbChainPoints(const HandProfile& p, const PalmShape& palm,
                                                double kappa_thumb, const double* bones,
                                                double tau, double spread, double gamma,
                                                const double* theta);
// Finger f's PIP, DIP and tip in the hand frame.
std::array<Eigen::Vector3d, 3> FingerChainPoints(const HandProfile& p, const PalmShape& palm,
                                                 int f, const double* bones, double gamma,
                                                 const double* theta);

// Rotation about unit axis a by angle t (Rodrigues), as the hand model uses.
Eigen::Vector3d RotateAbout(const Eigen::Vector3d& a, double t, const Eigen::Vector3d& v);
// exp of a rotation vector.
Eigen::Matrix3d ExpRotation(const Eigen::Vector3d& w);

}  // namespace handlift::calib

#endif  // HANDLIFT_CORE_SRC_CALIBRATOR_BA_H_
