// Sine and cosine together, for the lift's hot loops. Private to core/.
//
// A lift evaluates some 600 sines and cosines of small angles (chain
// kinematics, plane directions, rotation updates); libm's sincos spends
// about 100 instructions on each, a fifth of the lift. The angles here are
// joint and plane angles, a few radians at most, so a short argument
// reduction and a polynomial serve: within 1.5 ulp of the exact value for
// |x| <= 4 and 2.5 ulp for |x| < 1e5 (tests/core/fast_math_test.cc), libm
// beyond that and for non-finite input.
#ifndef HANDLIFT_CORE_SRC_FAST_MATH_H_
#define HANDLIFT_CORE_SRC_FAST_MATH_H_

#include <cmath>

namespace handlift::internal {

struct SinCos {
  double sin, cos;
};

inline SinCos FastSinCos(double x) {
  if (!(std::abs(x) < 1e5)) return {std::sin(x), std::cos(x)};  // also NaN, inf
  // x = k pi/2 + r, |r| <= pi/4 (plus rounding). pi/2 is split into three
  // parts (Cody-Waite); the first two have 33 significant bits, so k times
  // them is exact for |k| < 2^20.
  constexpr double kTwoOverPi = 0.6366197723675814;
  constexpr double kPiOver2A = 1.5707963267341256;
  constexpr double kPiOver2B = 6.077100506303966e-11;
  constexpr double kPiOver2C = 2.0222662487959506e-21;
  const double t = x * kTwoOverPi;
  const long k = static_cast<long>(t + (t >= 0 ? 0.5 : -0.5));
  const double kd = static_cast<double>(k);
  const double r = ((x - kd * kPiOver2A) - kd * kPiOver2B) - kd * kPiOver2C;
  const double r2 = r * r;
  // Taylor series to r^15 and r^16: on |r| <= pi/4 the next terms are below
  // 5e-17 and 2e-18.
  const double s =
      r + r * r2 *
              (-1.0 / 6 +
               r2 * (1.0 / 120 +
                     r2 * (-1.0 / 5040 +
                           r2 * (1.0 / 362880 +
                                 r2 * (-1.0 / 39916800 +
                                       r2 * (1.0 / 6227020800 + r2 * (-1.0 / 1307674368000)))))));
  const double c =
      1.0 +
      r2 * (-0.5 +
            r2 * (1.0 / 24 +
                  r2 * (-1.0 / 720 +
                        r2 * (1.0 / 40320 +
                              r2 * (-1.0 / 3628800 + r2 * (1.0 / 479001600 +
                                                           r2 * (-1.0 / 87178291200 +
                                                                 r2 * (1.0 / 20922789888000))))))));
  switch (k & 3) {
    case 0:
      return {s, c};
    case 1:
      return {c, -s};
    case 2:
      return {-s, -c};
    default:
      return {-c, s};
  }
}

}  // namespace handlift::internal

#endif  // HANDLIFT_CORE_SRC_FAST_MATH_H_
