// A fixed-size log-linear latency histogram (HdrHistogram's layout): exact
// below 128 ns, then 64 buckets per power of two, so any recorded value is
// within 1.6% of its bucket's bounds, from 1 ns to about 18 minutes. Exact
// count, sum, min and max. Not thread-safe; merge per-thread copies.
#ifndef HANDLIFT_BENCH_LOADGEN_HISTOGRAM_H_
#define HANDLIFT_BENCH_LOADGEN_HISTOGRAM_H_

#include <cstdint>
#include <vector>

namespace handlift::loadgen {

class Histogram {
 public:
  Histogram();
  // Negative values count as 0; values beyond the range go to the last bucket
  // (max stays exact).
  void Record(int64_t ns);
  void Merge(const Histogram& other);

  int64_t count() const { return count_; }
  int64_t min_ns() const { return count_ ? min_ : 0; }
  int64_t max_ns() const { return max_; }
  double mean_ns() const { return count_ ? static_cast<double>(sum_) / count_ : 0; }
  int64_t sum_ns() const { return sum_; }
  // The value at quantile q in [0, 1]: the upper bound of the bucket that
  // holds the ceil(q * count)-th smallest value, clamped to [min, max]
  // (so it never understates). 0 if empty.
  int64_t Quantile(double q) const;
  // How many values lie in buckets wholly above `ns`: all values > ns but
  // those sharing ns's bucket (within 1.6% of it). CountAbove(Quantile(q))
  // is then at most (1 - q) * count.
  int64_t CountAbove(int64_t ns) const;

  // Non-empty buckets as (lower bound, upper bound, count), in order.
  struct Bucket {
    int64_t lower_ns, upper_ns, count;
  };
  std::vector<Bucket> NonEmptyBuckets() const;
  // Rebuilds a histogram from NonEmptyBuckets() (each count at its bucket's
  // upper bound), with the given exact min/max/sum.
  static Histogram FromBuckets(const std::vector<Bucket>& buckets, int64_t min_ns,
                               int64_t max_ns, int64_t sum_ns);

  static int Index(int64_t ns);
  static int64_t LowerBound(int index);
  static int64_t UpperBound(int index);  // exclusive
  static constexpr int kLinear = 128;
  static constexpr int kSubBuckets = 64;
  static constexpr int kOctaves = 34;  // 2^7 .. 2^40 ns
  static constexpr int kSize = kLinear + kOctaves * kSubBuckets;

 private:
  std::vector<int64_t> counts_;
  int64_t count_ = 0, sum_ = 0, min_ = 0, max_ = 0;
};

}  // namespace handlift::loadgen

#endif  // HANDLIFT_BENCH_LOADGEN_HISTOGRAM_H_
