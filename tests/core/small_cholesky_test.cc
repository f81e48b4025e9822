// SmallCholesky (core/src/lift_internal.h) against Eigen's LLT.
#include <random>

#include <gtest/gtest.h>
#include <Eigen/Cholesky>

#include "../../core/src/lift_internal.h"

namespace handlift::internal {
namespace {

template <int N>
Eigen::Matrix<double, N, N> RandomSpd(std::mt19937& rng, double conditioning) {
  std::normal_distribution<double> n(0, 1);
  Eigen::Matrix<double, N, N> a;
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j) a(i, j) = n(rng);
  Eigen::Matrix<double, N, N> m = a * a.transpose();
  m.diagonal().array() += conditioning;
  return m;
}

template <int N>
void CheckAgainstEigen() {
  std::mt19937 rng(N);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Matrix<double, N, N> m = RandomSpd<N>(rng, trial % 2 ? 1e-6 : 1.0);
    Eigen::Matrix<double, N, 1> b = Eigen::Matrix<double, N, 1>::Random();
    SmallCholesky<N> chol;
    ASSERT_TRUE(chol.Factor(m));
    const Eigen::Matrix<double, N, 1> x = chol.Solve(b);
    const Eigen::Matrix<double, N, 1> ref = m.llt().solve(b);
    EXPECT_LE((x - ref).norm(), 1e-8 * (1 + ref.norm())) << "N=" << N << " trial " << trial;
    EXPECT_LE((m * x - b).norm(), 1e-9 * (1 + m.norm() * x.norm()));
    // L^-1 on a block of columns, as the Schur complement uses it.
    Eigen::Matrix<double, N, 3> cols = Eigen::Matrix<double, N, 3>::Random();
    Eigen::Matrix<double, N, 3> y = cols;
    chol.template SolveLower<3>(&y);
    const Eigen::Matrix<double, N, N> l = chol.l.template triangularView<Eigen::Lower>();
    EXPECT_LE((l * y - cols).norm(), 1e-9 * (1 + cols.norm()));
  }
}

TEST(SmallCholeskyTest, MatchesEigenLltOn4x4) { CheckAgainstEigen<4>(); }
TEST(SmallCholeskyTest, MatchesEigenLltOn6x6) { CheckAgainstEigen<6>(); }
TEST(SmallCholeskyTest, MatchesEigenLltOn8x8) { CheckAgainstEigen<8>(); }

TEST(SmallCholeskyTest, RefusesMatricesThatAreNotPositiveDefinite) {
  SmallCholesky<4> chol;
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m(2, 2) = 0;
  EXPECT_FALSE(chol.Factor(m));
  m(2, 2) = -1;
  EXPECT_FALSE(chol.Factor(m));
  m(2, 2) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(chol.Factor(m));
  Eigen::Matrix4d indefinite = Eigen::Matrix4d::Identity();
  indefinite(0, 1) = indefinite(1, 0) = 2;  // eigenvalues 3 and -1
  EXPECT_FALSE(chol.Factor(indefinite));
}

}  // namespace
}  // namespace handlift::internal
