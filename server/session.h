// One tracked hand: its camera, its profile (shared const, swapped by
// pointer after calibration), the sequence lifter's state, the calibrator
// while calibrating, and counters. Owned by the SessionRegistry; frames come
// from the stream attached to it (a FrameSink), replies go back to it.
//
// Threading: Submit() is called from gRPC reactor threads and returns at
// once. At most one frame per session is lifted at a time: on the calling
// reactor thread when the session was idle and inline lifts are on (the
// default; see LiftClaimed()), else on the lift pool. A frame arriving while
// one is in flight waits in a slot of depth one, and a newer one replaces it
// (a drop, counted and reported); the waiting frame is lifted on the pool.
// Calibration frames are fed to the calibrator, and Solve() runs, on the
// low-priority calibration pool, one task per session at a time. A periodic
// search the lifter deferred (LiftOptions::defer_periodic_search) is posted
// after the reply to the nice-19 search pool, when there is one. Every
// public method is thread-safe.
#ifndef HANDLIFT_SERVER_SESSION_H_
#define HANDLIFT_SERVER_SESSION_H_

#include <atomic>
#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <grpcpp/support/status.h>

#include "absl/functional/any_invocable.h"
#include "absl/status/status.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "handlift/core/calibrator.h"
#include "handlift/core/camera.h"
#include "handlift/core/hand_profile.h"
#include "handlift/core/lifter.h"
#include "handlift/v1/handlift.pb.h"
#include "server/metrics.h"
#include "server/pose_pool.h"
#include "server/profile_store.h"
#include "server/worker_pool.h"

namespace handlift::server {

namespace v1 = ::handlift::v1;

// The receiving end of a session's replies: one per attached stream.
// Implementations must be thread-safe and must not block.
class FrameSink {
 public:
  virtual ~FrameSink() = default;
  // Queues a reply to a frame this sink submitted (or a reply to a rejected
  // frame). Returns how many queued replies were discarded to make room
  // because the client does not read (0 normally).
  virtual int Send(v1::PoseOut reply) = 0;
  // A frame this sink submitted was dropped by newest-frame-wins (no reply).
  virtual void Dropped() = 0;
  // The session is done with this sink: finish the stream with `status`
  // once the replies already queued are written.
  virtual void EndStream(const grpc::Status& status) = 0;
};

// What every session shares; outlives all sessions.
struct SessionEnv {
  WorkerPool* lift_pool = nullptr;
  WorkerPool* calibration_pool = nullptr;
  // Runs the periodic searches a session's lifter defers
  // (LiftOptions::defer_periodic_search); null: the next frame runs them.
  WorkerPool* search_pool = nullptr;
  ProfileStore* store = nullptr;
  // Calibrations store through it, DeleteProfile deletes through it. Not
  // null.
  ProfileDeleteGuard* profile_deletes = nullptr;
  Metrics* metrics = nullptr;
  PosePool* pose_pool = nullptr;  // replies' Poses; nullptr: allocated per reply
  LiftOptions lift_options;
  // Test hook: every lift sleeps this long first (makes in-flight frames
  // and newest-frame-wins observable). Zero in production.
  absl::Duration test_lift_delay = absl::ZeroDuration();
  // Test hook: the calibration task sleeps this long before feeding each
  // frame to the calibrator (makes a backlog of collected frames
  // observable). Zero in production.
  absl::Duration test_calibration_frame_delay = absl::ZeroDuration();
  // Lift a frame on the reactor thread that received it when its session
  // has none in flight, rather than handing it to the lift pool: saves the
  // two thread hand-offs per frame (13 us of server CPU per frame in the
  // closed-loop load test, docs/performance.md).
  bool lift_inline = true;
};

struct SessionParams {
  std::string id;
  std::string resume_token;
  std::string user_id;  // empty: anonymous, nothing stored
  CameraIntrinsics camera;
  Handedness handedness = Handedness::kRight;
  std::shared_ptr<const HandProfile> start_profile;
  v1::ProfileSource profile_source = v1::PROFILE_SOURCE_DEFAULT;
  bool echo = false;  // answer frames without lifting (baseline mode)
  // Calibration: null = none. The window is `calibration_frames` lifted
  // frames, or `calibration_duration_s` of capture time if > 0; a duration
  // window also closes after `calibration_frames` frames in a row whose
  // capture times did not advance it.
  std::unique_ptr<Calibrator> calibrator;
  int calibration_frames = 0;
  double calibration_duration_s = 0;
};

// A frame read from the stream and converted to core types.
struct IncomingFrame {
  uint64_t seq = 0;
  int64_t capture_time_ns = 0;
  int64_t receive_time_ns = 0;  // Unix epoch
  Keypoints2D keypoints;
};

class Session : public std::enable_shared_from_this<Session> {
 public:
  // `lifter` must have been created from params.start_profile.
  Session(const SessionEnv* env, SessionParams params, Lifter lifter);
  ~Session();

  const std::string& id() const { return id_; }
  const std::string& user_id() const { return user_id_; }
  bool echo() const { return echo_; }
  // Constant-time comparison with the session's resume token.
  bool CheckToken(absl::string_view token) const;

  // Makes `sink` the session's stream. Returns the stream it replaces (the
  // caller finishes it), or null. FailedPrecondition if the session is
  // closed; Aborted if `stream_number` (0 = not numbered) is lower than a
  // number already attached: the client has moved on to a newer stream.
  absl::StatusOr<std::shared_ptr<FrameSink>> Attach(std::shared_ptr<FrameSink> sink,
                                                    uint64_t stream_number = 0);
  // The stream `sink` ended; the session becomes DETACHED if it was the
  // current one.
  void Detach(const FrameSink* sink);

  // Queues a frame from `sink` (newest-frame-wins). A sink that is no longer
  // the session's stream, or a draining/closed session, gets the frame
  // answered with an error status instead. Returns true if the frame was
  // claimed for the caller's thread (inline lifts on, session idle): the
  // caller must then call LiftClaimed(). A caller that re-arms its read
  // first lets frames arriving during the lift take the newest-frame-wins
  // slot (StreamReactor does when its client is ahead of the session).
  [[nodiscard]] bool Submit(const std::shared_ptr<FrameSink>& sink, IncomingFrame frame);
  // Lifts and answers the frame the last Submit() that returned true
  // claimed, on the calling thread.
  void LiftClaimed();
  // Answers a frame that failed validation, with the session's state.
  void Reject(const std::shared_ptr<FrameSink>& sink, uint64_t seq, int64_t capture_time_ns,
              int64_t receive_time_ns, const absl::Status& status);
  // Fills `out` with the stream-level fields of a reply (state, progress,
  // profile source and generation, drops) for an attach acknowledgement.
  void FillReplyState(v1::PoseOut* out) const;

  // Stops taking frames (they are answered with UNAVAILABLE) but finishes
  // the one in flight and the one waiting.
  void BeginDrain();
  // Waits until no frame is in flight or waiting, or `deadline`. True if idle.
  bool WaitIdle(absl::Time deadline);
  // Ends the session: the attached stream (if any) is finished with
  // `status`, a waiting frame is dropped. A calibration whose window had
  // closed still completes and stores its profile (one still collecting is
  // abandoned). Idempotent.
  void Close(const grpc::Status& status);
  // After Close(): calls `settled` once the session has settled, i.e. once
  // the frame in flight is done (so that the final counters include it; a
  // closed session collects no frame) and a calibration whose window closed
  // is solved and its profile stored. At once, on the caller's thread, if
  // nothing of the kind is pending; else on the thread that finishes the
  // last of it (a lift or calibration thread; `settled` must be short and
  // must not call back into this session under a lock of the caller's). Not
  // called if that never happens (a pool shut down with the work still
  // queued), and then destroyed with the session. For a reply that waits
  // without holding a thread (CloseSession, which bounds the wait).
  void NotifyWhenSettled(absl::AnyInvocable<void() &&> settled);

  // Unix-epoch ns of the last frame, attach or detach.
  int64_t last_activity_ns() const { return last_activity_ns_.load(std::memory_order_relaxed); }
  bool attached() const;

  v1::SessionInfo Info() const;

 private:
  struct Work {
    std::shared_ptr<FrameSink> sink;
    IncomingFrame frame;
  };
  void Process(const Work& work);
  // A Pose for a reply: from the environment's pool if it has one.
  std::unique_ptr<v1::Pose> NewPose() const {
    return env_->pose_pool != nullptr ? env_->pose_pool->Get() : std::make_unique<v1::Pose>();
  }
  // RunCalibrationTask(), then the NotifyWhenSettled() callbacks it settled.
  void RunCalibration();
  void RunCalibrationTask();
  // The calibration's window can no longer close: TRACKING with the start
  // profile, and the message says why. No-op unless CALIBRATING.
  void AbandonCalibrationLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void FillReplyStateLocked(v1::PoseOut* out) const ABSL_SHARED_LOCKS_REQUIRED(mu_);
  v1::SessionState StateLocked() const ABSL_SHARED_LOCKS_REQUIRED(mu_);
  void Touch();
  bool SettledLocked() const ABSL_SHARED_LOCKS_REQUIRED(mu_);
  // The NotifyWhenSettled() callbacks due, if settled (empty otherwise); the
  // caller runs them once it has released mu_.
  std::vector<absl::AnyInvocable<void() &&>> TakeSettledCallbacksLocked()
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  static void RunAll(std::vector<absl::AnyInvocable<void() &&>> callbacks);

  const SessionEnv* const env_;
  const std::string id_;
  const std::string resume_token_;
  const std::string user_id_;
  const uint64_t deletes_at_open_;  // env_->profile_deletes->Deletes(user_id_)
  const CameraIntrinsics camera_;
  const Handedness handedness_;
  const bool echo_;
  const int calibration_frames_;
  const double calibration_duration_s_;

  // Only the frame in flight touches these (serialised by in_flight_).
  SequenceLifter sequence_lifter_;

  // Only the calibration task touches the calibrator (serialised by
  // calibration_task_running_).
  std::unique_ptr<Calibrator> calibrator_;

  std::atomic<int64_t> last_activity_ns_{0};

  mutable absl::Mutex mu_;
  std::shared_ptr<FrameSink> sink_ ABSL_GUARDED_BY(mu_);
  bool ever_attached_ ABSL_GUARDED_BY(mu_) = false;
  uint32_t streams_attached_ ABSL_GUARDED_BY(mu_) = 0;
  uint64_t highest_stream_number_ ABSL_GUARDED_BY(mu_) = 0;
  bool closed_ ABSL_GUARDED_BY(mu_) = false;
  bool draining_ ABSL_GUARDED_BY(mu_) = false;
  bool in_flight_ ABSL_GUARDED_BY(mu_) = false;
  std::optional<Work> waiting_ ABSL_GUARDED_BY(mu_);
  std::optional<Work> claimed_ ABSL_GUARDED_BY(mu_);  // for LiftClaimed()

  std::shared_ptr<const HandProfile> profile_ ABSL_GUARDED_BY(mu_);
  v1::ProfileSource profile_source_ ABSL_GUARDED_BY(mu_);
  uint32_t profile_generation_ ABSL_GUARDED_BY(mu_) = 0;
  // A lifter for a new profile, taken by the next Process().
  std::optional<Lifter> next_lifter_ ABSL_GUARDED_BY(mu_);

  v1::CalibrationState calibration_state_ ABSL_GUARDED_BY(mu_);
  float calibration_progress_ ABSL_GUARDED_BY(mu_) = 0;
  std::string calibration_message_ ABSL_GUARDED_BY(mu_);
  // Collection window.
  int calibration_fed_ ABSL_GUARDED_BY(mu_) = 0;
  // Duration windows: the first and the latest (largest) capture time, and
  // how many frames in a row have not advanced the latest.
  std::optional<int64_t> calibration_first_capture_ns_ ABSL_GUARDED_BY(mu_);
  int64_t calibration_latest_capture_ns_ ABSL_GUARDED_BY(mu_) = 0;
  int calibration_frames_not_advancing_ ABSL_GUARDED_BY(mu_) = 0;
  // Why the window closed, when not as asked (a duration window closed by
  // frame count); prefixed to the calibration message.
  std::string calibration_window_note_ ABSL_GUARDED_BY(mu_);
  bool calibration_window_closed_ ABSL_GUARDED_BY(mu_) = false;
  std::deque<Keypoints2D> calibration_queue_ ABSL_GUARDED_BY(mu_);
  bool calibration_task_running_ ABSL_GUARDED_BY(mu_) = false;
  bool calibration_solving_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<absl::AnyInvocable<void() &&>> on_settled_ ABSL_GUARDED_BY(mu_);

  uint64_t frames_received_ ABSL_GUARDED_BY(mu_) = 0;
  uint64_t frames_lifted_ ABSL_GUARDED_BY(mu_) = 0;
  uint64_t frames_failed_ ABSL_GUARDED_BY(mu_) = 0;
  uint64_t frames_dropped_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_SESSION_H_
