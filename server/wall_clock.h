// The clock of the replies' server_receive_time_ns and server_send_time_ns.
#ifndef HANDLIFT_SERVER_WALL_CLOCK_H_
#define HANDLIFT_SERVER_WALL_CLOCK_H_

#include <chrono>
#include <cstdint>

namespace handlift::server {

// Unix-epoch nanoseconds of the kernel's CLOCK_REALTIME, read directly (a
// vDSO call). Not absl::GetCurrentTimeNanos(): that interpolates with the
// CPU's cycle counter, calibrated per process, and on this project's VM
// two busy processes' readings drifted apart by ~0.1 ms within seconds and
// by ~0.5 ms in the load generator's smoke test, so one-way delays measured
// across processes (send -> server receive) came out negative or doubled.
inline int64_t WallClockNanos() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_WALL_CLOCK_H_
