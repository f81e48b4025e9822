// Round-trip statistics over a sliding window of the last N samples.
#ifndef HANDLIFT_CLIENT_SRC_RTT_STATS_H_
#define HANDLIFT_CLIENT_SRC_RTT_STATS_H_

#include <cstddef>
#include <cstdint>
#include <vector>

#include "handlift/client/client.h"

namespace handlift::client::internal {

// Not thread-safe (the session guards it).
class RttWindow {
 public:
  explicit RttWindow(size_t capacity);  // capacity 0 is taken as 1

  // One pose's round trip and server time (server_send - server_receive),
  // nanoseconds.
  void Add(int64_t rtt_ns, int64_t server_ns);
  // Percentiles by nearest rank (the smallest sample with at least p% of the
  // window at or below it); all zero when empty. O(N log N).
  RttStats Snapshot() const;
  size_t size() const { return size_; }

 private:
  std::vector<int64_t> rtt_ns_, server_ns_;  // rings
  size_t next_ = 0, size_ = 0;
};

}  // namespace handlift::client::internal

#endif  // HANDLIFT_CLIENT_SRC_RTT_STATS_H_
