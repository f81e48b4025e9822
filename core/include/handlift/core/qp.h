// A small dense convex quadratic-programming solver (Goldfarb-Idnani dual
// active-set method), for the calibrator's bone-length and palm problems:
//
//   minimise    1/2 x'Hx + g'x
//   subject to  A_eq x  = b_eq
//               A_in x >= b_in
//
// H must be symmetric positive semidefinite. Sized for tiny problems (a few
// to a few dozen variables, dense); the cost is O(n^3 + iterations * n^2).
// Why our own solver and not a library: docs/qp.md.
#ifndef HANDLIFT_CORE_QP_H_
#define HANDLIFT_CORE_QP_H_

#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"

namespace handlift {

struct QpProblem {
  Eigen::MatrixXd hessian;   // H, n x n, symmetric PSD
  Eigen::VectorXd gradient;  // g, n
  // Equality constraints A_eq x = b_eq: me x n and me (me may be 0; an empty
  // 0 x 0 matrix is also accepted).
  Eigen::MatrixXd eq_matrix;
  Eigen::VectorXd eq_rhs;
  // Inequality constraints A_in x >= b_in: mi x n and mi (mi may be 0).
  Eigen::MatrixXd ineq_matrix;
  Eigen::VectorXd ineq_rhs;

  // A problem with n variables, no constraints, H = 0, g = 0.
  static QpProblem Zero(int n);
  // Appends one constraint row.
  void AddEquality(const Eigen::VectorXd& a, double b);
  void AddInequality(const Eigen::VectorXd& a, double b);  // a'x >= b
  // lo <= x_i <= hi as two inequality rows (either side may be +-inf to skip).
  void AddBounds(int i, double lo, double hi);
};

struct QpOptions {
  // Cap on active-set changes; 0 = 20 * (n + me + mi) + 100.
  int max_iterations = 0;
  // A constraint counts as satisfied when violated by at most
  // tolerance * (1 + |b_i|) after each row is scaled to unit norm.
  double tolerance = 1e-9;
  // Warm start: indices of inequalities expected to be active at the solution
  // (e.g. the previous solve's active set). Violated ones are added first.
  // Only the order of the work changes; the answer is the same without it.
  std::vector<int> warm_start_active;
  // Singular H is handled by proximal-point rounds (docs/qp.md); their cap.
  int max_proximal_rounds = 2000;
};

struct QpSolution {
  Eigen::VectorXd x;
  double objective = 0;                 // 1/2 x'Hx + g'x
  std::vector<int> active_inequalities; // indices into ineq rows, ascending
  // KKT multipliers: H x + g = A_eq' eq_multipliers + A_in' ineq_multipliers,
  // ineq_multipliers >= 0 and zero off the active set.
  Eigen::VectorXd eq_multipliers;
  Eigen::VectorXd ineq_multipliers;
  int iterations = 0;        // active-set changes (summed over proximal rounds)
  int proximal_rounds = 0;   // 0 when H was positive definite
};

// Solves the QP. Thread-safe (no state). Errors:
// - InvalidArgument: mismatched sizes, non-finite entries, H not symmetric
//   or not positive semidefinite (the message says which).
// - FailedPrecondition: the constraints are infeasible (message starts with
//   "QP infeasible" and names the constraint that could not be added), or
//   the objective is unbounded below on the feasible set ("QP unbounded").
// - ResourceExhausted: the iteration cap was hit (should not happen for
//   well-posed problems; the cap guards against cycling).
absl::StatusOr<QpSolution> SolveQp(const QpProblem& problem,
                                   const QpOptions& options = {});

}  // namespace handlift

#endif  // HANDLIFT_CORE_QP_H_
