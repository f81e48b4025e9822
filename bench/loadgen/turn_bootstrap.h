// How far one interleaved run's latency ratio can be trusted: a paired
// bootstrap over the two servers' turns.
//
// An interleaved run (RunInterleaved) measures two servers in alternating
// turns of a few seconds. Two identical echoes measured so gave p99 ratios of
// x0.86-x1.19 from one run to the next (docs/performance.md, session 26), so
// a single ratio needs its spread beside it. The turns are the natural unit
// to resample: within a turn the frames share the host's state, and turn i of
// one server lies next to turn i of the other, so resampling the pairs of
// turns keeps the drift of the host's speed out of the comparison.
#ifndef HANDLIFT_BENCH_LOADGEN_TURN_BOOTSTRAP_H_
#define HANDLIFT_BENCH_LOADGEN_TURN_BOOTSTRAP_H_

#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "loadgen/histogram.h"

namespace handlift::loadgen {

// One pair of turns: the same stretch of time, one turn per server.
struct TurnPair {
  const Histogram* first = nullptr;   // not owned; must outlive the call
  const Histogram* second = nullptr;  // not owned; must outlive the call
};

struct QuantileRatioInterval {
  double quantile = 0;  // e.g. 0.99
  double level = 0;     // e.g. 0.90: the interval holds that share of resamples
  int turn_pairs = 0;
  int resamples = 0;
  // first's quantile / second's over all the turns (for one run, the report's
  // own p99 ratio), and the percentile interval of the resampled ratios.
  double ratio = 0;
  double low = 0, high = 0;
};

// Resamples `pairs` with replacement `resamples` times; each resample merges
// the chosen turns of each server and takes the ratio of their quantiles.
// Deterministic for a given seed. Not a substitute for more runs: with a
// dozen turns the interval is rough, and it says nothing of what changes
// between runs (the host's hours). Errors: InvalidArgument naming the
// argument: fewer than 2 pairs, a null or empty turn, quantile outside
// (0, 1), level outside (0, 1), resamples outside [100, 100000].
absl::StatusOr<QuantileRatioInterval> PairedTurnBootstrap(const std::vector<TurnPair>& pairs,
                                                          double quantile, double level,
                                                          int resamples, uint64_t seed = 1);

}  // namespace handlift::loadgen

#endif  // HANDLIFT_BENCH_LOADGEN_TURN_BOOTSTRAP_H_
