#include "loadgen/turn_bootstrap.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "absl/strings/str_cat.h"

namespace handlift::loadgen {
namespace {

// One server's turns as dense counts over the buckets any of them uses, so
// that a resample's merge touches a few hundred buckets, not every one.
class DenseTurns {
 public:
  explicit DenseTurns(const std::vector<const Histogram*>& turns) {
    first_ = Histogram::kSize;
    int last = -1;
    std::vector<std::vector<Histogram::Bucket>> buckets;
    for (const Histogram* h : turns) {
      buckets.push_back(h->NonEmptyBuckets());
      first_ = std::min(first_, Histogram::Index(buckets.back().front().lower_ns));
      last = std::max(last, Histogram::Index(buckets.back().back().lower_ns));
      min_.push_back(h->min_ns());
      max_.push_back(h->max_ns());
    }
    width_ = last - first_ + 1;
    counts_.assign(turns.size() * static_cast<size_t>(width_), 0);
    for (size_t t = 0; t < turns.size(); ++t) {
      for (const Histogram::Bucket& b : buckets[t]) {
        counts_[t * static_cast<size_t>(width_) +
                static_cast<size_t>(Histogram::Index(b.lower_ns) - first_)] += b.count;
      }
    }
    merged_.resize(static_cast<size_t>(width_));
  }

  // The quantile of the turns taken `times[t]` times each, as
  // Histogram::Quantile gives it for their merge.
  double Quantile(const std::vector<int>& times, double q) {
    std::fill(merged_.begin(), merged_.end(), 0);
    int64_t total = 0, lo = 0, hi = 0;
    bool any = false;
    for (size_t t = 0; t < times.size(); ++t) {
      if (times[t] == 0) continue;
      const int64_t* c = &counts_[t * static_cast<size_t>(width_)];
      for (int k = 0; k < width_; ++k) merged_[static_cast<size_t>(k)] += times[t] * c[k];
      lo = any ? std::min(lo, min_[t]) : min_[t];
      hi = any ? std::max(hi, max_[t]) : max_[t];
      any = true;
    }
    for (int64_t c : merged_) total += c;
    const int64_t rank = std::max<int64_t>(1, static_cast<int64_t>(std::ceil(q * total)));
    int64_t seen = 0;
    for (int k = 0; k < width_; ++k) {
      seen += merged_[static_cast<size_t>(k)];
      if (seen >= rank) {
        return static_cast<double>(std::clamp(Histogram::UpperBound(first_ + k) - 1, lo, hi));
      }
    }
    return static_cast<double>(hi);
  }

 private:
  int first_ = 0, width_ = 0;
  std::vector<int64_t> counts_;  // turn-major
  std::vector<int64_t> min_, max_;
  std::vector<int64_t> merged_;
};

}  // namespace

absl::StatusOr<QuantileRatioInterval> PairedTurnBootstrap(const std::vector<TurnPair>& pairs,
                                                          double quantile, double level,
                                                          int resamples, uint64_t seed) {
  auto bad = [](const std::string& why) { return absl::InvalidArgumentError(why); };
  if (pairs.size() < 2) {
    return bad(
        absl::StrCat("turn bootstrap: pairs: need at least 2 pairs of turns, got ", pairs.size()));
  }
  if (!(quantile > 0 && quantile < 1)) return bad("turn bootstrap: quantile: must be in (0, 1)");
  if (!(level > 0 && level < 1)) return bad("turn bootstrap: level: must be in (0, 1)");
  if (resamples < 100 || resamples > 100000) {
    return bad("turn bootstrap: resamples: must be in [100, 100000]");
  }
  std::vector<const Histogram*> first, second;
  for (size_t i = 0; i < pairs.size(); ++i) {
    for (const Histogram* h : {pairs[i].first, pairs[i].second}) {
      if (h == nullptr || h->count() == 0) {
        return bad(absl::StrCat("turn bootstrap: pairs[", i, "]: ",
                                h == pairs[i].first ? "first" : "second", " turn has no frames"));
      }
    }
    first.push_back(pairs[i].first);
    second.push_back(pairs[i].second);
  }
  DenseTurns a(first), b(second);
  const size_t n = pairs.size();
  QuantileRatioInterval out;
  out.quantile = quantile;
  out.level = level;
  out.turn_pairs = static_cast<int>(n);
  out.resamples = resamples;
  std::vector<int> times(n, 1);
  out.ratio = a.Quantile(times, quantile) / b.Quantile(times, quantile);

  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<size_t> pick(0, n - 1);
  std::vector<double> ratios;
  ratios.reserve(static_cast<size_t>(resamples));
  for (int r = 0; r < resamples; ++r) {
    std::fill(times.begin(), times.end(), 0);
    for (size_t k = 0; k < n; ++k) ++times[pick(rng)];
    ratios.push_back(a.Quantile(times, quantile) / b.Quantile(times, quantile));
  }
  std::sort(ratios.begin(), ratios.end());
  auto at = [&](double p) {
    const double i = p * static_cast<double>(ratios.size() - 1);
    const size_t lo = static_cast<size_t>(std::floor(i));
    const size_t hi = std::min(ratios.size() - 1, lo + 1);
    return ratios[lo] + (i - static_cast<double>(lo)) * (ratios[hi] - ratios[lo]);
  };
  out.low = at((1 - level) / 2);
  out.high = at((1 + level) / 2);
  return out;
}

}  // namespace handlift::loadgen
