#include "backoff.h"

#include <algorithm>
#include <cmath>

namespace handlift::client::internal {

std::string CheckBackoffPolicy(const BackoffPolicy& p) {
  if (p.initial.count() <= 0) return "reconnect.initial must be > 0 ms";
  if (p.max < p.initial) return "reconnect.max must be >= reconnect.initial";
  // A delay in nanoseconds then fits int64 with any jitter (years of
  // milliseconds would not: the conversion would be undefined).
  if (p.max > std::chrono::hours(24)) return "reconnect.max must be at most 24 h";
  if (!(p.multiplier >= 1.0) || !std::isfinite(p.multiplier)) {
    return "reconnect.multiplier must be finite and >= 1";
  }
  if (!(p.jitter >= 0.0 && p.jitter < 1.0)) return "reconnect.jitter must be in [0, 1)";
  if (p.max_attempts < 0) return "reconnect.max_attempts must be >= 0";
  return "";
}

Backoff::Backoff(const BackoffPolicy& policy, uint64_t seed) : policy_(policy), rng_(seed) {}

std::chrono::nanoseconds Backoff::BaseDelay(int n) const {
  const double initial_ns = std::chrono::duration<double, std::nano>(policy_.initial).count();
  const double max_ns = std::chrono::duration<double, std::nano>(policy_.max).count();
  // pow() overflows to inf for huge n, which the min() turns into max.
  const double d = std::min(max_ns, initial_ns * std::pow(policy_.multiplier, std::max(0, n)));
  return std::chrono::nanoseconds(static_cast<int64_t>(d));
}

std::chrono::nanoseconds Backoff::Next() {
  const double base = static_cast<double>(BaseDelay(attempts_).count());
  ++attempts_;
  if (policy_.jitter <= 0) return std::chrono::nanoseconds(static_cast<int64_t>(base));
  std::uniform_real_distribution<double> factor(1.0 - policy_.jitter, 1.0 + policy_.jitter);
  return std::chrono::nanoseconds(static_cast<int64_t>(base * factor(rng_)));
}

}  // namespace handlift::client::internal
