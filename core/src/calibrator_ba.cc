#include "calibrator_ba.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>

#include "handlift/core/qp.h"

namespace handlift::calib {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr int kN = kNumLocal + kNumShared;  // columns of a frame's Jacobian
constexpr int kPalmShared = 9;
constexpr int kThumbShared = 9;             // index of kappa_T
constexpr int kThumbLocal = 6;
constexpr double kMaxAngleStep = 0.15;  // radians per iteration
constexpr int kMaxCols = 6 + 5 + kPalmShared + 3;  // nonzero columns of one joint's rows

int FingerShared(int f) { return 12 + 3 * (f - 1); }
int FingerLocal(int f) { return 11 + 4 * (f - 1); }

using MatN = Eigen::Matrix<double, kN, kN>;
using VecN = Eigen::Matrix<double, kN, 1>;
using VecL = Eigen::Matrix<double, kNumLocal, 1>;

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

// Locals of a pose relative to rotation r0 (rotation increment 0).
VecL PackLocal(const HandPose& pose) {
  VecL q = VecL::Zero();
  q.segment<3>(3) = pose.wrist;
  q(6) = pose.thumb_tau;
  q(7) = pose.thumb_spread;
  q(8) = pose.gamma[kThumb];
  q(9) = pose.theta[kThumb][0];
  q(10) = pose.theta[kThumb][1];
  for (int f = kIndex; f < kNumFingers; ++f) {
    const int b = FingerLocal(f);
    q(b) = pose.gamma[f];
    for (int k = 0; k < 3; ++k) q(b + 1 + k) = pose.theta[f][k];
  }
  return q;
}

void UnpackLocal(const VecL& q, const Eigen::Matrix3d& r0, HandPose* pose) {
  pose->hand_rotation = ExpRotation(q.head<3>()) * r0;
  pose->wrist = q.segment<3>(3);
  pose->thumb_tau = q(6);
  pose->thumb_spread = q(7);
  pose->gamma[kThumb] = q(8);
  pose->theta[kThumb][0] = q(9);
  pose->theta[kThumb][1] = q(10);
  for (int f = kIndex; f < kNumFingers; ++f) {
    const int b = FingerLocal(f);
    pose->gamma[f] = q(b);
    for (int k = 0; k < 3; ++k) pose->theta[f][k] = q(b + 1 + k);
  }
}

// One joint's contribution: its two residual rows restricted to `cols`.
struct JointRows {
  int n = 0;
  std::array<int, kMaxCols> cols{};
  Eigen::Matrix<double, 2, kMaxCols> j;
  Eigen::Vector2d e;
};

// Adds to the upper triangle only (r.cols ascend); the frame's matrix is
// made symmetric once all its joints are in.
void Accumulate(const JointRows& r, MatN* nm, VecN* rhs) {
  for (int a = 0; a < r.n; ++a) {
    (*rhs)(r.cols[a]) += r.j.col(a).dot(r.e);
    for (int b = a; b < r.n; ++b) (*nm)(r.cols[a], r.cols[b]) += r.j.col(a).dot(r.j.col(b));
  }
}

// Finger f's plane in the hand frame: base joint, rest direction, normal.
struct FingerBasis {
  Eigen::Vector3d base, rest, normal;
};

FingerBasis MakeBasis(const HandProfile& p, const PalmShape& palm, int f) {
  FingerBasis b;
  FingerRestFrameInHand(p, palm, f, Eigen::Vector3d::UnitX(), &b.rest, &b.normal);
  b.base = palm.points[f];
  return b;
}

// The pose parameters of a frame form an arrow: the rigid pose couples with
// everything, each finger's (and the thumb's) angles only with the rigid
// pose, the palm shape and that finger's bones. Eliminating the angle
// blocks first, then the rigid pose, costs a fraction of a dense solve.
constexpr int kGroups = 5;
constexpr int kGroupStart[kGroups] = {6, 11, 15, 19, 23};
using MatS = Eigen::Matrix<double, kNumShared, kNumShared>;
using VecS = Eigen::Matrix<double, kNumShared, 1>;

struct FrameFactor {
  // Rigid pose after the angle blocks are gone: xi = -(a_rr)^-1 (b_r + B_r ds).
  Eigen::LDLT<Eigen::Matrix<double, 6, 6>> a_rr;
  Eigen::Matrix<double, 6, kNumShared> b_rs;
  Eigen::Matrix<double, 6, 1> b_r;
  // Per block (top rows used): y_g = -(p_g + m_g xi + pp_g ds).
  std::array<Eigen::Matrix<double, 5, 6>, kGroups> m;
  std::array<Eigen::Matrix<double, 5, kNumShared>, kGroups> pp;
  std::array<Eigen::Matrix<double, 5, 1>, kGroups> p;
  // This frame's contribution to the reduced shared system.
  MatS c;
  VecS g;
};

// A block's angles touch only the palm parameters and the block's own
// three lengths (kappa_T and the thumb bones, or the finger's bones): the
// shared columns the elimination works on.
constexpr int kBlockShared = kPalmShared + 3;

template <int G>
void EliminateGroup(const MatN& nm, const VecN& rhs, const std::array<bool, kNumLocal>& frozen,
                    int a, int gi, double mu, FrameFactor* ff, Eigen::Matrix<double, 6, 6>* arr,
                    Eigen::Matrix<double, 6, kNumShared>* brs, Eigen::Matrix<double, 6, 1>* br,
                    MatS* c, VecS* gsv) {
  Eigen::Matrix<double, G, G> d = nm.block<G, G>(a, a);
  for (int i = 0; i < G; ++i) {
    d(i, i) += mu * d(i, i) + 1e-12;
    if (frozen[a + i]) d(i, i) = 1;
  }
  const int own = gi == 0 ? kThumbShared : FingerShared(gi);  // the block's lengths
  const Eigen::Matrix<double, G, 6> agr = nm.block<G, 6>(a, 0);
  Eigen::Matrix<double, G, kBlockShared> bg;
  bg.template leftCols<kPalmShared>() = nm.block<G, kPalmShared>(a, kNumLocal);
  bg.template rightCols<3>() = nm.block<G, 3>(a, kNumLocal + own);
  const Eigen::Matrix<double, G, 1> bgv = rhs.segment<G>(a);
  // These blocks are tiny and of fixed size: one inverse of the damped
  // (positive definite) block and coefficient-wise products are several
  // times faster than blocked triangular solves and general products.
  const Eigen::Matrix<double, G, G> dinv =
      Eigen::LDLT<Eigen::Matrix<double, G, G>>(d).solve(Eigen::Matrix<double, G, G>::Identity());
  const Eigen::Matrix<double, G, 6> m = dinv.lazyProduct(agr);
  const Eigen::Matrix<double, G, kBlockShared> pp = dinv.lazyProduct(bg);
  const Eigen::Matrix<double, G, 1> p = dinv * bgv;
  ff->m[gi].template topRows<G>() = m;
  ff->pp[gi].setZero();
  ff->pp[gi].template block<G, kPalmShared>(0, 0) = pp.template leftCols<kPalmShared>();
  ff->pp[gi].template block<G, 3>(0, own) = pp.template rightCols<3>();
  ff->p[gi].template topRows<G>() = p;
  arr->noalias() -= agr.transpose().lazyProduct(m);
  const Eigen::Matrix<double, 6, kBlockShared> ab = agr.transpose().lazyProduct(pp);
  brs->template leftCols<kPalmShared>() -= ab.template leftCols<kPalmShared>();
  brs->template middleCols<3>(own) -= ab.template rightCols<3>();
  br->noalias() -= agr.transpose() * p;
  const Eigen::Matrix<double, kBlockShared, kBlockShared> cc = bg.transpose().lazyProduct(pp);
  c->template topLeftCorner<kPalmShared, kPalmShared>() -=
      cc.template topLeftCorner<kPalmShared, kPalmShared>();
  c->template block<kPalmShared, 3>(0, own) -= cc.template topRightCorner<kPalmShared, 3>();
  c->template block<3, kPalmShared>(own, 0) -= cc.template bottomLeftCorner<3, kPalmShared>();
  c->template block<3, 3>(own, own) -= cc.template bottomRightCorner<3, 3>();
  const Eigen::Matrix<double, kBlockShared, 1> gg = bg.transpose() * p;
  gsv->template head<kPalmShared>() -= gg.template head<kPalmShared>();
  gsv->template segment<3>(own) -= gg.template tail<3>();
}

// The pose parameters of a frame form an arrow: the rigid pose couples with
// everything, each finger's (and the thumb's) angles only with the rigid
// pose and the shape. Eliminating the angle blocks first, then the rigid
// pose, costs a fraction of a dense solve.
void Eliminate(const MatN& nm, const VecN& rhs, const std::array<bool, kNumLocal>& frozen,
               double mu, FrameFactor* ff) {
  Eigen::Matrix<double, 6, 6> arr = nm.topLeftCorner<6, 6>();
  Eigen::Matrix<double, 6, kNumShared> brs = nm.block<6, kNumShared>(0, kNumLocal);
  Eigen::Matrix<double, 6, 1> br = rhs.head<6>();
  MatS c = nm.bottomRightCorner<kNumShared, kNumShared>();
  VecS gsv = rhs.tail<kNumShared>();
  for (int i = 0; i < 6; ++i) arr(i, i) += mu * arr(i, i) + 1e-12;
  EliminateGroup<5>(nm, rhs, frozen, kGroupStart[0], 0, mu, ff, &arr, &brs, &br, &c, &gsv);
  for (int g = 1; g < kGroups; ++g) {
    EliminateGroup<4>(nm, rhs, frozen, kGroupStart[g], g, mu, ff, &arr, &brs, &br, &c, &gsv);
  }
  ff->a_rr.compute(arr);
  ff->b_rs = brs;
  ff->b_r = br;
  const Eigen::Matrix<double, 6, 6> ainv = ff->a_rr.solve(Eigen::Matrix<double, 6, 6>::Identity());
  const Eigen::Matrix<double, 6, kNumShared> ainv_b = ainv.lazyProduct(brs);
  const Eigen::Matrix<double, 6, 1> ainv_r = ainv * br;
  c.noalias() -= brs.transpose().lazyProduct(ainv_b);
  gsv.noalias() -= brs.transpose() * ainv_r;
  ff->c = c;
  ff->g = gsv;
}

VecL BackSubstitute(const FrameFactor& ff, const Eigen::VectorXd& ds) {
  VecL dq;
  const Eigen::Matrix<double, 6, 1> xi = -ff.a_rr.solve(ff.b_r + ff.b_rs * ds);
  dq.head<6>() = xi;
  for (int g = 0; g < kGroups; ++g) {
    const int n = g == 0 ? 5 : 4;
    const Eigen::Matrix<double, 5, 1> y = -(ff.p[g] + ff.m[g] * xi + ff.pp[g] * ds);
    dq.segment(kGroupStart[g], n) = y.head(n);
  }
  return dq;
}

}  // namespace

Eigen::VectorXd PackShared(const HandProfile& p) {
  Eigen::VectorXd s(kNumShared);
  s << p.kappa_little, p.palm_angle, p.middle_mcp_offset.x(), p.middle_mcp_offset.y(),
      p.ring_mcp_offset.x(), p.ring_mcp_offset.y(), p.thumb_cmc.x(), p.thumb_cmc.y(),
      p.thumb_cmc.z(), p.kappa_thumb, p.bone_length[kThumb][0], p.bone_length[kThumb][1],
      p.bone_length[kIndex][0], p.bone_length[kIndex][1], p.bone_length[kIndex][2],
      p.bone_length[kMiddle][0], p.bone_length[kMiddle][1], p.bone_length[kMiddle][2],
      p.bone_length[kRing][0], p.bone_length[kRing][1], p.bone_length[kRing][2],
      p.bone_length[kPinky][0], p.bone_length[kPinky][1], p.bone_length[kPinky][2];
  return s;
}

void UnpackShared(const Eigen::VectorXd& s, HandProfile* p) {
  p->kappa_little = s(0);
  p->palm_angle = s(1);
  p->middle_mcp_offset = Eigen::Vector2d(s(2), s(3));
  p->ring_mcp_offset = Eigen::Vector2d(s(4), s(5));
  p->thumb_cmc = Eigen::Vector3d(s(6), s(7), s(8));
  p->kappa_thumb = s(9);
  p->bone_length[kThumb][0] = s(10);
  p->bone_length[kThumb][1] = s(11);
  for (int f = kIndex; f < kNumFingers; ++f) {
    for (int k = 0; k < 3; ++k) p->bone_length[f][k] = s(FingerShared(f) + k);
  }
}

double FrameCost(const CameraIntrinsics& camera, const FrameObs& obs, const HandProfile& p,
                 const HandPose& pose) {
  const Joints3 j = ForwardKinematics(p, pose);
  double c = 0;
  for (int i = 0; i < kNumJoints; ++i) {
    if (obs.w[i] <= 0) continue;
    if (!(j[i].z() > 1e-3)) {
      c += obs.w[i] * 1e8;
      continue;
    }
    c += obs.w[i] * (camera.Project(j[i]) - obs.px[i]).squaredNorm();
  }
  return c;
}

namespace {

// ThumbChainPoints with the thumb's plane: frame.direction (v_j) and
// frame.normal (v_T), hand frame.
std::array<Eigen::Vector3d, 3> ThumbChainWithFrame(const HandProfile& p, const PalmShape& palm,
                                                   double kappa_thumb, const double* bones,
                                                   double tau, double spread, double gamma,
                                                   const double* theta, FingerFrame* frame) {
  // ThumbDirectionInHand's formula (hand_model.h), on the given palm.
  const Eigen::Vector3d dir =
      std::cos(spread) * palm.u_root +
      std::sin(spread) * (std::cos(tau) * palm.radial_root + std::sin(tau) * palm.normal_root);
  Eigen::Vector3d rest;
  FingerRestFrameInHand(p, palm, kThumb, dir, &rest, &frame->normal);
  frame->base = palm.cmc + kappa_thumb * dir;
  frame->direction = RotateAbout(frame->normal, gamma, rest);
  Eigen::Vector3d chain[2];
  PlanarChain(*frame, bones, theta, 2, chain);
  return {frame->base, chain[0], chain[1]};
}

}  // namespace

std::array<Eigen::Vector3d, 3> ThumbChainPoints(const HandProfile& p, const PalmShape& palm,
                                                double kappa_thumb, const double* bones,
                                                double tau, double spread, double gamma,
                                                const double* theta) {
  FingerFrame frame;
  return ThumbChainWithFrame(p, palm, kappa_thumb, bones, tau, spread, gamma, theta, &frame);
}

std::array<Eigen::Vector3d, 3> FingerChainPoints(const HandProfile& p, const PalmShape& palm,
                                                 int f, const double* bones, double gamma,
                                                 const double* theta) {
  FingerFrame frame;
  Eigen::Vector3d rest;
  FingerRestFrameInHand(p, palm, f, Eigen::Vector3d::UnitX(), &rest, &frame.normal);
  frame.base = palm.points[f];
  frame.direction = RotateAbout(frame.normal, gamma, rest);
  Eigen::Vector3d chain[3];
  PlanarChain(frame, bones, theta, 3, chain);
  return {chain[0], chain[1], chain[2]};
}

double FitThumb(const CameraIntrinsics& camera, const FrameObs& obs, const HandProfile& p,
                HandPose* pose) {
  const PalmShape palm = PalmShape::FromProfile(p);
  const ModelLimits& lim = p.limits;
  const Eigen::Matrix3d& r = pose->hand_rotation;
  const Eigen::Vector3d& o = pose->wrist;
  const double lo[5] = {lim.tau_min, lim.thumb_spread_min, lim.gamma_min,
                        lim.theta_min[kThumb][0], lim.theta_min[kThumb][1]};
  const double hi[5] = {lim.tau_max, lim.thumb_spread_max, lim.gamma_max,
                        lim.theta_max[kThumb][0], lim.theta_max[kThumb][1]};
  const double* bones = p.bone_length[kThumb].data();
  // Residuals at x; with jac, also the columns of gamma and theta (2..4),
  // analytically: the chain of eq. (1) is explicit in them, only tau and
  // the spread move the plane.
  auto residuals = [&](const double* x, double* e, Eigen::Matrix<double, 6, 5>* jac = nullptr) {
    FingerFrame fr;
    const auto pts =
        ThumbChainWithFrame(p, palm, p.kappa_thumb, bones, x[0], x[1], x[2], x + 3, &fr);
    Eigen::Vector3d dh[3][3];  // [point][gamma, theta1, theta2], hand frame
    if (jac != nullptr) {
      const double phi1 = x[3], phi2 = x[3] + x[4];
      const Eigen::Vector3d perp1 = -std::sin(phi1) * fr.direction + std::cos(phi1) * fr.normal;
      const Eigen::Vector3d perp2 = -std::sin(phi2) * fr.direction + std::cos(phi2) * fr.normal;
      const double a1 = bones[0] * std::cos(phi1), a2 = a1 + bones[1] * std::cos(phi2);
      const Eigen::Vector3d ddir = fr.normal.cross(fr.direction);
      for (auto& pt : dh) {
        for (auto& v : pt) v.setZero();
      }
      dh[1][0] = a1 * ddir;
      dh[2][0] = a2 * ddir;
      dh[1][1] = bones[0] * perp1;
      dh[2][1] = bones[0] * perp1 + bones[1] * perp2;
      dh[2][2] = bones[1] * perp2;
    }
    for (int k = 0; k < 3; ++k) {
      const int j = kThumbMcp + k;
      const Eigen::Vector3d q = r * pts[k] + o;
      const double sw = std::sqrt(std::max(0.0, obs.w[j]));
      if (!(q.z() > 1e-3)) {
        e[2 * k] = e[2 * k + 1] = 1e3 * sw;
        if (jac != nullptr) jac->block<2, 3>(2 * k, 2).setZero();
        continue;
      }
      e[2 * k] = sw * (camera.fx * q.x() / q.z() + camera.cx - obs.px[j].x());
      e[2 * k + 1] = sw * (camera.fy * q.y() / q.z() + camera.cy - obs.px[j].y());
      if (jac != nullptr) {
        Eigen::Matrix<double, 2, 3> jp;
        jp << camera.fx / q.z(), 0, -camera.fx * q.x() / (q.z() * q.z()), 0, camera.fy / q.z(),
            -camera.fy * q.y() / (q.z() * q.z());
        const Eigen::Matrix<double, 2, 3> jpr = sw * jp * r;
        for (int c = 0; c < 3; ++c) jac->block<2, 1>(2 * k, 2 + c) = jpr * dh[k][c];
      }
    }
  };
  auto cost_of = [&](const double* x) {
    double e[6];
    residuals(x, e);
    double c = 0;
    for (double v : e) c += v * v;
    return c;
  };
  auto clamp = [&](double* x) {
    for (int i = 0; i < 5; ++i) x[i] = std::clamp(x[i], lo[i], hi[i]);
  };
  auto refine = [&](double* x) {
    double cost = cost_of(x);
    double mu = 1e-3;
    for (int it = 0; it < 12; ++it) {
      double e[6];
      Eigen::Matrix<double, 6, 5> j;
      residuals(x, e, &j);
      for (int i = 0; i < 2; ++i) {  // tau and the spread by differences
        double xd[5] = {x[0], x[1], x[2], x[3], x[4]};
        double h = 1e-6;
        if (xd[i] + h > hi[i]) h = -h;
        xd[i] += h;
        double ed[6];
        residuals(xd, ed);
        for (int k = 0; k < 6; ++k) j(k, i) = (ed[k] - e[k]) / h;
      }
      const Eigen::Map<const Eigen::Matrix<double, 6, 1>> ev(e);
      const Eigen::Matrix<double, 5, 5> h = j.transpose() * j;
      const Eigen::Matrix<double, 5, 1> g = j.transpose() * ev;
      bool accepted = false;
      for (int tries = 0; tries < 5 && !accepted; ++tries) {
        Eigen::Matrix<double, 5, 5> hd = h;
        for (int i = 0; i < 5; ++i) hd(i, i) += mu * h(i, i) + 1e-9;
        const Eigen::Matrix<double, 5, 1> step = -hd.ldlt().solve(g);
        double xn[5];
        for (int i = 0; i < 5; ++i) xn[i] = x[i] + step(i);
        clamp(xn);
        const double cn = cost_of(xn);
        if (cn < cost) {
          const double gain = cost - cn;
          for (int i = 0; i < 5; ++i) x[i] = xn[i];
          cost = cn;
          mu = std::max(1e-7, mu * 0.3);
          accepted = true;
          if (gain < 1e-6 * (1 + cost)) return cost;
        } else {
          mu *= 10;
        }
      }
      if (!accepted) break;
    }
    return cost;
  };

  // The chain angles a thumb direction implies: the IP and tip rays cut the
  // thumb's plane, and the in-plane points give theta directly.
  auto chain_from_rays = [&](double* x) {
    const Eigen::Vector3d dir_h =
        std::cos(x[1]) * palm.u_root +
        std::sin(x[1]) * (std::cos(x[0]) * palm.radial_root + std::sin(x[0]) * palm.normal_root);
    Eigen::Vector3d rest, normal;
    FingerRestFrameInHand(p, palm, kThumb, dir_h, &rest, &normal);
    const Eigen::Vector3d base = r * (palm.cmc + p.kappa_thumb * dir_h) + o;
    const Eigen::Vector3d dir = r * RotateAbout(normal, x[2], rest);
    const Eigen::Vector3d nrm = r * normal;
    const Eigen::Vector3d m = dir.cross(nrm);
    Eigen::Vector2d ab[2];
    for (int k = 0; k < 2; ++k) {
      const int j = kThumbIp + k;
      if (obs.w[j] <= 0) return;
      const Eigen::Vector3d ray((obs.px[j].x() - camera.cx) / camera.fx,
                                (obs.px[j].y() - camera.cy) / camera.fy, 1.0);
      const double den = m.dot(ray);
      if (std::abs(den) < 0.05 * ray.norm()) return;  // ray (nearly) in the plane
      const Eigen::Vector3d q = (m.dot(base) / den) * ray - base;
      ab[k] = Eigen::Vector2d(q.dot(dir), q.dot(nrm));
    }
    const double t1 = std::atan2(ab[0].y(), ab[0].x());
    const Eigen::Vector2d d2 = ab[1] - ab[0];
    x[3] = t1;
    x[4] = std::atan2(d2.y(), d2.x()) - t1;
    clamp(x);
  };

  double best[5] = {pose->thumb_tau, pose->thumb_spread, pose->gamma[kThumb],
                    pose->theta[kThumb][0], pose->theta[kThumb][1]};
  clamp(best);
  double best_cost = refine(best);
  auto try_start = [&](double* x) {
    const double c = refine(x);
    if (c < best_cost) {
      best_cost = c;
      for (int i = 0; i < 5; ++i) best[i] = x[i];
    }
  };
  {
    double x[5] = {pose->thumb_tau, pose->thumb_spread, pose->gamma[kThumb], 0, 0};
    clamp(x);
    chain_from_rays(x);
    try_start(x);
  }
  // Both cuts of the MCP ray with the sphere about the CMC.
  if (obs.w[kThumbMcp] > 0) {
    const Eigen::Vector3d ray =
        Eigen::Vector3d((obs.px[kThumbMcp].x() - camera.cx) / camera.fx,
                        (obs.px[kThumbMcp].y() - camera.cy) / camera.fy, 1.0)
            .normalized();
    const Eigen::Vector3d c = r * palm.cmc + o;
    const double rc = ray.dot(c);
    const double disc = rc * rc - c.squaredNorm() + p.kappa_thumb * p.kappa_thumb;
    if (disc > 0) {
      for (double sign : {-1.0, 1.0}) {
        const double t = rc + sign * std::sqrt(disc);
        if (t <= 1e-3) continue;
        const Eigen::Vector3d dir_cam = (t * ray - c).normalized();
        double x[5] = {0, 0, 0, 0.2, 0.2};
        ThumbAnglesFromDirection(p, r.transpose() * dir_cam, &x[0], &x[1]);
        clamp(x);
        chain_from_rays(x);
        try_start(x);
      }
    }
  }
  pose->thumb_tau = best[0];
  pose->thumb_spread = best[1];
  pose->gamma[kThumb] = best[2];
  pose->theta[kThumb][0] = best[3];
  pose->theta[kThumb][1] = best[4];
  return best_cost;
}

Eigen::Vector3d RotateAbout(const Eigen::Vector3d& a, double t, const Eigen::Vector3d& v) {
  const double c = std::cos(t), s = std::sin(t);
  return v * c + a.cross(v) * s + a * (a.dot(v) * (1 - c));
}

Eigen::Matrix3d ExpRotation(const Eigen::Vector3d& w) {
  const double t = w.norm();
  if (t < 1e-14) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(t, w / t).toRotationMatrix();
}

BaReport AdjustBundle(const CameraIntrinsics& camera, const std::vector<FrameObs>& obs,
                      const std::vector<double>& frame_w, const BaOptions& options,
                      HandProfile* profile, std::vector<HandPose>* poses) {
  const int frames = static_cast<int>(obs.size());
  const HandProfile& ref = options.reference != nullptr ? *options.reference : *profile;
  const double ki = profile->kappa_index;
  const ModelLimits& lim = profile->limits;

  // Bounds, relative-size rows, trust region, prior and difference steps.
  Eigen::VectorXd s_lo(kNumShared), s_hi(kNumShared), trust(kNumShared), fd(kNumShared),
      prior(kNumShared);
  // Palm: sides and angle within wide anatomical ranges of kappa_I (the
  // root may be a palm centre, as in STB, not only a wrist); arch offsets
  // within 15% of kappa_I; the CMC inside a cube-and-octahedron around the
  // root (rows below) that stays within the 0.8 kappa_I profile validation.
  // Thumb and finger lengths: 0.45 to 2 times the reference's (the initial
  // profile scaled to kappa_I).
  const Eigen::VectorXd s_ref0 = PackShared(ref);
  s_lo << 0.5 * ki, 15 * std::numbers::pi / 180, -0.15 * ki, -0.15 * ki, -0.15 * ki,
      -0.15 * ki, -0.7 * ki, -0.7 * ki, -0.7 * ki, 0.45 * s_ref0.tail<15>();
  s_hi << 1.4 * ki, 120 * std::numbers::pi / 180, 0.15 * ki, 0.15 * ki, 0.15 * ki, 0.15 * ki,
      0.7 * ki, 0.7 * ki, 0.7 * ki, 2.0 * s_ref0.tail<15>();
  trust = Eigen::VectorXd::Constant(kNumShared, 0.08 * ki);
  trust(1) = 0.15;
  fd = Eigen::VectorXd::Constant(kNumShared, 1e-7);
  fd(1) = 1e-6;
  prior = Eigen::VectorXd::Constant(kNumShared, options.prior_px2 / std::pow(0.1 * ki, 2));
  prior(1) = options.prior_px2 / std::pow(0.1, 2);
  // s_b / s_a within [lo, hi] as two rows each.
  Eigen::MatrixXd rows = Eigen::MatrixXd::Zero(0, kNumShared);
  Eigen::VectorXd row_rhs = Eigen::VectorXd::Zero(0);  // rows * s >= row_rhs
  auto ratio = [&rows, &row_rhs](int a, int b, double lo, double hi) {
    const Eigen::Index k = rows.rows();
    rows.conservativeResize(k + 2, kNumShared);
    row_rhs.conservativeResize(k + 2);
    row_rhs(k) = row_rhs(k + 1) = 0;
    rows.row(k).setZero();
    rows.row(k + 1).setZero();
    rows(k, b) = 1;
    rows(k, a) = -lo;
    rows(k + 1, a) = hi;
    rows(k + 1, b) = -1;
  };
  // Relative sizes within anatomical ranges around the reference hand's
  // ratios (the initial profile's: by default Buchholz et al.'s
  // proportions). The ranges cover every synthetic user (each length varied
  // by +-15% independently gives ratios within x0.74..1.35) and STB's hand
  // model (its pinky's distal phalanx is 1.6 x the reference ratio), and they
  // exclude the long-thumb minimum (metacarpal and proximal phalanx far too
  // long, distal far too short) that 2D alone cannot always rule out.
  auto rel = [&](int a, int b, double ref_a, double ref_b, double lo, double hi) {
    const double r0 = ref_b / ref_a;
    ratio(a, b, lo * r0, hi * r0);
  };
  for (int sx : {-1, 1}) {
    for (int sy : {-1, 1}) {
      for (int sz : {-1, 1}) {  // -(sx x + sy y + sz z) >= -1.06 kappa_I
        const Eigen::Index k = rows.rows();
        rows.conservativeResize(k + 1, kNumShared);
        rows.row(k).setZero();
        rows(k, 6) = -sx;
        rows(k, 7) = -sy;
        rows(k, 8) = -sz;
        row_rhs.conservativeResize(k + 1);
        row_rhs(k) = -1.06 * ki;
      }
    }
  }
  rel(9, 10, ref.kappa_thumb, ref.bone_length[kThumb][0], 0.65, 1.35);
  rel(10, 11, ref.bone_length[kThumb][0], ref.bone_length[kThumb][1], 0.7, 1.5);
  for (int f = kIndex; f < kNumFingers; ++f) {
    const int b = FingerShared(f);
    rel(b, b + 1, ref.bone_length[f][0], ref.bone_length[f][1], 0.65, 1.5);
    rel(b + 1, b + 2, ref.bone_length[f][1], ref.bone_length[f][2], 0.6, 1.7);
  }
  VecL q_lo = VecL::Constant(-kInf), q_hi = VecL::Constant(kInf), q_fd = VecL::Constant(1e-6);
  q_lo.segment<5>(kThumbLocal) << lim.tau_min, lim.thumb_spread_min, lim.gamma_min,
      lim.theta_min[kThumb][0], lim.theta_min[kThumb][1];
  q_hi.segment<5>(kThumbLocal) << lim.tau_max, lim.thumb_spread_max, lim.gamma_max,
      lim.theta_max[kThumb][0], lim.theta_max[kThumb][1];
  for (int f = kIndex; f < kNumFingers; ++f) {
    const int b = FingerLocal(f);
    q_lo(b) = lim.gamma_min;
    q_hi(b) = lim.gamma_max;
    for (int k = 0; k < 3; ++k) {
      q_lo(b + 1 + k) = lim.theta_min[f][k];
      q_hi(b + 1 + k) = lim.theta_max[f][k];
    }
  }

  Eigen::VectorXd s = PackShared(*profile).cwiseMax(s_lo).cwiseMin(s_hi);
  const Eigen::VectorXd s_ref = PackShared(ref);
  std::vector<Eigen::Matrix3d> r0(frames);
  std::vector<VecL> q(frames);
  for (int n = 0; n < frames; ++n) {
    r0[n] = (*poses)[n].hand_rotation;
    q[n] = PackLocal((*poses)[n]).cwiseMax(q_lo).cwiseMin(q_hi);
  }

  HandProfile scratch = *profile;
  HandPose pose_scratch;
  auto total_cost = [&](const Eigen::VectorXd& sv, const std::vector<VecL>& qv) {
    UnpackShared(sv, &scratch);
    double c = 0;
    for (int i = 0; i < kNumShared; ++i) c += prior(i) * std::pow(sv(i) - s_ref(i), 2);
    for (int n = 0; n < frames; ++n) {
      if (frame_w[n] <= 0) continue;
      UnpackLocal(qv[n], r0[n], &pose_scratch);
      c += frame_w[n] * FrameCost(camera, obs[n], scratch, pose_scratch);
    }
    return c;
  };

  BaReport rep;
  double cost = total_cost(s, q);
  rep.cost_before = cost;
  double mu = 1e-4;
  std::vector<MatN> nmat(frames);
  std::vector<VecN> rhs(frames);
  std::vector<std::array<bool, kNumLocal>> frozen(frames);
  std::vector<FrameFactor> factor(frames);
  std::vector<VecL> q_try = q;

  for (int it = 0; it < options.max_iterations; ++it) {
    // The palm shapes at s and at its palm-parameter perturbations are the
    // same for every frame.
    HandProfile p0 = *profile;
    UnpackShared(s, &p0);
    const PalmShape palm0 = PalmShape::FromProfile(p0);
    std::array<PalmShape, kPalmShared> palm_d;
    for (int i = 0; i < kPalmShared; ++i) {
      Eigen::VectorXd sd = s;
      sd(i) += fd(i);
      HandProfile pd = p0;
      UnpackShared(sd, &pd);
      palm_d[i] = PalmShape::FromProfile(pd);
    }
    const double* thumb_bones = p0.bone_length[kThumb].data();
    std::array<FingerBasis, kNumFingers> basis0;
    std::array<std::array<FingerBasis, kNumFingers>, kPalmShared> basis_d;
    for (int f = kIndex; f < kNumFingers; ++f) {
      basis0[f] = MakeBasis(p0, palm0, f);
      for (int i = 0; i < kPalmShared; ++i) basis_d[i][f] = MakeBasis(p0, palm_d[i], f);
    }

    for (int n = 0; n < frames; ++n) {
      if (frame_w[n] <= 0) continue;
      MatN& nm = nmat[n];
      VecN& g = rhs[n];
      nm.setZero();
      g.setZero();
      const Eigen::Matrix3d& r = r0[n];
      const VecL& qn = q[n];
      const Eigen::Vector3d o = qn.segment<3>(3);
      // Adds joint `joint` at hand point h with hand-frame derivatives
      // dh[c] along columns cols[c] (the rigid columns are added here).
      auto add_joint = [&](int joint, const Eigen::Vector3d& h, const Eigen::Vector3d* dh,
                           const int* cols, int ncols) {
        const double w = obs[n].w[joint];
        if (w <= 0) return;
        const Eigen::Vector3d rh = r * h;
        const Eigen::Vector3d pc = rh + o;
        if (!(pc.z() > 1e-3)) return;
        const double sw = std::sqrt(w);
        Eigen::Matrix<double, 2, 3> jp;
        jp << camera.fx / pc.z(), 0, -camera.fx * pc.x() / (pc.z() * pc.z()), 0,
            camera.fy / pc.z(), -camera.fy * pc.y() / (pc.z() * pc.z());
        jp *= sw;
        JointRows jr;
        jr.e = sw * Eigen::Vector2d(camera.fx * pc.x() / pc.z() + camera.cx - obs[n].px[joint].x(),
                                    camera.fy * pc.y() / pc.z() + camera.cy - obs[n].px[joint].y());
        const Eigen::Matrix<double, 2, 3> jrot = -jp * Skew(rh);
        for (int c = 0; c < 3; ++c) {
          jr.cols[jr.n] = c;
          jr.j.col(jr.n++) = jrot.col(c);
        }
        for (int c = 0; c < 3; ++c) {
          jr.cols[jr.n] = 3 + c;
          jr.j.col(jr.n++) = jp.col(c);
        }
        const Eigen::Matrix<double, 2, 3> jpr = jp * r;
        for (int c = 0; c < ncols; ++c) {
          jr.cols[jr.n] = cols[c];
          jr.j.col(jr.n++) = jpr * dh[c];
        }
        Accumulate(jr, &nm, &g);
      };

      // Palm group: wrist, MCPs, CMC; depend on the palm parameters only.
      {
        int cols[kPalmShared];
        Eigen::Vector3d dh[kPalmShared];
        for (int i = 0; i < kPalmShared; ++i) cols[i] = kNumLocal + i;
        for (int k = 0; k < 6; ++k) {
          const int joint = k < 5 ? (k == 0 ? kWrist : BaseJoint(k)) : kThumbCmc;
          const Eigen::Vector3d h = k < 5 ? palm0.points[k] : palm0.cmc;
          for (int i = 0; i < kPalmShared; ++i) {
            dh[i] = ((k < 5 ? palm_d[i].points[k] : palm_d[i].cmc) - h) / fd(i);
          }
          add_joint(joint, h, dh, cols, kPalmShared);
        }
      }
      // Thumb chain: MCP = cmc + kappa_T d(tau, spread), then the planar
      // chain of eq. 1 in the plane FingerRestFrameInHand gives for d. Angles
      // and lengths of the chain are differentiated analytically; tau,
      // spread and the palm parameters by re-evaluating the plane.
      {
        const double kt = s(kThumbShared);
        const double cg = std::cos(qn(8)), sg = std::sin(qn(8));
        double ca[2], sa[2], ak[2], bk[2];
        double phi = 0, acc_a = 0, acc_b = 0;
        for (int k = 0; k < 2; ++k) {
          phi += qn(9 + k);
          ca[k] = std::cos(phi);
          sa[k] = std::sin(phi);
          acc_a += thumb_bones[k] * ca[k];
          acc_b += thumb_bones[k] * sa[k];
          ak[k] = acc_a;
          bk[k] = acc_b;
        }
        struct Plane {
          Eigen::Vector3d d, base, dir, normal, rest;
        };
        auto plane = [&](const PalmShape& pal, double tau, double spread) {
          Plane pl;
          pl.d = std::cos(spread) * pal.u_root +
                 std::sin(spread) * (std::cos(tau) * pal.radial_root + std::sin(tau) * pal.normal_root);
          FingerRestFrameInHand(p0, pal, kThumb, pl.d, &pl.rest, &pl.normal);
          pl.base = pal.cmc + kt * pl.d;
          pl.dir = pl.rest * cg + pl.normal.cross(pl.rest) * sg +
                   pl.normal * (pl.normal.dot(pl.rest) * (1 - cg));
          return pl;
        };
        auto points = [&](const Plane& pl, Eigen::Vector3d* out) {
          out[0] = pl.base;
          for (int k = 0; k < 2; ++k) out[k + 1] = pl.base + ak[k] * pl.dir + bk[k] * pl.normal;
        };
        const Plane pl0 = plane(palm0, qn(6), qn(7));
        Eigen::Vector3d pts[3];
        points(pl0, pts);
        const Eigen::Vector3d ddir = -pl0.rest * sg + pl0.normal.cross(pl0.rest) * cg +
                                     pl0.normal * (pl0.normal.dot(pl0.rest) * sg);
        Eigen::Vector3d bone_dir[2], bone_perp[2];
        for (int l = 0; l < 2; ++l) {
          bone_dir[l] = ca[l] * pl0.dir + sa[l] * pl0.normal;
          bone_perp[l] = -sa[l] * pl0.dir + ca[l] * pl0.normal;
        }
        // Columns: tau, spread, gamma, theta1, theta2, palm (9), kappa_T,
        // bones (2).
        constexpr int kCols = 5 + kPalmShared + 3;
        int cols[kCols];
        for (int i = 0; i < 5; ++i) cols[i] = kThumbLocal + i;
        for (int i = 0; i < kPalmShared; ++i) cols[5 + i] = kNumLocal + i;
        for (int i = 0; i < 3; ++i) cols[5 + kPalmShared + i] = kNumLocal + kThumbShared + i;
        Eigen::Vector3d dh[3][kCols];
        for (int i = 0; i < 2; ++i) {  // tau, spread
          double h = q_fd(kThumbLocal + i);
          if (qn(kThumbLocal + i) + h > q_hi(kThumbLocal + i)) h = -h;
          const Plane pl = plane(palm0, qn(6) + (i == 0 ? h : 0), qn(7) + (i == 1 ? h : 0));
          Eigen::Vector3d pd[3];
          points(pl, pd);
          for (int k = 0; k < 3; ++k) dh[k][i] = (pd[k] - pts[k]) / h;
        }
        for (int k = 0; k < 3; ++k) {
          dh[k][2] = k == 0 ? Eigen::Vector3d::Zero() : Eigen::Vector3d(ak[k - 1] * ddir);
          for (int m = 0; m < 2; ++m) {
            Eigen::Vector3d v = Eigen::Vector3d::Zero();
            for (int l = m; l < k; ++l) v += thumb_bones[l] * bone_perp[l];
            dh[k][3 + m] = v;
          }
          dh[k][5 + kPalmShared] = pl0.d;
          for (int l = 0; l < 2; ++l) {
            dh[k][6 + kPalmShared + l] = l < k ? bone_dir[l] : Eigen::Vector3d::Zero();
          }
        }
        for (int i = 0; i < kPalmShared; ++i) {
          const Plane pl = plane(palm_d[i], qn(6), qn(7));
          Eigen::Vector3d pd[3];
          points(pl, pd);
          for (int k = 0; k < 3; ++k) dh[k][5 + i] = (pd[k] - pts[k]) / fd(i);
        }
        for (int k = 0; k < 3; ++k) add_joint(kThumbMcp + k, pts[k], dh[k], cols, kCols);
      }
      // Finger chains, differentiated analytically: p_k = base + a_k dir +
      // b_k normal with dir = RotateAbout(normal, gamma, rest) (PlanarChain);
      // the palm parameters move base, rest and normal only.
      for (int f = kIndex; f < kNumFingers; ++f) {
        const int lb = FingerLocal(f), sb = FingerShared(f);
        const double* bones = p0.bone_length[f].data();
        const double cg = std::cos(qn(lb)), sg = std::sin(qn(lb));
        auto rot = [cg, sg](const Eigen::Vector3d& ax, const Eigen::Vector3d& v) {
          return Eigen::Vector3d(v * cg + ax.cross(v) * sg + ax * (ax.dot(v) * (1 - cg)));
        };
        const FingerBasis& fb = basis0[f];
        const Eigen::Vector3d dir = rot(fb.normal, fb.rest);
        const Eigen::Vector3d ddir = -fb.rest * sg + fb.normal.cross(fb.rest) * cg +
                                     fb.normal * (fb.normal.dot(fb.rest) * sg);
        double ca[3], sa[3], ak[3], bk[3];
        double phi = 0, acc_a = 0, acc_b = 0;
        for (int k = 0; k < 3; ++k) {
          phi += qn(lb + 1 + k);
          ca[k] = std::cos(phi);
          sa[k] = std::sin(phi);
          acc_a += bones[k] * ca[k];
          acc_b += bones[k] * sa[k];
          ak[k] = acc_a;
          bk[k] = acc_b;
        }
        Eigen::Vector3d bone_dir[3], bone_perp[3];
        for (int l = 0; l < 3; ++l) {
          bone_dir[l] = ca[l] * dir + sa[l] * fb.normal;
          bone_perp[l] = -sa[l] * dir + ca[l] * fb.normal;
        }
        int cols[16];
        for (int i = 0; i < 4; ++i) cols[i] = lb + i;
        for (int i = 0; i < kPalmShared; ++i) cols[4 + i] = kNumLocal + i;
        for (int i = 0; i < 3; ++i) cols[4 + kPalmShared + i] = kNumLocal + sb + i;
        for (int k = 0; k < 3; ++k) {
          const Eigen::Vector3d pk = fb.base + ak[k] * dir + bk[k] * fb.normal;
          Eigen::Vector3d dh[16];
          dh[0] = ak[k] * ddir;
          for (int m = 0; m < 3; ++m) {
            Eigen::Vector3d v = Eigen::Vector3d::Zero();
            for (int l = m; l <= k; ++l) v += bones[l] * bone_perp[l];
            dh[1 + m] = m <= k ? v : Eigen::Vector3d::Zero();
          }
          for (int i = 0; i < kPalmShared; ++i) {
            const FingerBasis& bi = basis_d[i][f];
            const Eigen::Vector3d pi = bi.base + ak[k] * rot(bi.normal, bi.rest) + bk[k] * bi.normal;
            dh[4 + i] = (pi - pk) / fd(i);
          }
          for (int l = 0; l < 3; ++l) {
            dh[4 + kPalmShared + l] = l <= k ? bone_dir[l] : Eigen::Vector3d::Zero();
          }
          add_joint(ChainJoint(f, k + 1), pk, dh, cols, 16);
        }
      }
      for (int a = 0; a < kN; ++a) {
        for (int b = a + 1; b < kN; ++b) nm(b, a) = nm(a, b);
      }
      // A pose parameter on its bound that the data push outward stays
      // there this step (active-set handling of the pose bounds).
      for (int i = 0; i < kNumLocal; ++i) {
        const bool lo = qn(i) <= q_lo(i) + 1e-9 && g(i) > 0;
        const bool hi = qn(i) >= q_hi(i) - 1e-9 && g(i) < 0;
        frozen[n][i] = lo || hi;
        if (frozen[n][i]) {
          nm.row(i).setZero();
          nm.col(i).setZero();
          g(i) = 0;
        }
      }
    }

    bool accepted = false;
    bool converged = false;
    double new_cost = cost;
    Eigen::VectorXd s_try;
    for (int tries = 0; tries < 8 && !accepted; ++tries) {
      for (int n = 0; n < frames; ++n) {
        if (frame_w[n] > 0) Eliminate(nmat[n], rhs[n], frozen[n], mu, &factor[n]);
      }
      // The shape step: the quadratic program of §2.3 on the reduced system.
      double predicted = 0;  // decrease of the quadratic model
      auto shape_step = [&]() -> Eigen::VectorXd {
        if (options.hold_shape) return Eigen::VectorXd::Zero(kNumShared);
        Eigen::MatrixXd hs = Eigen::MatrixXd::Zero(kNumShared, kNumShared);
        Eigen::VectorXd gs = Eigen::VectorXd::Zero(kNumShared);
        for (int n = 0; n < frames; ++n) {
          if (frame_w[n] <= 0) continue;
          hs += frame_w[n] * factor[n].c;
          gs += frame_w[n] * factor[n].g;
        }
        for (int i = 0; i < kNumShared; ++i) {
          hs(i, i) += prior(i);
          gs(i) += prior(i) * (s(i) - s_ref(i));
        }
        hs = 0.5 * (hs + hs.transpose());
        const double tr = hs.trace() / kNumShared;
        for (int i = 0; i < kNumShared; ++i) hs(i, i) += mu * hs(i, i) + 1e-12 * (1 + tr);
        for (int pass = 0; pass < 2; ++pass) {
          QpProblem qp = QpProblem::Zero(kNumShared);
          qp.hessian = hs;
          qp.gradient = gs;
          for (int i = 0; i < kNumShared; ++i) {
            double lo = s_lo(i) - s(i), hi = s_hi(i) - s(i);
            if (pass == 0) {
              lo = std::max(lo, -trust(i));
              hi = std::min(hi, trust(i));
            }
            qp.AddBounds(i, lo, hi);
          }
          for (int k = 0; k < rows.rows(); ++k) {
            qp.AddInequality(rows.row(k).transpose(), row_rhs(k) - rows.row(k).dot(s));
          }
          auto sol = SolveQp(qp);
          if (sol.ok()) {
            predicted = -sol->objective;
            return sol->x;
          }
        }
        return Eigen::VectorXd();
      };
      Eigen::VectorXd ds = shape_step();
      if (ds.size() == 0) {
        rep.qp_failed = true;
        break;
      }
      // Pose parameters the step would push through their bounds are held
      // on the bound (a known displacement) and the frame is eliminated
      // again, so the shape step accounts for them: one active-set pass.
      std::vector<VecL> held(frames, VecL::Zero());
      std::vector<std::array<bool, kNumLocal>> is_held(frames);
      bool any_held = false;
      for (int n = 0; n < frames; ++n) {
        is_held[n].fill(false);
        if (frame_w[n] <= 0) continue;
        const VecL dq = BackSubstitute(factor[n], ds);
        std::array<bool, kNumLocal> fz = frozen[n];
        bool changed = false;
        for (int i = 0; i < kNumLocal; ++i) {
          if (frozen[n][i]) continue;
          const double v = q[n](i) + dq(i);
          if (v < q_lo(i) || v > q_hi(i)) {
            held[n](i) = std::clamp(v, q_lo(i), q_hi(i)) - q[n](i);
            is_held[n][i] = fz[i] = true;
            changed = true;
          }
        }
        if (!changed) continue;
        any_held = true;
        MatN nm = nmat[n];
        VecN r = rhs[n];
        for (int i = 0; i < kNumLocal; ++i) {
          if (!is_held[n][i]) continue;
          r += nm.col(i) * held[n](i);
        }
        for (int i = 0; i < kNumLocal; ++i) {
          if (!is_held[n][i]) continue;
          nm.row(i).setZero();
          nm.col(i).setZero();
          r(i) = 0;
        }
        Eliminate(nm, r, fz, mu, &factor[n]);
      }
      if (any_held) {
        ds = shape_step();
        if (ds.size() == 0) {
          rep.qp_failed = true;
          break;
        }
      }
      // Nothing left to gain by the model's own account: converged.
      if (!options.hold_shape && predicted < 1e-4 * cost) {
        converged = true;
        break;
      }
      s_try = s + ds;
      for (int n = 0; n < frames; ++n) {
        if (frame_w[n] <= 0) continue;
        const VecL dq = BackSubstitute(factor[n], ds);
        for (int i = 0; i < kNumLocal; ++i) {
          double v = q[n](i);
          if (is_held[n][i]) {
            v += held[n](i);
          } else if (!frozen[n][i]) {
            // A per-angle trust region: an ill-determined angle (a finger
            // plane almost containing its rays) must not swing far on a
            // linearisation.
            v += i < 3 || i >= 6 ? std::clamp(dq(i), -kMaxAngleStep, kMaxAngleStep) : dq(i);
          }
          q_try[n](i) = std::clamp(v, q_lo(i), q_hi(i));
        }
      }
      new_cost = total_cost(s_try, q_try);
      if (new_cost < cost) {
        accepted = true;
        mu = std::max(1e-8, mu * 0.5);
      } else {
        mu *= 4;
      }
    }
    if (!accepted || converged) break;
    const double gain = cost - new_cost;
    s = s_try;
    for (int n = 0; n < frames; ++n) {
      if (frame_w[n] <= 0) continue;
      // Re-base the rotation so the increment is linearised at zero.
      r0[n] = ExpRotation(q_try[n].head<3>()) * r0[n];
      q[n] = q_try[n];
      q[n].head<3>().setZero();
      q_try[n] = q[n];
    }
    cost = new_cost;
    rep.iterations = it + 1;
    if (gain < 1e-4 * cost) break;
  }

  UnpackShared(s, profile);
  for (int n = 0; n < frames; ++n) {
    if (frame_w[n] > 0) UnpackLocal(q[n], r0[n], &(*poses)[n]);
  }
  rep.cost_after = cost;
  return rep;
}

}  // namespace handlift::calib
