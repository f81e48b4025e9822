#include "handlift/core/finger_table.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"

namespace handlift {
namespace {

constexpr double kHalfPi = std::numbers::pi / 2;

struct Tip {
  double a, b;
};

Tip Forward(const std::array<double, 3>& bones, const double* th, int n) {
  double phi = 0, a = 0, b = 0;
  for (int k = 0; k < n; ++k) {
    phi += th[k];
    a += bones[k] * std::cos(phi);
    b += bones[k] * std::sin(phi);
  }
  return {a, b};
}

// Brute force over a fine angle grid: the least-l1 pose whose tip lies in
// the same cell as (a, b), or failing any, the distance to the nearest
// compliant tip.
struct Brute {
  double min_l1_in_cell = std::numeric_limits<double>::infinity();
  double min_dist = std::numeric_limits<double>::infinity();
};

Brute BruteForce(const std::array<double, 3>& bones, int n, double a, double b, double cell,
                 double length) {
  Brute out;
  const int s = n == 3 ? 72 : 500;
  const int ca = static_cast<int>(std::floor((a + length) / cell));
  const int cb = static_cast<int>(std::floor((b + length) / cell));
  auto visit = [&](const double* th) {
    const Tip t = Forward(bones, th, n);
    out.min_dist = std::min(out.min_dist, std::hypot(t.a - a, t.b - b));
    if (static_cast<int>(std::floor((t.a + length) / cell)) == ca &&
        static_cast<int>(std::floor((t.b + length) / cell)) == cb) {
      double l1 = 0;
      for (int k = 0; k < n; ++k) l1 += std::abs(th[k]);
      out.min_l1_in_cell = std::min(out.min_l1_in_cell, l1);
    }
  };
  double th[3] = {0, 0, 0};
  for (int i = 0; i < s; ++i) {
    th[0] = kHalfPi * i / (s - 1);
    for (int j = 0; j < s; ++j) {
      th[1] = kHalfPi * j / (s - 1);
      if (n == 2) {
        visit(th);
        continue;
      }
      for (int k = 0; k < s; ++k) {
        th[2] = kHalfPi * k / (s - 1);
        visit(th);
      }
    }
  }
  return out;
}

class FingerTableTest : public ::testing::TestWithParam<int> {};

TEST_P(FingerTableTest, AgreesWithBruteForceOnRandomTips) {
  const int n = GetParam();
  const std::array<double, 3> bones = n == 3 ? std::array<double, 3>{0.5, 0.25, 0.25}
                                             : std::array<double, 3>{0.55, 0.45, 0};
  const std::array<double, 3> lo{0, 0, 0}, hi{kHalfPi, kHalfPi, kHalfPi};
  auto table = FingerTable::Build(n, bones, lo, hi, FingerTableOptions{64, 0});
  ASSERT_TRUE(table.ok()) << table.status();
  const double cell = table->cell_size();
  const double length = table->finger_length();
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-length, length);
  int reachable = 0, unreachable = 0;
  std::uniform_real_distribution<double> angle(0, kHalfPi);
  for (int trial = 0; trial < 40; ++trial) {
    // Half the tips anywhere on the grid, half near a compliant pose's tip
    // (the thumb's reachable region is a thin share of the grid).
    double a = u(rng), b = u(rng);
    if (trial % 2 == 1) {
      const double th0[3] = {angle(rng), angle(rng), angle(rng)};
      const Tip t0 = Forward(bones, th0, n);
      a = t0.a + 0.01 * length * (u(rng) / length);
      b = t0.b + 0.01 * length * (u(rng) / length);
    }
    double th[3];
    bool reached = false;
    table->Lookup(a, b, th, &reached);
    for (int k = 0; k < n; ++k) {
      EXPECT_GE(th[k], lo[k] - 1e-9);
      EXPECT_LE(th[k], hi[k] + 1e-9);
    }
    const Tip t = Forward(bones, th, n);
    const Brute brute = BruteForce(bones, n, a, b, cell, length);
    if (reached) {
      ++reachable;
      // The stored pose's tip is in (or, from quantisation, next to) the
      // cell, and no finer search finds a less bent pose in that cell.
      EXPECT_LT(std::hypot(t.a - a, t.b - b), 1.5 * std::sqrt(2.0) * cell) << a << "," << b;
      double l1 = 0;
      for (int k = 0; k < n; ++k) l1 += th[k];
      EXPECT_LE(l1, brute.min_l1_in_cell + 0.06) << a << "," << b;
    } else {
      ++unreachable;
      // Unreached cells hold the nearest reachable pose.
      EXPECT_LT(std::hypot(t.a - a, t.b - b), brute.min_dist + 2.0 * cell) << a << "," << b;
    }
  }
  EXPECT_GT(reachable, 5);
  EXPECT_GT(unreachable, 5);
}

INSTANTIATE_TEST_SUITE_P(ThreeAndTwoBones, FingerTableTest, ::testing::Values(3, 2));

TEST(FingerTableTest, StraightFingerAtFullReach) {
  const std::array<double, 3> bones{0.5, 0.3, 0.2};
  auto t = FingerTable::Build(3, bones, {0, 0, 0}, {kHalfPi, kHalfPi, kHalfPi}, {});
  ASSERT_TRUE(t.ok());
  double th[3];
  t->Lookup(0.99, 0.001, th);
  EXPECT_LT(th[0] + th[1] + th[2], 0.15);
  double ta, tb;
  t->LookupWithTip(0.99, 0.001, th, &ta, &tb);
  const Tip f = Forward(bones, th, 3);
  EXPECT_NEAR(ta, f.a, 1e-4);
  EXPECT_NEAR(tb, f.b, 1e-4);
}

TEST(FingerTableTest, RejectsBadInput) {
  const std::array<double, 3> lo{0, 0, 0}, hi{1, 1, 1};
  EXPECT_FALSE(FingerTable::Build(4, {1, 1, 1}, lo, hi, {}).ok());
  EXPECT_FALSE(FingerTable::Build(3, {1, -1, 1}, lo, hi, {}).ok());
  EXPECT_FALSE(FingerTable::Build(3, {1, 1, 1}, hi, lo, {}).ok());
  // Non-finite bones and limits, each joint in turn, are refused naming it.
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 3; ++k) {
    for (double bad : {nan, inf, -inf}) {
      SCOPED_TRACE(testing::Message() << "joint " << k << ", " << bad);
      std::array<double, 3> bones{1, 1, 1}, bad_lo = lo, bad_hi = hi;
      bones[k] = bad;
      auto b = FingerTable::Build(3, bones, lo, hi, {});
      EXPECT_EQ(b.status().code(), absl::StatusCode::kInvalidArgument);
      EXPECT_NE(b.status().message().find(absl::StrCat("bone ", k)), std::string::npos)
          << b.status();
      bad_lo[k] = bad;
      bad_hi[k] = bad;
      for (const auto& [l, h] : {std::pair{bad_lo, hi}, std::pair{lo, bad_hi}}) {
        auto t = FingerTable::Build(3, {1, 1, 1}, l, h, {});
        EXPECT_EQ(t.status().code(), absl::StatusCode::kInvalidArgument);
        EXPECT_NE(t.status().message().find(absl::StrCat("joint ", k, " limits")),
                  std::string::npos)
            << t.status();
      }
    }
  }
  EXPECT_FALSE(FingerTable::Build(3, {1, 1, 1}, lo, hi, {4, 0}).ok());
  // 4096 samples per joint passed the range check: 6.9e10 poses, hours of
  // build (the old code would hold this test that long). Refused, naming
  // the option.
  auto huge = FingerTable::Build(3, {1, 1, 1}, lo, hi, {64, 4096});
  EXPECT_EQ(huge.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(huge.status().message().find("samples_per_joint 4096"), std::string::npos)
      << huge.status();
  EXPECT_FALSE(FingerTable::Build(3, {1, 1, 1}, lo, hi, {64, 1025}).ok());
  EXPECT_TRUE(FingerTable::Build(2, {1, 1, 1}, lo, hi, {64, 1025}).ok());  // 1e6 poses
}

TEST(FingerTableTest, CacheSharesTablesAcrossHandSizes) {
  HandProfile a = HandProfile::DefaultAdult();
  HandProfile b = a;
  for (auto& f : b.bone_length)
    for (double& l : f) l *= 1.2;
  auto ta = GetHandTables(a);
  auto tb = GetHandTables(b);
  ASSERT_TRUE(ta.ok() && tb.ok());
  for (int f = 0; f < kNumFingers; ++f) EXPECT_EQ((*ta)->finger[f], (*tb)->finger[f]);
}

}  // namespace
}  // namespace handlift

namespace handlift {
namespace {

// Whatever HandProfile::Validate() accepts gets its tables (so a Lifter can
// be created for it), and what the tables cannot be built for is refused by
// Validate() naming the field: the extremes of the plausible lengths,
// together, and just past them.
TEST(FingerTableTest, EveryValidProfileGetsItsTables) {
  std::vector<HandProfile> extremes;
  for (int f = 0; f < kNumFingers; ++f) {
    // One bone at the lower bound, the others at the upper: the smallest
    // bone ratio a valid profile can have.
    HandProfile p = HandProfile::DefaultAdult();
    for (int k = 0; k < NumBones(f); ++k) p.bone_length[f][k] = kMaxProfileLengthM;
    p.bone_length[f][NumBones(f) - 1] = kMinProfileLengthM;
    extremes.push_back(p);
  }
  HandProfile tiny = HandProfile::DefaultAdult();
  HandProfile huge = HandProfile::DefaultAdult();
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < NumBones(f); ++k) {
      tiny.bone_length[f][k] = kMinProfileLengthM;
      huge.bone_length[f][k] = kMaxProfileLengthM;
    }
  }
  extremes.push_back(tiny);
  extremes.push_back(huge);
  for (size_t i = 0; i < extremes.size(); ++i) {
    ASSERT_TRUE(extremes[i].Validate().ok()) << i << ": " << extremes[i].Validate();
    auto tables = GetHandTables(extremes[i]);
    EXPECT_TRUE(tables.ok()) << i << ": " << tables.status();
  }

  // The profiles the tables were refused for (a ratio quantised to 0, a
  // finger length that overflows) are refused by Validate() first.
  HandProfile speck = HandProfile::DefaultAdult();
  speck.bone_length[kThumb][1] = 1e-8;
  EXPECT_FALSE(GetHandTables(speck).ok());
  EXPECT_NE(speck.Validate().message().find("bone_length[thumb][1]"), std::string::npos);
  HandProfile overflow = HandProfile::DefaultAdult();
  for (int k = 0; k < 3; ++k) overflow.bone_length[kIndex][k] = 1e308;
  EXPECT_FALSE(GetHandTables(overflow).ok());
  EXPECT_NE(overflow.Validate().message().find("bone_length[index][0]"), std::string::npos);
}

}  // namespace
}  // namespace handlift
