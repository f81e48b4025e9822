#include "loadgen/turn_bootstrap.h"

#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "gtest/gtest.h"

namespace handlift::loadgen {
namespace {

// A turn of `frames` round trips: log-normal around `median_ns` (a long
// right tail, as round trips have), every value times `scale`.
Histogram Turn(std::mt19937_64& rng, int frames, double median_ns, double scale) {
  std::lognormal_distribution<double> d(std::log(median_ns), 0.6);
  Histogram h;
  for (int i = 0; i < frames; ++i) h.Record(static_cast<int64_t>(scale * d(rng)));
  return h;
}

// `turns` pairs of turns on a steady host, the first server `slower` times
// the second.
struct TwoServers {
  std::vector<Histogram> a, b;
};
TwoServers SteadyTurns(uint64_t seed, int turns, int frames, double median_ns, double slower) {
  std::mt19937_64 rng(seed);
  TwoServers s;
  for (int t = 0; t < turns; ++t) {
    s.a.push_back(Turn(rng, frames, median_ns, slower));
    s.b.push_back(Turn(rng, frames, median_ns, 1.0));
  }
  return s;
}

std::vector<TurnPair> Pairs(const std::vector<Histogram>& a, const std::vector<Histogram>& b) {
  std::vector<TurnPair> pairs;
  for (size_t i = 0; i < a.size(); ++i) pairs.push_back({&a[i], &b[i]});
  return pairs;
}

TEST(PairedTurnBootstrapTest, TheRatioIsThatOfAllTheTurnsMerged) {
  const auto [a, b] = SteadyTurns(7, 12, 5000, 150e3, 1.3);
  Histogram all_a, all_b;
  for (int t = 0; t < 12; ++t) {
    all_a.Merge(a[t]);
    all_b.Merge(b[t]);
  }
  auto r = PairedTurnBootstrap(Pairs(a, b), 0.99, 0.9, 500);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_DOUBLE_EQ(r->ratio, static_cast<double>(all_a.Quantile(0.99)) /
                                 static_cast<double>(all_b.Quantile(0.99)));
  EXPECT_EQ(r->turn_pairs, 12);
  EXPECT_EQ(r->resamples, 500);
  EXPECT_DOUBLE_EQ(r->quantile, 0.99);
  EXPECT_DOUBLE_EQ(r->level, 0.9);
  EXPECT_LT(r->low, r->ratio);
  EXPECT_GT(r->high, r->ratio);
}

// Two servers alike: the interval holds 1. One 1.5 times slower: it holds
// 1.5 and not 1, even when the host's speed changes from turn to turn by
// more than that (shared by the two turns of a pair, as interleaving makes
// it). Because the pairs are resampled whole, the drift stays out of the
// interval: resampling each server's turns on their own gave 0.86-1.17 and
// 1.30-1.75 here, against 0.99-1.01 and 1.49-1.52.
TEST(PairedTurnBootstrapTest, TheIntervalHoldsTheTrueRatioThroughTheHostsDrift) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> host(1.0, 3.0);
  std::vector<Histogram> same_a, same_b, slow_a, slow_b;
  for (int t = 0; t < 24; ++t) {
    const double h = host(rng);
    same_a.push_back(Turn(rng, 20000, 150e3, h));
    same_b.push_back(Turn(rng, 20000, 150e3, h));
    slow_a.push_back(Turn(rng, 20000, 150e3, 1.5 * h));
    slow_b.push_back(Turn(rng, 20000, 150e3, h));
  }
  auto same = PairedTurnBootstrap(Pairs(same_a, same_b), 0.99, 0.9, 2000);
  auto slow = PairedTurnBootstrap(Pairs(slow_a, slow_b), 0.99, 0.9, 2000);
  ASSERT_TRUE(same.ok()) << same.status();
  ASSERT_TRUE(slow.ok()) << slow.status();
  EXPECT_LE(same->low, 1.0);
  EXPECT_GE(same->high, 1.0);
  EXPECT_LE(slow->low, 1.5);
  EXPECT_GE(slow->high, 1.5);
  EXPECT_GT(slow->low, 1.0);
  EXPECT_LT(same->high - same->low, 0.1);
  EXPECT_LT(slow->high - slow->low, 0.1);
}

TEST(PairedTurnBootstrapTest, TheSameSeedGivesTheSameInterval) {
  const auto [a, b] = SteadyTurns(3, 6, 2000, 100e3, 1.2);
  auto x = PairedTurnBootstrap(Pairs(a, b), 0.99, 0.9, 300, 5);
  auto y = PairedTurnBootstrap(Pairs(a, b), 0.99, 0.9, 300, 5);
  ASSERT_TRUE(x.ok() && y.ok());
  EXPECT_DOUBLE_EQ(x->low, y->low);
  EXPECT_DOUBLE_EQ(x->high, y->high);
}

TEST(PairedTurnBootstrapTest, BadArgumentsAreNamed) {
  std::mt19937_64 rng(1);
  std::vector<Histogram> a{Turn(rng, 100, 1e5, 1), Turn(rng, 100, 1e5, 1)};
  std::vector<Histogram> b{Turn(rng, 100, 1e5, 1), Histogram()};
  const std::vector<TurnPair> ok_pairs = Pairs(a, a);
  auto message = [](const absl::StatusOr<QuantileRatioInterval>& r) {
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
    return std::string(r.status().message());
  };
  EXPECT_EQ(message(PairedTurnBootstrap({ok_pairs[0]}, 0.99, 0.9, 500)),
            "turn bootstrap: pairs: need at least 2 pairs of turns, got 1");
  EXPECT_EQ(message(PairedTurnBootstrap(Pairs(a, b), 0.99, 0.9, 500)),
            "turn bootstrap: pairs[1]: second turn has no frames");
  EXPECT_EQ(message(PairedTurnBootstrap({ok_pairs[0], {nullptr, &a[1]}}, 0.99, 0.9, 500)),
            "turn bootstrap: pairs[1]: first turn has no frames");
  EXPECT_EQ(message(PairedTurnBootstrap(ok_pairs, 1.0, 0.9, 500)),
            "turn bootstrap: quantile: must be in (0, 1)");
  EXPECT_EQ(message(PairedTurnBootstrap(ok_pairs, 0.99, 0, 500)),
            "turn bootstrap: level: must be in (0, 1)");
  EXPECT_EQ(message(PairedTurnBootstrap(ok_pairs, 0.99, 0.9, 10)),
            "turn bootstrap: resamples: must be in [100, 100000]");
}

}  // namespace
}  // namespace handlift::loadgen
