#include "loadgen/histogram.h"

#include <algorithm>
#include <bit>
#include <cmath>

namespace handlift::loadgen {

Histogram::Histogram() : counts_(kSize, 0) {}

int Histogram::Index(int64_t ns) {
  if (ns < kLinear) return static_cast<int>(std::max<int64_t>(0, ns));
  const int msb = 63 - std::countl_zero(static_cast<uint64_t>(ns));  // >= 7
  const int octave = msb - 7;
  if (octave >= kOctaves) return kSize - 1;
  const int shift = msb - 6;
  const int sub = static_cast<int>((ns >> shift) & (kSubBuckets - 1));
  return kLinear + octave * kSubBuckets + sub;
}

int64_t Histogram::LowerBound(int index) {
  if (index < kLinear) return index;
  const int octave = (index - kLinear) / kSubBuckets;
  const int sub = (index - kLinear) % kSubBuckets;
  return static_cast<int64_t>(kSubBuckets + sub) << (octave + 1);
}

int64_t Histogram::UpperBound(int index) {
  if (index < kLinear) return index + 1;
  const int octave = (index - kLinear) / kSubBuckets;
  const int sub = (index - kLinear) % kSubBuckets;
  return static_cast<int64_t>(kSubBuckets + sub + 1) << (octave + 1);
}

void Histogram::Record(int64_t ns) {
  ns = std::max<int64_t>(0, ns);
  ++counts_[Index(ns)];
  if (count_ == 0 || ns < min_) min_ = ns;
  if (ns > max_) max_ = ns;
  ++count_;
  sum_ += ns;
}

void Histogram::Merge(const Histogram& other) {
  if (other.count_ == 0) return;
  for (int i = 0; i < kSize; ++i) counts_[i] += other.counts_[i];
  min_ = count_ == 0 ? other.min_ : std::min(min_, other.min_);
  max_ = std::max(max_, other.max_);
  count_ += other.count_;
  sum_ += other.sum_;
}

int64_t Histogram::Quantile(double q) const {
  if (count_ == 0) return 0;
  q = std::clamp(q, 0.0, 1.0);
  const int64_t rank = std::max<int64_t>(1, static_cast<int64_t>(std::ceil(q * count_)));
  int64_t seen = 0;
  for (int i = 0; i < kSize; ++i) {
    seen += counts_[i];
    if (seen >= rank) return std::clamp(UpperBound(i) - 1, min_, max_);
  }
  return max_;
}

int64_t Histogram::CountAbove(int64_t ns) const {
  int64_t n = 0;
  for (int i = Index(std::max<int64_t>(0, ns)) + 1; i < kSize; ++i) n += counts_[i];
  return n;
}

std::vector<Histogram::Bucket> Histogram::NonEmptyBuckets() const {
  std::vector<Bucket> out;
  for (int i = 0; i < kSize; ++i) {
    if (counts_[i] > 0) out.push_back({LowerBound(i), UpperBound(i), counts_[i]});
  }
  return out;
}

Histogram Histogram::FromBuckets(const std::vector<Bucket>& buckets, int64_t min_ns,
                                 int64_t max_ns, int64_t sum_ns) {
  Histogram h;
  for (const Bucket& b : buckets) {
    h.counts_[Index(b.lower_ns)] += b.count;
    h.count_ += b.count;
  }
  h.min_ = min_ns;
  h.max_ = max_ns;
  h.sum_ = sum_ns;
  return h;
}

}  // namespace handlift::loadgen
