// Pieces of the lift shared by the 2D lifter and the 3D skeleton fitter.
// Private to core/.
#ifndef HANDLIFT_CORE_SRC_LIFT_INTERNAL_H_
#define HANDLIFT_CORE_SRC_LIFT_INTERNAL_H_

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "fast_math.h"
#include "handlift/core/finger_table.h"
#include "handlift/core/hand_model.h"
#include "handlift/core/hand_profile.h"

namespace handlift::internal {

inline Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

// Rotation by exp([w]x): Rodrigues.
inline Eigen::Matrix3d ExpSO3(const Eigen::Vector3d& w) {
  const double t = w.norm();
  if (t < 1e-12) return Eigen::Matrix3d::Identity() + Skew(w);
  const Eigen::Vector3d a = w / t;
  const SinCos sc = FastSinCos(t);
  const Eigen::Matrix3d k = Skew(a);
  return Eigen::Matrix3d::Identity() + sc.sin * k + (1 - sc.cos) * (k * k);
}

// Angle of the rotation R_a^T R_b.
inline double RotationDistance(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  const double c = 0.5 * ((a.transpose() * b).trace() - 1.0);
  return std::acos(std::clamp(c, -1.0, 1.0));
}

// Small dense Cholesky, unrolled by the compiler for fixed N: the lift
// solves thousands of 4 x 4 to 8 x 8 systems per second, where a general
// factorisation's bookkeeping costs more than the arithmetic.
template <int N>
struct SmallCholesky {
  Eigen::Matrix<double, N, N> l;  // lower triangle used
  double inv_diag[N];

  // Factorises a symmetric matrix (lower triangle read); false unless it is
  // numerically positive definite.
  bool Factor(const Eigen::Matrix<double, N, N>& a) {
#pragma GCC unroll 8
    for (int j = 0; j < N; ++j) {
      double d = a(j, j);
#pragma GCC unroll 8
      for (int k = 0; k < j; ++k) d -= l(j, k) * l(j, k);
      if (!(d > 0)) return false;
      const double root = std::sqrt(d);
      l(j, j) = root;
      inv_diag[j] = 1.0 / root;
#pragma GCC unroll 8
      for (int i = j + 1; i < N; ++i) {
        double v = a(i, j);
#pragma GCC unroll 8
        for (int k = 0; k < j; ++k) v -= l(i, k) * l(j, k);
        l(i, j) = v * inv_diag[j];
      }
    }
    return true;
  }
  // b <- L^-1 b, column by column.
  template <int M>
  void SolveLower(Eigen::Matrix<double, N, M>* b) const {
#pragma GCC unroll 8
    for (int c = 0; c < M; ++c) {
#pragma GCC unroll 8
      for (int i = 0; i < N; ++i) {
        double v = (*b)(i, c);
#pragma GCC unroll 8
        for (int k = 0; k < i; ++k) v -= l(i, k) * (*b)(k, c);
        (*b)(i, c) = v * inv_diag[i];
      }
    }
  }
  // b <- L^-T b.
  void SolveUpper(Eigen::Matrix<double, N, 1>* b) const {
#pragma GCC unroll 8
    for (int i = N - 1; i >= 0; --i) {
      double v = (*b)(i);
#pragma GCC unroll 8
      for (int k = i + 1; k < N; ++k) v -= l(k, i) * (*b)(k);
      (*b)(i) = v * inv_diag[i];
    }
  }
  // x = A^-1 b.
  Eigen::Matrix<double, N, 1> Solve(Eigen::Matrix<double, N, 1> b) const {
    SolveLower<1>(&b);
    SolveUpper(&b);
    return b;
  }
};

// The plane of one finger in the camera frame and everything the chain
// solver needs about it.
struct Chain {
  int finger = 0;
  int num_bones = 3;
  const double* bones = nullptr;  // profile bone lengths (metres)
  double length = 0;
  const FingerTable* table = nullptr;  // normalised to unit length
  Eigen::Vector3d base, rest, normal;  // camera frame; rest, normal unit, rest _|_ normal
  std::array<double, 3> theta_min{}, theta_max{};
  double gamma_min = 0, gamma_max = 0;
  // In-plane direction v for plane angle gamma.
  Eigen::Vector3d Direction(double gamma) const {
    const SinCos g = FastSinCos(gamma);
    return g.cos * rest + g.sin * normal.cross(rest);
  }
  // Chain joints for (gamma, theta).
  void Points(double gamma, const double* theta, Eigen::Vector3d* out) const {
    FingerFrame f{base, Direction(gamma), normal};
    PlanarChain(f, bones, theta, num_bones, out);
  }
  // Splits a point (camera frame) into the plane angle psi it would need
  // (about normal, from rest; folded into (-pi/2, pi/2] with a signed a),
  // in-plane distance a and height b.
  void Decompose(const Eigen::Vector3d& p, double* psi, double* a, double* b) const {
    const Eigen::Vector3d e = p - base;
    *b = e.dot(normal);
    const Eigen::Vector3d side = normal.cross(rest);
    const double x = e.dot(rest), y = e.dot(side);
    double ang = std::atan2(y, x);
    double r = std::hypot(x, y);
    if (ang > std::numbers::pi / 2) {
      ang -= std::numbers::pi;
      r = -r;
    } else if (ang < -std::numbers::pi / 2) {
      ang += std::numbers::pi;
      r = -r;
    }
    *psi = ang;
    *a = r;
  }
  // LUT answer for plane point (a, b) at the table's unit scale.
  void Lookup(double a, double b, double* theta) const {
    table->Lookup(a / length, b / length, theta);
  }
};

// Sum of weighted squared residuals of the chain joints a model observes,
// the plane's in-plane direction given as v.
// Model: kDim, Uses(joint, is_tip), Weight(joint), Residual(joint, q),
// Jacobian(joint, q).
template <class Model>
double ChainReprojAlong(const Chain& c, const Model& model, const Eigen::Vector3d& v,
                        const double* theta, int* used) {
  Eigen::Vector3d pts[3];
  PlanarChain(FingerFrame{c.base, v, c.normal}, c.bones, theta, c.num_bones, pts);
  double cost = 0;
  int u = 0;
  for (int k = 0; k < c.num_bones; ++k) {
    const int j = ChainJoint(c.finger, k + 1);
    if (!model.Uses(j, k + 1 == c.num_bones)) continue;
    cost += model.Weight(j) * model.Residual(j, pts[k]).squaredNorm();
    ++u;
  }
  if (used != nullptr) *used = u;
  return cost;
}

// The same for plane angle gamma.
template <class Model>
double ChainReproj(const Chain& c, const Model& model, double gamma, const double* theta,
                   int* used) {
  return ChainReprojAlong(c, model, c.Direction(gamma), theta, used);
}

// The prior that picks among poses the data leave open: squared distance of
// (gamma, theta) from `center` (gamma first), times prior_w.
inline double ChainPrior(const Chain& c, double prior_w, double gamma, const double* theta,
                         const double* center) {
  double p = (gamma - center[0]) * (gamma - center[0]);
  for (int k = 0; k < c.num_bones; ++k) p += (theta[k] - center[k + 1]) * (theta[k] - center[k + 1]);
  return prior_w * p;
}

// Levenberg-Marquardt over (gamma, theta) with box constraints, from the
// given start (usually the LUT's answer).
template <class Model>
void RefineChain(const Chain& c, const Model& model, double prior_w, const double* center,
                 double* gamma, double* theta, int max_iterations = 4) {
  const int nb = c.num_bones;
  auto total = [&](double g, const double* th) {
    return ChainReproj(c, model, g, th, nullptr) + ChainPrior(c, prior_w, g, th, center);
  };
  double cost = total(*gamma, theta);
  double mu = 1e-3;
  for (int it = 0; it < max_iterations; ++it) {
    Eigen::Matrix4d h = Eigen::Matrix4d::Zero();
    Eigen::Vector4d g = Eigen::Vector4d::Zero();
    const Eigen::Vector3d v = c.Direction(*gamma);
    const Eigen::Vector3d dv = c.normal.cross(v);
    // a_k: in-plane reach of joint k; dl: d(joint l's bone)/d(phi_l).
    double a_k[3];
    Eigen::Vector3d dl[3];
    {
      double p = 0, acc = 0;
      for (int k = 0; k < nb; ++k) {
        p += theta[k];
        const SinCos sc = FastSinCos(p);
        acc += c.bones[k] * sc.cos;
        a_k[k] = acc;
        dl[k] = c.bones[k] * (-sc.sin * v + sc.cos * c.normal);
      }
    }
    Eigen::Vector3d pts[3];
    c.Points(*gamma, theta, pts);
    for (int k = 0; k < nb; ++k) {
      const int jn = ChainJoint(c.finger, k + 1);
      if (!model.Uses(jn, k + 1 == nb)) continue;
      const auto res = model.Residual(jn, pts[k]);
      const auto jq = model.Jacobian(jn, pts[k]);
      Eigen::Matrix<double, 3, 4> dp = Eigen::Matrix<double, 3, 4>::Zero();
      dp.col(0) = dv * a_k[k];
      for (int m = 0; m <= k; ++m) {
        Eigen::Vector3d col = Eigen::Vector3d::Zero();
        for (int l = m; l <= k; ++l) col += dl[l];
        dp.col(m + 1) = col;
      }
      const Eigen::Matrix<double, Model::kDim, 4> j = jq * dp;
      h.noalias() += model.Weight(jn) * j.transpose() * j;
      g.noalias() += model.Weight(jn) * j.transpose() * res;
    }
    h(0, 0) += prior_w;
    g(0) += prior_w * (*gamma - center[0]);
    for (int k = 0; k < nb; ++k) {
      h(k + 1, k + 1) += prior_w;
      g(k + 1) += prior_w * (theta[k] - center[k + 1]);
    }
    if (nb == 2) {  // the thumb has no third angle
      h.row(3).setZero();
      h.col(3).setZero();
      h(3, 3) = 1;
      g(3) = 0;
    }
    bool accepted = false;
    double max_step = 0;
    for (int tries = 0; tries < 5 && !accepted; ++tries) {
      Eigen::Matrix4d hd = h;
      for (int k = 0; k < 4; ++k) hd(k, k) += mu * (h(k, k) + 1e-12);
      SmallCholesky<4> chol;
      if (!chol.Factor(hd)) {
        mu *= 10;
        continue;
      }
      const Eigen::Vector4d step = -chol.Solve(g);
      if (!step.allFinite()) break;
      const double g2 = std::clamp(*gamma + step(0), c.gamma_min, c.gamma_max);
      double th2[3] = {0, 0, 0};
      for (int k = 0; k < nb; ++k) {
        th2[k] = std::clamp(theta[k] + step(k + 1), c.theta_min[k], c.theta_max[k]);
      }
      const double c2 = total(g2, th2);
      if (c2 <= cost) {
        max_step = std::abs(g2 - *gamma);
        for (int k = 0; k < nb; ++k) max_step = std::max(max_step, std::abs(th2[k] - theta[k]));
        *gamma = g2;
        for (int k = 0; k < nb; ++k) theta[k] = th2[k];
        cost = c2;
        mu = std::max(1e-7, mu * 0.3);
        accepted = true;
      } else {
        mu *= 10;
      }
    }
    if (!accepted || max_step < 1e-6) break;
  }
}

// Builds the chain of finger f for a hand pose (rotation, wrist, thumb
// direction in the hand frame).
Chain MakeChain(const HandProfile& profile, const PalmShape& palm, const HandTables& tables, int f,
                const Eigen::Matrix3d& rotation, const Eigen::Vector3d& wrist,
                const Eigen::Vector3d& thumb_dir_in_hand);

}  // namespace handlift::internal

#endif  // HANDLIFT_CORE_SRC_LIFT_INTERNAL_H_
