// A slot of depth one between a producer that must never wait (the app's
// Send()) and a consumer that may (the stream writer): the newest value
// wins, a value not yet taken is replaced and counted as a drop.
#ifndef HANDLIFT_CLIENT_SRC_LATEST_SLOT_H_
#define HANDLIFT_CLIENT_SRC_LATEST_SLOT_H_

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <optional>
#include <utility>

namespace handlift::client::internal {

template <typename T>
class LatestSlot {
 public:
  // Stores `value`, replacing one not yet taken. Returns true if it replaced
  // one (a drop). Holds the lock only for a move: never waits on the
  // consumer. Thread-safe.
  bool Put(T value) {
    bool replaced;
    {
      std::lock_guard<std::mutex> lock(mu_);
      replaced = value_.has_value();
      value_ = std::move(value);
      if (replaced) ++drops_;
    }
    cv_.notify_one();
    return replaced;
  }

  // Waits for a value and takes it. Returns nullopt once Interrupt() was
  // called (until Resume()), even if a value is waiting.
  std::optional<T> Take() {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [this] { return interrupted_ || value_.has_value(); });
    if (interrupted_) return std::nullopt;
    return TakeLocked();
  }

  // Takes the value if there is one, interrupted or not.
  std::optional<T> TryTake() {
    std::lock_guard<std::mutex> lock(mu_);
    return TakeLocked();
  }

  // Makes Take() return nullopt (now and until Resume()); the value stays.
  void Interrupt() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      interrupted_ = true;
    }
    cv_.notify_all();
  }
  void Resume() {
    std::lock_guard<std::mutex> lock(mu_);
    interrupted_ = false;
  }

  uint64_t drops() const {
    std::lock_guard<std::mutex> lock(mu_);
    return drops_;
  }

 private:
  std::optional<T> TakeLocked() {
    std::optional<T> out = std::move(value_);
    value_.reset();
    return out;
  }

  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::optional<T> value_;
  bool interrupted_ = false;
  uint64_t drops_ = 0;
};

}  // namespace handlift::client::internal

#endif  // HANDLIFT_CLIENT_SRC_LATEST_SLOT_H_
