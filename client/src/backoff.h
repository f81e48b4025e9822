// The reconnect schedule of BackoffPolicy (client.h): exponential, capped,
// with multiplicative jitter so that many devices dropped by one outage do
// not reconnect in lock step.
#ifndef HANDLIFT_CLIENT_SRC_BACKOFF_H_
#define HANDLIFT_CLIENT_SRC_BACKOFF_H_

#include <chrono>
#include <cstdint>
#include <random>
#include <string>

#include "handlift/client/client.h"

namespace handlift::client::internal {

// Empty if `policy` is usable, else what is wrong with it.
std::string CheckBackoffPolicy(const BackoffPolicy& policy);

// Not thread-safe (one per session's supervisor thread).
class Backoff {
 public:
  Backoff(const BackoffPolicy& policy, uint64_t seed);

  // The un-jittered delay before attempt `n` (0-based).
  std::chrono::nanoseconds BaseDelay(int n) const;
  // The delay before the next attempt (BaseDelay(attempts()) with jitter);
  // counts the attempt.
  std::chrono::nanoseconds Next();
  // After a success: the next delay starts from `initial` again.
  void Reset() { attempts_ = 0; }
  int attempts() const { return attempts_; }
  // True once max_attempts consecutive attempts were counted (never if 0).
  bool Exhausted() const { return policy_.max_attempts > 0 && attempts_ >= policy_.max_attempts; }

 private:
  BackoffPolicy policy_;
  std::mt19937_64 rng_;
  int attempts_ = 0;
};

}  // namespace handlift::client::internal

#endif  // HANDLIFT_CLIENT_SRC_BACKOFF_H_
