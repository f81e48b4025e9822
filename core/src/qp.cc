// Goldfarb & Idnani, "A numerically stable dual method for solving strictly
// convex quadratic programs", Math. Programming 27 (1983). The factorisation
// follows their paper (and Powell's / quadprog's presentation): H = L L',
// J = L^-T Q, and the active normals N satisfy Q' L^-1 N = [R; 0] with R upper
// triangular; adding or dropping a constraint is a sweep of Givens rotations.
// Singular H: proximal-point rounds (Rockafellar 1976) of strictly convex
// problems, see docs/qp.md.
#include "handlift/core/qp.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace handlift {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// A new normal whose component outside the active span (in the H metric) is
// below this fraction of its length is treated as linearly dependent.
constexpr double kDependentRel = 1e-10;
// Dual step entries below this (relative) do not limit the step.
constexpr double kDualStepEps = 1e-14;

// Unit-norm constraint rows; zero rows are handled by the caller.
struct Rows {
  Eigen::MatrixXd a;
  Eigen::VectorXd b;
  Eigen::VectorXd norm;     // original row norms
  std::vector<int> origin;  // original row index of each kept row
};

struct PdResult {
  Eigen::VectorXd x;
  std::vector<int> active_in;  // kept-row indices into the inequality Rows
  Eigen::VectorXd u_eq;        // per kept equality row
  Eigen::VectorXd u_in;        // per kept inequality row
  int iterations = 0;
};

// Givens pair (c, s) with [c s; -s c] [a; b] = [h; 0].
void Givens(double a, double b, double* c, double* s, double* h) {
  *h = std::hypot(a, b);
  if (*h == 0) {
    *c = 1;
    *s = 0;
  } else {
    *c = a / *h;
    *s = b / *h;
  }
}

// Columns j, k of m <- (c m_j + s m_k, -s m_j + c m_k): m <- m G'.
void RotateColumns(Eigen::MatrixXd* m, int j, int k, double c, double s) {
  for (int r = 0; r < m->rows(); ++r) {
    const double a = (*m)(r, j), b = (*m)(r, k);
    (*m)(r, j) = c * a + s * b;
    (*m)(r, k) = -s * a + c * b;
  }
}

// The dual method for strictly convex H (given by its Cholesky factor).
class DualSolver {
 public:
  DualSolver(const Eigen::LLT<Eigen::MatrixXd>& llt, const Eigen::VectorXd& g,
             const Rows& eq, const Rows& in, double tol, int max_iter)
      : n_(static_cast<int>(g.size())), g_(g), eq_(eq), in_(in), tol_(tol),
        max_iter_(max_iter) {
    // J = L^-T = U^-1 with U = L'.
    j_ = llt.matrixU().solve(Eigen::MatrixXd::Identity(n_, n_));
    x_ = llt.solve(-g_);
    r_ = Eigen::MatrixXd::Zero(n_, n_);
    u_ = Eigen::VectorXd::Zero(n_);
  }

  absl::StatusOr<PdResult> Run(const std::vector<int>& warm) {
    const int me = static_cast<int>(eq_.b.size());
    const int mi = static_cast<int>(in_.b.size());
    std::vector<double> eq_sign(me, 1.0);
    // Equalities first: each is a full step from the current point and is
    // never dropped afterwards.
    for (int i = 0; i < me; ++i) {
      double sign = eq_.a.row(i).dot(x_) - eq_.b(i) > 0 ? -1.0 : 1.0;
      eq_sign[i] = sign;
      const Eigen::VectorXd np = sign * eq_.a.row(i).transpose();
      const double bp = sign * eq_.b(i);
      const double s = np.dot(x_) - bp;
      Step(np);
      if (d2_norm_ <= kDependentRel * d_.norm()) {
        if (std::abs(s) <= tol_ * (1 + std::abs(bp))) continue;  // redundant
        return absl::FailedPreconditionError(absl::StrCat(
            "QP infeasible: equality ", eq_.origin[i],
            " contradicts the preceding equalities"));
      }
      const double t = -s / (d2_norm_ * d2_norm_);
      x_ += t * z_;
      u_.head(q_) -= t * rstep_;
      Add(i, t);
      ++iterations_;
    }

    std::vector<char> is_warm(mi, 0);
    for (int w : warm) {
      if (w >= 0 && w < static_cast<int>(in_.origin.size())) is_warm[w] = 1;
    }
    std::vector<char> active(mi, 0);
    while (true) {
      // Any violated constraint may be added next (the method's correctness
      // does not depend on the choice); warm-start hints go first.
      int p = -1;
      double worst = 0;
      bool p_warm = false;
      for (int i = 0; i < mi; ++i) {
        if (active[i]) continue;
        const double s = in_.a.row(i).dot(x_) - in_.b(i);
        if (s >= -tol_ * (1 + std::abs(in_.b(i)))) continue;
        const bool w = is_warm[i];
        if (p < 0 || (w && !p_warm) || (w == p_warm && s < worst)) {
          p = i;
          worst = s;
          p_warm = w;
        }
      }
      if (p < 0) break;
      const Eigen::VectorXd np = in_.a.row(p).transpose();
      const double bp = in_.b(p);
      double up = 0;
      while (true) {
        if (++iterations_ > max_iter_) {
          return absl::ResourceExhaustedError(absl::StrCat(
              "QP: iteration cap of ", max_iter_, " active-set changes reached"));
        }
        Step(np);
        double t1 = kInf;
        int l = -1;
        const double rmax = q_ > 0 ? rstep_.lpNorm<Eigen::Infinity>() : 0.0;
        for (int k = 0; k < q_; ++k) {
          if (act_[k] < kIneqBase) continue;  // equalities are never dropped
          if (rstep_(k) > kDualStepEps * (1 + rmax)) {
            const double ratio = std::max(0.0, u_(k)) / rstep_(k);
            if (ratio < t1) {
              t1 = ratio;
              l = k;
            }
          }
        }
        const bool dependent = d2_norm_ <= kDependentRel * d_.norm();
        const double t2 =
            dependent ? kInf : -(np.dot(x_) - bp) / (d2_norm_ * d2_norm_);
        const double t = std::min(t1, t2);
        if (t == kInf) {
          std::vector<int> names;
          for (int k = 0; k < q_; ++k) {
            names.push_back(act_[k] >= kIneqBase
                                ? in_.origin[act_[k] - kIneqBase]
                                : -1 - eq_.origin[act_[k]]);
          }
          return absl::FailedPreconditionError(absl::StrCat(
              "QP infeasible: inequality ", in_.origin[p],
              " cannot be satisfied together with the active constraints {",
              absl::StrJoin(names, ","), "} (negative = equality -1-i)"));
        }
        if (t2 == kInf) {  // dual step only: the blocking constraint leaves
          u_.head(q_) -= t * rstep_;
          up += t;
          active[act_[l] - kIneqBase] = 0;
          Drop(l);
          continue;
        }
        x_ += t * z_;
        u_.head(q_) -= t * rstep_;
        up += t;
        if (t2 <= t1) {
          Add(kIneqBase + p, up);
          active[p] = 1;
          break;
        }
        active[act_[l] - kIneqBase] = 0;
        Drop(l);
      }
    }

    PdResult res;
    res.x = x_;
    res.iterations = iterations_;
    res.u_eq = Eigen::VectorXd::Zero(me);
    res.u_in = Eigen::VectorXd::Zero(mi);
    for (int k = 0; k < q_; ++k) {
      if (act_[k] >= kIneqBase) {
        res.u_in(act_[k] - kIneqBase) = std::max(0.0, u_(k));
        res.active_in.push_back(act_[k] - kIneqBase);
      } else {
        res.u_eq(act_[k]) = eq_sign[act_[k]] * u_(k);
      }
    }
    std::sort(res.active_in.begin(), res.active_in.end());
    return res;
  }

 private:
  static constexpr int kIneqBase = 1 << 28;

  // Primal direction z_ and dual direction rstep_ for adding normal np.
  void Step(const Eigen::VectorXd& np) {
    d_ = j_.transpose() * np;
    const int rest = n_ - q_;
    z_ = j_.rightCols(rest) * d_.tail(rest);
    d2_norm_ = d_.tail(rest).norm();
    if (q_ > 0) {
      rstep_ = r_.topLeftCorner(q_, q_).triangularView<Eigen::Upper>().solve(
          d_.head(q_));
    } else {
      rstep_.resize(0);
    }
  }

  // Appends constraint `id` with multiplier `u` using d_ from the last Step.
  void Add(int id, double u) {
    for (int k = n_ - 1; k > q_; --k) {
      double c, s, h;
      Givens(d_(k - 1), d_(k), &c, &s, &h);
      if (s == 0) continue;
      d_(k - 1) = h;
      d_(k) = 0;
      RotateColumns(&j_, k - 1, k, c, s);
    }
    r_.col(q_).head(q_ + 1) = d_.head(q_ + 1);
    act_.push_back(id);
    u_(q_) = u;
    ++q_;
  }

  // Removes the active constraint at position l and retriangularises R.
  void Drop(int l) {
    for (int k = l; k < q_ - 1; ++k) {
      r_.col(k).head(k + 2) = r_.col(k + 1).head(k + 2);
      u_(k) = u_(k + 1);
      act_[k] = act_[k + 1];
    }
    r_.col(q_ - 1).setZero();
    u_(q_ - 1) = 0;
    act_.pop_back();
    --q_;
    for (int k = l; k < q_; ++k) {
      double c, s, h;
      Givens(r_(k, k), r_(k + 1, k), &c, &s, &h);
      if (s == 0) continue;
      for (int col = k; col < q_; ++col) {
        const double a = r_(k, col), b = r_(k + 1, col);
        r_(k, col) = c * a + s * b;
        r_(k + 1, col) = -s * a + c * b;
      }
      r_(k + 1, k) = 0;
      RotateColumns(&j_, k, k + 1, c, s);
    }
    // Row q_ of R (now outside the active block) must not leak into the next
    // column added.
    r_.row(q_).setZero();
  }

  const int n_;
  const Eigen::VectorXd& g_;
  const Rows& eq_;
  const Rows& in_;
  const double tol_;
  const int max_iter_;
  Eigen::MatrixXd j_, r_;
  Eigen::VectorXd x_, u_, d_, z_, rstep_;
  double d2_norm_ = 0;
  std::vector<int> act_;
  int q_ = 0;
  int iterations_ = 0;
};

absl::Status CheckFinite(const Eigen::MatrixXd& m, absl::string_view name) {
  if (!m.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat("QP: ", name, " has non-finite entries"));
  }
  return absl::OkStatus();
}

// Scales rows to unit norm. A zero row is dropped if 0 (=|>=) b holds, else
// the problem is infeasible.
absl::StatusOr<Rows> Normalise(const Eigen::MatrixXd& a, const Eigen::VectorXd& b,
                               bool equality, double tol) {
  Rows r;
  const int m = static_cast<int>(b.size());
  r.a.resize(m, a.cols());
  r.b.resize(m);
  r.norm.resize(m);
  int kept = 0;
  for (int i = 0; i < m; ++i) {
    double nrm = a.row(i).norm();
    // Squares of entries beyond ~1e154 overflow and of entries below
    // ~1e-154 underflow: such a row would be dropped as 0 >= 0, or read as
    // a zero row, without the scaled norm.
    if (!std::isfinite(nrm) || nrm == 0) nrm = a.row(i).stableNorm();
    if (!std::isfinite(nrm)) {
      return absl::InvalidArgumentError(absl::StrCat("QP: ", equality ? "equality " : "inequality ",
                                                     i, "'s row has a norm beyond double range"));
    }
    if (nrm == 0) {
      const bool ok = equality ? std::abs(b(i)) <= tol * (1 + std::abs(b(i)))
                               : b(i) <= tol * (1 + std::abs(b(i)));
      if (!ok) {
        return absl::FailedPreconditionError(absl::StrCat(
            "QP infeasible: ", equality ? "equality " : "inequality ", i,
            " has a zero row and right-hand side ", b(i)));
      }
      continue;
    }
    r.a.row(kept) = a.row(i) / nrm;
    r.b(kept) = b(i) / nrm;
    r.norm(kept) = nrm;
    r.origin.push_back(i);
    ++kept;
  }
  r.a.conservativeResize(kept, a.cols());
  r.b.conservativeResize(kept);
  r.norm.conservativeResize(kept);
  return r;
}

}  // namespace

QpProblem QpProblem::Zero(int n) {
  QpProblem p;
  p.hessian = Eigen::MatrixXd::Zero(n, n);
  p.gradient = Eigen::VectorXd::Zero(n);
  p.eq_matrix.resize(0, n);
  p.eq_rhs.resize(0);
  p.ineq_matrix.resize(0, n);
  p.ineq_rhs.resize(0);
  return p;
}

void QpProblem::AddEquality(const Eigen::VectorXd& a, double b) {
  const Eigen::Index m = eq_rhs.size();
  eq_matrix.conservativeResize(m + 1, a.size());
  eq_matrix.row(m) = a.transpose();
  eq_rhs.conservativeResize(m + 1);
  eq_rhs(m) = b;
}

void QpProblem::AddInequality(const Eigen::VectorXd& a, double b) {
  const Eigen::Index m = ineq_rhs.size();
  ineq_matrix.conservativeResize(m + 1, a.size());
  ineq_matrix.row(m) = a.transpose();
  ineq_rhs.conservativeResize(m + 1);
  ineq_rhs(m) = b;
}

void QpProblem::AddBounds(int i, double lo, double hi) {
  const Eigen::Index n = gradient.size();
  if (std::isfinite(lo)) AddInequality(Eigen::VectorXd::Unit(n, i), lo);
  if (std::isfinite(hi)) AddInequality(-Eigen::VectorXd::Unit(n, i), -hi);
}

absl::StatusOr<QpSolution> SolveQp(const QpProblem& problem, const QpOptions& options) {
  const Eigen::Index n = problem.gradient.size();
  if (n < 1) return absl::InvalidArgumentError("QP: need at least one variable");
  if (problem.hessian.rows() != n || problem.hessian.cols() != n) {
    return absl::InvalidArgumentError(absl::StrCat("QP: hessian is ", problem.hessian.rows(), "x",
                                                   problem.hessian.cols(), ", gradient has ", n,
                                                   " entries"));
  }
  auto check_rows = [n](const Eigen::MatrixXd& a, const Eigen::VectorXd& b,
                        absl::string_view name) -> absl::Status {
    if (a.rows() != b.size() || (a.rows() > 0 && a.cols() != n)) {
      return absl::InvalidArgumentError(absl::StrCat("QP: ", name, " matrix is ", a.rows(), "x",
                                                     a.cols(), " with ", b.size(),
                                                     " right-hand sides; need m x ", n));
    }
    return absl::OkStatus();
  };
  if (auto s = check_rows(problem.eq_matrix, problem.eq_rhs, "equality"); !s.ok()) return s;
  if (auto s = check_rows(problem.ineq_matrix, problem.ineq_rhs, "inequality"); !s.ok()) return s;
  for (auto [m, name] : {std::pair{&problem.hessian, "hessian"},
                         std::pair{&problem.eq_matrix, "equality matrix"},
                         std::pair{&problem.ineq_matrix, "inequality matrix"}}) {
    if (auto s = CheckFinite(*m, name); !s.ok()) return s;
  }
  if (!problem.gradient.allFinite() || !problem.eq_rhs.allFinite() ||
      !problem.ineq_rhs.allFinite()) {
    return absl::InvalidArgumentError("QP: gradient or right-hand sides have non-finite entries");
  }
  if (!(options.tolerance > 0 && std::isfinite(options.tolerance))) {
    return absl::InvalidArgumentError(
        absl::StrCat("QP: tolerance must be finite and > 0, got ", options.tolerance));
  }
  const double hmax = problem.hessian.cwiseAbs().maxCoeff();
  if ((problem.hessian - problem.hessian.transpose()).cwiseAbs().maxCoeff() >
      1e-10 * (1 + hmax)) {
    return absl::InvalidArgumentError("QP: hessian is not symmetric");
  }
  const Eigen::MatrixXd h = 0.5 * (problem.hessian + problem.hessian.transpose());
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(h, Eigen::EigenvaluesOnly);
  const double lmin = eig.eigenvalues()(0);
  const double lmax = eig.eigenvalues()(n - 1);
  if (lmin < -1e-10 * std::max(lmax, 1e-300) && lmin < -1e-300) {
    return absl::InvalidArgumentError(absl::StrCat(
        "QP: hessian is not positive semidefinite (smallest eigenvalue ", lmin, ")"));
  }

  const double tol = options.tolerance;
  const Eigen::MatrixXd a_eq =
      problem.eq_matrix.rows() > 0 ? problem.eq_matrix : Eigen::MatrixXd(0, n);
  const Eigen::MatrixXd a_in =
      problem.ineq_matrix.rows() > 0 ? problem.ineq_matrix : Eigen::MatrixXd(0, n);
  auto eq_or = Normalise(a_eq, problem.eq_rhs, true, tol);
  if (!eq_or.ok()) return eq_or.status();
  auto in_or = Normalise(a_in, problem.ineq_rhs, false, tol);
  if (!in_or.ok()) return in_or.status();
  const Rows& eq = *eq_or;
  const Rows& in = *in_or;
  const int me = static_cast<int>(eq.b.size());
  const int mi = static_cast<int>(in.b.size());
  const int max_iter = options.max_iterations > 0
                           ? options.max_iterations
                           : 20 * static_cast<int>(n + me + mi) + 100;
  // Warm-start hints are original inequality indices; map them to kept rows.
  std::vector<int> warm;
  for (int w : options.warm_start_active) {
    for (int k = 0; k < mi; ++k) {
      if (in.origin[k] == w) warm.push_back(k);
    }
  }

  QpSolution sol;
  PdResult pd;
  const bool definite = lmax > 0 && lmin > 1e-10 * lmax;
  if (definite) {
    Eigen::LLT<Eigen::MatrixXd> llt(h);
    if (llt.info() != Eigen::Success) {
      return absl::InvalidArgumentError("QP: Cholesky factorisation of the hessian failed");
    }
    DualSolver solver(llt, problem.gradient, eq, in, tol, max_iter);
    auto r = solver.Run(warm);
    if (!r.ok()) return r.status();
    pd = *std::move(r);
    sol.iterations = pd.iterations;
  } else {
    // Proximal point: x_{k+1} = argmin f(x) + mu/2 |x - x_k|^2 over the
    // feasible set. Each round is strictly convex; the stationarity residual
    // of the original problem after a round is mu |x_{k+1} - x_k|.
    const double mu =
        lmax > 0 ? 1e-6 * lmax : 1e-6 * std::max(1.0, problem.gradient.lpNorm<Eigen::Infinity>());
    const Eigen::MatrixXd hm = h + mu * Eigen::MatrixXd::Identity(n, n);
    Eigen::LLT<Eigen::MatrixXd> llt(hm);
    if (llt.info() != Eigen::Success) {
      return absl::InvalidArgumentError("QP: Cholesky factorisation of the regularised hessian failed");
    }
    Eigen::VectorXd xk = Eigen::VectorXd::Zero(n);
    Eigen::VectorXd prev_step = Eigen::VectorXd::Zero(n);
    int steady = 0;
    bool converged = false;
    for (int round = 0; round < options.max_proximal_rounds; ++round) {
      const Eigen::VectorXd gk = problem.gradient - mu * xk;
      DualSolver solver(llt, gk, eq, in, tol, max_iter);
      auto r = solver.Run(warm);
      if (!r.ok()) return r.status();
      pd = *std::move(r);
      sol.iterations += pd.iterations;
      sol.proximal_rounds = round + 1;
      warm = pd.active_in;
      const Eigen::VectorXd step = pd.x - xk;
      xk = pd.x;
      const double scale = 1 + problem.gradient.lpNorm<Eigen::Infinity>() +
                           hmax * xk.lpNorm<Eigen::Infinity>();
      if (mu * step.lpNorm<Eigen::Infinity>() <= 1e-2 * tol * scale) {
        converged = true;
        break;
      }
      // A constant nonzero step means the iterates run along a ray on which
      // the objective decreases without bound.
      if ((step - prev_step).norm() <= 1e-6 * step.norm()) {
        if (++steady >= 5) {
          return absl::FailedPreconditionError(
              "QP unbounded: the objective decreases without bound along a feasible ray");
        }
      } else {
        steady = 0;
      }
      prev_step = step;
    }
    if (!converged) {
      return absl::ResourceExhaustedError(absl::StrCat(
          "QP: proximal rounds did not converge within ", options.max_proximal_rounds));
    }
  }

  sol.x = pd.x;
  sol.objective = 0.5 * sol.x.dot(h * sol.x) + problem.gradient.dot(sol.x);
  sol.eq_multipliers = Eigen::VectorXd::Zero(problem.eq_rhs.size());
  sol.ineq_multipliers = Eigen::VectorXd::Zero(problem.ineq_rhs.size());
  for (int k = 0; k < me; ++k) sol.eq_multipliers(eq.origin[k]) = pd.u_eq(k) / eq.norm(k);
  for (int k = 0; k < mi; ++k) sol.ineq_multipliers(in.origin[k]) = pd.u_in(k) / in.norm(k);
  for (int k : pd.active_in) sol.active_inequalities.push_back(in.origin[k]);
  std::sort(sol.active_inequalities.begin(), sol.active_inequalities.end());
  return sol;
}

}  // namespace handlift
