// FastSinCos against long-double sin/cos, in ulp of the double result.
#include "../../core/src/fast_math.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include <gtest/gtest.h>

namespace handlift::internal {
namespace {

// Error of `got` in units in the last place of the exact value.
double UlpError(double got, long double exact) {
  const double e = static_cast<double>(exact);
  const double ulp =
      std::nextafter(std::abs(e), std::numeric_limits<double>::infinity()) - std::abs(e);
  return static_cast<double>(std::abs(static_cast<long double>(got) - exact) / ulp);
}

void ExpectWithinUlp(double range, double max_ulp, int samples) {
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(-range, range);
  double worst_sin = 0, worst_cos = 0;
  for (int i = 0; i < samples; ++i) {
    const double x = u(rng);
    const SinCos sc = FastSinCos(x);
    worst_sin = std::max(worst_sin, UlpError(sc.sin, std::sin(static_cast<long double>(x))));
    worst_cos = std::max(worst_cos, UlpError(sc.cos, std::cos(static_cast<long double>(x))));
  }
  EXPECT_LE(worst_sin, max_ulp) << "range " << range;
  EXPECT_LE(worst_cos, max_ulp) << "range " << range;
}

TEST(FastSinCosTest, WithinOneAndAHalfUlpOnJointAngles) { ExpectWithinUlp(4.0, 1.5, 1000000); }

TEST(FastSinCosTest, WithinTwoAndAHalfUlpUpTo1e5) { ExpectWithinUlp(1e5, 2.5, 1000000); }

TEST(FastSinCosTest, QuadrantBoundariesAndSigns) {
  constexpr double kPi = std::numbers::pi;
  for (int k = -8; k <= 8; ++k) {
    for (double d : {-1e-9, 0.0, 1e-9}) {
      const double x = k * kPi / 2 + d;
      const SinCos sc = FastSinCos(x);
      EXPECT_NEAR(sc.sin, std::sin(x), 1e-15) << x;
      EXPECT_NEAR(sc.cos, std::cos(x), 1e-15) << x;
    }
  }
  EXPECT_EQ(FastSinCos(0.0).sin, 0.0);
  EXPECT_EQ(FastSinCos(0.0).cos, 1.0);
}

TEST(FastSinCosTest, LargeAndNonFiniteFallBackToLibm) {
  for (double x : {1e5, -3e7, 1e300}) {
    EXPECT_EQ(FastSinCos(x).sin, std::sin(x));
    EXPECT_EQ(FastSinCos(x).cos, std::cos(x));
  }
  EXPECT_TRUE(std::isnan(FastSinCos(std::numeric_limits<double>::quiet_NaN()).sin));
  EXPECT_TRUE(std::isnan(FastSinCos(std::numeric_limits<double>::infinity()).cos));
}

}  // namespace
}  // namespace handlift::internal
