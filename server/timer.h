// Runs callbacks at given times, on one thread of its own: for replies that
// wait for an event with a bound (CloseSession waiting for a calibration),
// so that the wait holds a timer entry rather than an RPC thread.
#ifndef HANDLIFT_SERVER_TIMER_H_
#define HANDLIFT_SERVER_TIMER_H_

#include <cstdint>
#include <map>
#include <thread>
#include <utility>

#include "absl/functional/any_invocable.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"

namespace handlift::server {

class Timer {
 public:
  using Id = uint64_t;

  Timer();
  // Shutdown().
  ~Timer();
  Timer(const Timer&) = delete;
  Timer& operator=(const Timer&) = delete;

  // Runs `fn` on the timer's thread at `when` (at once if it has passed)
  // unless Cancel(id) comes first. Callbacks due at the same time run in the
  // order they were scheduled; a slow one delays those after it. After
  // Shutdown() began, `fn` runs at once on the caller's thread and 0 is
  // returned. Thread-safe; a callback may schedule or cancel others.
  Id Schedule(absl::Time when, absl::AnyInvocable<void() &&> fn);
  // True if `id` had not run and now never will (its callback is destroyed
  // on the caller's thread); false if it ran, is running, or is unknown.
  bool Cancel(Id id);
  // Runs every callback still pending at once (on the caller's thread, in
  // time order), then joins the thread. Idempotent; must not be called from
  // a callback.
  void Shutdown();

  // Callbacks scheduled and not yet run or cancelled.
  size_t pending() const;

 private:
  void Run();

  mutable absl::Mutex mu_;
  // Keyed by (when, id): time order, then scheduling order.
  std::map<std::pair<absl::Time, Id>, absl::AnyInvocable<void() &&>> queue_ ABSL_GUARDED_BY(mu_);
  std::map<Id, absl::Time> when_ ABSL_GUARDED_BY(mu_);  // id -> its key's time
  Id next_id_ ABSL_GUARDED_BY(mu_) = 1;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::thread thread_;
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_TIMER_H_
