// SmallCholesky (core/src/lift_internal.h): solutions against the matrices
// they solve, and refusal of matrices that are not positive definite. Plain
// loops for the reference, so the test stays cheap to compile.
#include <cmath>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "../../core/src/lift_internal.h"

namespace handlift::internal {
namespace {

template <int N>
void CheckSolves() {
  std::mt19937 rng(N);
  std::normal_distribution<double> normal(0, 1);
  for (int trial = 0; trial < 200; ++trial) {
    // A A^T + c I: positive definite, condition up to ~1e7 for c = 1e-6.
    double a[N][N], m[N][N];
    for (auto& row : a)
      for (double& v : row) v = normal(rng);
    const double c = trial % 2 ? 1e-6 : 1.0;
    for (int i = 0; i < N; ++i)
      for (int j = 0; j < N; ++j) {
        double s = i == j ? c : 0.0;
        for (int k = 0; k < N; ++k) s += a[i][k] * a[j][k];
        m[i][j] = s;
      }
    Eigen::Matrix<double, N, N> mat;
    Eigen::Matrix<double, N, 1> b;
    for (int i = 0; i < N; ++i) {
      b(i) = normal(rng);
      for (int j = 0; j < N; ++j) mat(i, j) = m[i][j];
    }
    SmallCholesky<N> chol;
    ASSERT_TRUE(chol.Factor(mat)) << "N=" << N << " trial " << trial;
    const Eigen::Matrix<double, N, 1> x = chol.Solve(b);
    double residual = 0, scale = 1;
    for (int i = 0; i < N; ++i) {
      double r = -b(i);
      for (int j = 0; j < N; ++j) {
        r += m[i][j] * x(j);
        scale += std::abs(m[i][j] * x(j));
      }
      residual = std::max(residual, std::abs(r));
    }
    EXPECT_LE(residual, 1e-12 * scale) << "N=" << N << " trial " << trial;
    // L L^T reproduces the matrix (lower triangle of l only).
    for (int i = 0; i < N; ++i)
      for (int j = 0; j <= i; ++j) {
        double s = 0;
        for (int k = 0; k <= j; ++k) s += chol.l(i, k) * chol.l(j, k);
        EXPECT_NEAR(s, m[i][j], 1e-12 * (1 + std::abs(m[i][j])));
      }
    // L^-1 on a block of columns (the block-arrow solve eliminates its
    // coupling block along rows instead, in lifter.cc, where it is faster).
    Eigen::Matrix<double, N, 2> cols, y;
    for (int i = 0; i < N; ++i) cols(i, 0) = normal(rng), cols(i, 1) = normal(rng);
    y = cols;
    chol.template SolveLower<2>(&y);
    for (int col = 0; col < 2; ++col)
      for (int i = 0; i < N; ++i) {
        double s = 0;
        for (int k = 0; k <= i; ++k) s += chol.l(i, k) * y(k, col);
        EXPECT_NEAR(s, cols(i, col), 1e-9 * (1 + std::abs(cols(i, col))));
      }
  }
}

TEST(SmallCholeskyTest, Solves4x4) { CheckSolves<4>(); }
TEST(SmallCholeskyTest, Solves6x6) { CheckSolves<6>(); }
TEST(SmallCholeskyTest, Solves8x8) { CheckSolves<8>(); }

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
