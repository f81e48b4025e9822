#include "handlift/core/qp.h"

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Dense>

#include "gtest/gtest.h"

namespace handlift {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Brute force: the optimum of a strictly convex QP is the minimiser of the
// equality-constrained problem on its active set, so enumerating every subset
// of inequalities (with the equalities), keeping the feasible candidates and
// taking the least objective gives the answer. Returns false if no subset
// gives a feasible point (the problem is infeasible).
bool BruteForce(const QpProblem& p, Eigen::VectorXd* best_x, double* best_f) {
  const int n = static_cast<int>(p.gradient.size());
  const int me = static_cast<int>(p.eq_rhs.size());
  const int mi = static_cast<int>(p.ineq_rhs.size());
  bool found = false;
  for (int mask = 0; mask < (1 << mi); ++mask) {
    std::vector<int> rows;
    for (int i = 0; i < mi; ++i) {
      if (mask >> i & 1) rows.push_back(i);
    }
    const int m = me + static_cast<int>(rows.size());
    if (m > n) continue;
    Eigen::MatrixXd a(m, n);
    Eigen::VectorXd b(m);
    for (int i = 0; i < me; ++i) {
      a.row(i) = p.eq_matrix.row(i);
      b(i) = p.eq_rhs(i);
    }
    for (size_t k = 0; k < rows.size(); ++k) {
      a.row(me + k) = p.ineq_matrix.row(rows[k]);
      b(me + k) = p.ineq_rhs(rows[k]);
    }
    Eigen::MatrixXd kkt = Eigen::MatrixXd::Zero(n + m, n + m);
    kkt.topLeftCorner(n, n) = p.hessian;
    kkt.topRightCorner(n, m) = -a.transpose();
    kkt.bottomLeftCorner(m, n) = a;
    Eigen::VectorXd rhs(n + m);
    rhs << -p.gradient, b;
    Eigen::FullPivLU<Eigen::MatrixXd> lu(kkt);
    if (!lu.isInvertible()) continue;
    const Eigen::VectorXd sol = lu.solve(rhs);
    const Eigen::VectorXd x = sol.head(n);
    bool feasible = true;
    for (int i = 0; i < me && feasible; ++i) {
      feasible = std::abs(p.eq_matrix.row(i).dot(x) - p.eq_rhs(i)) < 1e-8;
    }
    for (int i = 0; i < mi && feasible; ++i) {
      feasible = p.ineq_matrix.row(i).dot(x) >= p.ineq_rhs(i) - 1e-8;
    }
    if (!feasible) continue;
    const double f = 0.5 * x.dot(p.hessian * x) + p.gradient.dot(x);
    if (!found || f < *best_f) {
      found = true;
      *best_f = f;
      *best_x = x;
    }
  }
  return found;
}

QpProblem RandomProblem(std::mt19937* rng, int n, int me, int mi, bool feasible) {
  std::normal_distribution<double> N(0, 1);
  std::uniform_real_distribution<double> U(0, 1);
  QpProblem p = QpProblem::Zero(n);
  Eigen::MatrixXd m(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) m(i, j) = N(*rng);
  p.hessian = m.transpose() * m + 0.05 * Eigen::MatrixXd::Identity(n, n);
  for (int i = 0; i < n; ++i) p.gradient(i) = 3 * N(*rng);
  Eigen::VectorXd x0(n);
  for (int i = 0; i < n; ++i) x0(i) = N(*rng);
  for (int k = 0; k < me; ++k) {
    Eigen::VectorXd a(n);
    for (int i = 0; i < n; ++i) a(i) = N(*rng);
    p.AddEquality(a, a.dot(x0));
  }
  for (int k = 0; k < mi; ++k) {
    Eigen::VectorXd a(n);
    for (int i = 0; i < n; ++i) a(i) = N(*rng);
    // Feasible: x0 satisfies every row. Otherwise random right-hand sides,
    // some of which make the set empty.
    const double b = feasible ? a.dot(x0) - U(*rng) : 2 * N(*rng) + 1.5;
    p.AddInequality(a, b);
  }
  return p;
}

void ExpectKkt(const QpProblem& p, const QpSolution& s, double tol) {
  const Eigen::VectorXd stat = p.hessian * s.x + p.gradient -
                               p.eq_matrix.transpose() * s.eq_multipliers -
                               p.ineq_matrix.transpose() * s.ineq_multipliers;
  EXPECT_LT(stat.lpNorm<Eigen::Infinity>(), tol);
  for (int i = 0; i < p.ineq_rhs.size(); ++i) {
    const double slack = p.ineq_matrix.row(i).dot(s.x) - p.ineq_rhs(i);
    EXPECT_GE(slack, -tol) << "row " << i;
    EXPECT_GE(s.ineq_multipliers(i), 0) << "row " << i;
    EXPECT_LT(std::abs(slack * s.ineq_multipliers(i)), tol) << "row " << i;
  }
  for (int i = 0; i < p.eq_rhs.size(); ++i) {
    EXPECT_NEAR(p.eq_matrix.row(i).dot(s.x), p.eq_rhs(i), tol);
  }
}

TEST(QpTest, UnconstrainedIsNewtonStep) {
  QpProblem p = QpProblem::Zero(2);
  p.hessian << 2, 1, 1, 3;
  p.gradient << -1, 2;
  auto s = SolveQp(p);
  ASSERT_TRUE(s.ok()) << s.status();
  const Eigen::VectorXd want = p.hessian.ldlt().solve(-p.gradient);
  EXPECT_LT((s->x - want).norm(), 1e-12);
  EXPECT_TRUE(s->active_inequalities.empty());
}

TEST(QpTest, MatchesBruteForceOnRandomFeasibleProblems) {
  std::mt19937 rng(7);
  int constrained = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const int n = 2 + trial % 5;
    const int me = trial % 3 == 0 ? 1 : 0;
    const int mi = 1 + trial % 8;
    QpProblem p = RandomProblem(&rng, n, me, mi, /*feasible=*/true);
    Eigen::VectorXd xb;
    double fb = 0;
    ASSERT_TRUE(BruteForce(p, &xb, &fb)) << "trial " << trial;
    auto s = SolveQp(p);
    ASSERT_TRUE(s.ok()) << "trial " << trial << ": " << s.status();
    EXPECT_NEAR(s->objective, fb, 1e-7 * (1 + std::abs(fb))) << "trial " << trial;
    EXPECT_LT((s->x - xb).norm(), 1e-6 * (1 + xb.norm())) << "trial " << trial;
    ExpectKkt(p, *s, 1e-7);
    if (!s->active_inequalities.empty()) ++constrained;
  }
  // The test means something only if constraints bind in many trials.
  EXPECT_GT(constrained, 200);
}

TEST(QpTest, DetectsInfeasibilityExactlyWhenBruteForceDoes) {
  std::mt19937 rng(11);
  int infeasible = 0, feasible = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const int n = 1 + trial % 3;
    const int mi = 2 + trial % 6;
    QpProblem p = RandomProblem(&rng, n, trial % 4 == 0 ? 1 : 0, mi, /*feasible=*/false);
    Eigen::VectorXd xb;
    double fb = 0;
    const bool bf = BruteForce(p, &xb, &fb);
    auto s = SolveQp(p);
    if (bf) {
      ++feasible;
      ASSERT_TRUE(s.ok()) << "trial " << trial << ": " << s.status();
      EXPECT_NEAR(s->objective, fb, 1e-7 * (1 + std::abs(fb))) << "trial " << trial;
    } else {
      ++infeasible;
      ASSERT_FALSE(s.ok()) << "trial " << trial << " should be infeasible";
      EXPECT_EQ(s.status().code(), absl::StatusCode::kFailedPrecondition);
      EXPECT_NE(s.status().message().find("QP infeasible"), absl::string_view::npos)
          << s.status();
    }
  }
  EXPECT_GT(infeasible, 40);
  EXPECT_GT(feasible, 40);
}

TEST(QpTest, ObviousInfeasibilityNamesTheConstraint) {
  QpProblem p = QpProblem::Zero(1);
  p.hessian(0, 0) = 1;
  p.AddBounds(0, 1.0, kInf);    // row 0: x >= 1
  p.AddBounds(0, -kInf, 0.0);   // row 1: -x >= 0
  auto s = SolveQp(p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(s.status().message().find("inequality"), absl::string_view::npos) << s.status();
}

TEST(QpTest, InconsistentEqualities) {
  QpProblem p = QpProblem::Zero(2);
  p.hessian.setIdentity();
  p.AddEquality(Eigen::Vector2d(1, 1), 1);
  p.AddEquality(Eigen::Vector2d(2, 2), 3);
  auto s = SolveQp(p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(s.status().message().find("equality 1"), absl::string_view::npos) << s.status();
}

TEST(QpTest, RedundantAndDegenerateConstraints) {
  // min |x - (2, 2)|^2 with x1 + x2 <= 2 written three times, x1 <= 1 and
  // x2 <= 1 (all active at (1, 1): more active constraints than variables),
  // and a consistent duplicate equality x1 = x2.
  QpProblem p = QpProblem::Zero(2);
  p.hessian.setIdentity();
  p.gradient << -2, -2;
  for (int k = 0; k < 3; ++k) p.AddInequality(Eigen::Vector2d(-1, -1), -2);
  p.AddBounds(0, -kInf, 1);
  p.AddBounds(1, -kInf, 1);
  p.AddEquality(Eigen::Vector2d(1, -1), 0);
  p.AddEquality(Eigen::Vector2d(-3, 3), 0);
  auto s = SolveQp(p);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_NEAR(s->x(0), 1, 1e-12);
  EXPECT_NEAR(s->x(1), 1, 1e-12);
  ExpectKkt(p, *s, 1e-9);
}

TEST(QpTest, ZeroRowsAreCheckedNotDivided) {
  QpProblem p = QpProblem::Zero(1);
  p.hessian(0, 0) = 1;
  p.gradient(0) = -1;
  p.AddInequality(Eigen::VectorXd::Zero(1), -1);  // 0 >= -1: always true
  auto s = SolveQp(p);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_NEAR(s->x(0), 1, 1e-12);
  p.AddInequality(Eigen::VectorXd::Zero(1), 1);  // 0 >= 1: never
  EXPECT_EQ(SolveQp(p).status().code(), absl::StatusCode::kFailedPrecondition);
}

TEST(QpTest, RowsBeyondTheSquaresRangeAreScaledNotDropped) {
  // The squares of 1e200 overflow and those of 1e-200 underflow: a plain
  // norm would read the first row as inf (and divide it to 0 >= 0) and the
  // second as a zero row.
  for (const double scale : {1e200, 1e-200}) {
    QpProblem p = QpProblem::Zero(1);
    p.hessian(0, 0) = 1;
    p.AddInequality(Eigen::VectorXd::Constant(1, scale), scale);  // x >= 1
    auto s = SolveQp(p);
    ASSERT_TRUE(s.ok()) << s.status();
    EXPECT_NEAR(s->x(0), 1, 1e-12) << "scale " << scale;
  }
  QpProblem p = QpProblem::Zero(2);
  p.hessian.setIdentity();
  p.AddInequality(Eigen::Vector2d(1.5e308, 1.5e308), 0);  // its norm is beyond double range
  auto s = SolveQp(p);
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.status().message().find("inequality 0"), absl::string_view::npos) << s.status();
}

TEST(QpTest, SemidefiniteHessian) {
  // H = diag(1, 0): x2 only bounded by x2 <= 2, pushed up by g2 = -1.
  QpProblem p = QpProblem::Zero(2);
  p.hessian(0, 0) = 1;
  p.gradient << -0.5, -1;
  p.AddBounds(1, -kInf, 2);
  auto s = SolveQp(p);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_NEAR(s->x(0), 0.5, 1e-8);
  EXPECT_NEAR(s->x(1), 2, 1e-8);
  EXPECT_GT(s->proximal_rounds, 0);
  ExpectKkt(p, *s, 1e-7);
}

TEST(QpTest, LinearProgram) {
  // max x + 2y s.t. x + y <= 4, x <= 3, x, y >= 0, y <= 3 -> (1, 3), value 7.
  QpProblem p = QpProblem::Zero(2);
  p.gradient << -1, -2;
  p.AddInequality(Eigen::Vector2d(-1, -1), -4);
  p.AddBounds(0, 0, 3);
  p.AddBounds(1, 0, 3);
  auto s = SolveQp(p);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_NEAR(s->objective, -7, 1e-7);
  EXPECT_NEAR(s->x(0), 1, 1e-7);
  EXPECT_NEAR(s->x(1), 3, 1e-7);
}

TEST(QpTest, SemidefiniteMatchesProjectedGradientReference) {
  // Random rank-deficient H with box constraints; reference: projected
  // gradient descent run to convergence (exact for boxes).
  std::mt19937 rng(3);
  std::normal_distribution<double> N(0, 1);
  for (int trial = 0; trial < 30; ++trial) {
    const int n = 4;
    Eigen::MatrixXd m(2, n);
    for (int i = 0; i < 2; ++i)
      for (int j = 0; j < n; ++j) m(i, j) = N(rng);
    QpProblem p = QpProblem::Zero(n);
    p.hessian = m.transpose() * m;  // rank 2
    for (int i = 0; i < n; ++i) {
      p.gradient(i) = N(rng);
      p.AddBounds(i, -1, 1);
    }
    auto s = SolveQp(p);
    ASSERT_TRUE(s.ok()) << s.status();
    Eigen::VectorXd x = Eigen::VectorXd::Zero(n);
    const double step = 1.0 / (p.hessian.norm() + 1e-9);
    for (int it = 0; it < 200000; ++it) {
      x = (x - step * (p.hessian * x + p.gradient)).cwiseMax(-1).cwiseMin(1);
    }
    const double fref = 0.5 * x.dot(p.hessian * x) + p.gradient.dot(x);
    EXPECT_NEAR(s->objective, fref, 1e-7) << "trial " << trial;
    EXPECT_LE(s->x.lpNorm<Eigen::Infinity>(), 1 + 1e-9);
  }
}

TEST(QpTest, UnboundedIsReported) {
  QpProblem p = QpProblem::Zero(2);
  p.hessian(0, 0) = 1;
  p.gradient << 0, -1;
  p.AddBounds(1, 0, kInf);
  auto s = SolveQp(p);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(s.status().message().find("unbounded"), absl::string_view::npos) << s.status();
}

TEST(QpTest, WarmStartGivesSameAnswerWithFewerChanges) {
  std::mt19937 rng(5);
  int fewer = 0;
  for (int trial = 0; trial < 100; ++trial) {
    QpProblem p = RandomProblem(&rng, 6, 0, 12, true);
    auto cold = SolveQp(p);
    ASSERT_TRUE(cold.ok());
    QpOptions o;
    o.warm_start_active = cold->active_inequalities;
    auto warm = SolveQp(p, o);
    ASSERT_TRUE(warm.ok());
    EXPECT_LT((warm->x - cold->x).norm(), 1e-9);
    EXPECT_LE(warm->iterations, cold->iterations);
    if (warm->iterations < cold->iterations) ++fewer;
  }
  EXPECT_GT(fewer, 0);
}

TEST(QpTest, BadInputIsRejectedWithAReason) {
  QpProblem p = QpProblem::Zero(2);
  p.hessian.setIdentity();
  {
    QpProblem q = p;
    q.gradient.resize(3);
    q.gradient.setZero();
    EXPECT_EQ(SolveQp(q).status().code(), absl::StatusCode::kInvalidArgument);
  }
  {
    QpProblem q = p;
    q.hessian(0, 1) = 1;  // not symmetric
    auto s = SolveQp(q);
    EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(s.status().message().find("symmetric"), absl::string_view::npos);
  }
  {
    QpProblem q = p;
    q.hessian(1, 1) = -1;  // indefinite
    auto s = SolveQp(q);
    EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(s.status().message().find("semidefinite"), absl::string_view::npos);
  }
  {
    QpProblem q = p;
    q.gradient(0) = std::nan("");
    EXPECT_EQ(SolveQp(q).status().code(), absl::StatusCode::kInvalidArgument);
  }
  {
    QpProblem q = p;
    q.AddInequality(Eigen::Vector2d(1, 0), 0);
    q.ineq_rhs.resize(2);  // rows and rhs disagree
    q.ineq_rhs.setZero();
    EXPECT_EQ(SolveQp(q).status().code(), absl::StatusCode::kInvalidArgument);
  }
  for (const double tolerance :
       {0.0, -1.0, std::numeric_limits<double>::infinity(), std::nan("")}) {
    QpOptions o;
    o.tolerance = tolerance;
    auto s = SolveQp(p, o);
    EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument) << tolerance;
    EXPECT_NE(s.status().message().find("tolerance"), absl::string_view::npos);
  }
  EXPECT_EQ(SolveQp(QpProblem::Zero(0)).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(QpTest, ThirtyVariablesManyConstraints) {
  std::mt19937 rng(19);
  for (int trial = 0; trial < 20; ++trial) {
    QpProblem p = RandomProblem(&rng, 30, 3, 60, true);
    auto s = SolveQp(p);
    ASSERT_TRUE(s.ok()) << s.status();
    ExpectKkt(p, *s, 1e-6);
  }
}

}  // namespace
}  // namespace handlift
