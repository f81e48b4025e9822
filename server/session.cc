#include "server/session.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "server/convert.h"
#include "server/log.h"
#include "server/wall_clock.h"

namespace handlift::server {
namespace {

// While calibrating, collection is the first 95% of the progress figure and
// Solve() the rest, so a client never sees 1.0 before TRACKING.
constexpr float kCollectShare = 0.95f;

}  // namespace

Session::Session(const SessionEnv* env, SessionParams params, Lifter lifter)
    : env_(env),
      id_(std::move(params.id)),
      resume_token_(std::move(params.resume_token)),
      user_id_(std::move(params.user_id)),
      deletes_at_open_(env->profile_deletes->Deletes(user_id_)),
      camera_(params.camera),
      handedness_(params.handedness),
      echo_(params.echo),
      calibration_frames_(std::max(1, params.calibration_frames)),
      calibration_duration_s_(params.calibration_duration_s),
      sequence_lifter_(std::move(lifter)),
      calibrator_(std::move(params.calibrator)),
      profile_(std::move(params.start_profile)),
      profile_source_(params.profile_source) {
  calibration_state_ =
      calibrator_ ? v1::CALIBRATION_STATE_CALIBRATING : v1::CALIBRATION_STATE_TRACKING;
  calibration_progress_ = calibrator_ ? 0.0f : 1.0f;
  Touch();
}

Session::~Session() = default;

bool Session::CheckToken(absl::string_view token) const {
  // Constant time in the token's content: no early exit on a mismatch.
  if (token.size() != resume_token_.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < token.size(); ++i) {
    diff |= static_cast<unsigned char>(token[i] ^ resume_token_[i]);
  }
  return diff == 0;
}

void Session::Touch() {
  last_activity_ns_.store(absl::GetCurrentTimeNanos(), std::memory_order_relaxed);
}

absl::StatusOr<std::shared_ptr<FrameSink>> Session::Attach(std::shared_ptr<FrameSink> sink,
                                                           uint64_t stream_number) {
  Touch();
  absl::MutexLock lock(&mu_);
  // Closed between the registry's lookup and here: to the client, as gone as
  // a session the lookup did not find (docs/service.md: NOT_FOUND).
  if (closed_) {
    return absl::NotFoundError(absl::StrCat("session_id: session '", id_,
                                            "' was closed or expired as this stream attached"));
  }
  if (draining_) return absl::UnavailableError("server is shutting down");
  if (stream_number != 0 && stream_number < highest_stream_number_) {
    return absl::AbortedError(absl::StrCat(
        "stale stream: this is stream ", stream_number, " of session ", id_, ", and stream ",
        highest_stream_number_, " has attached since; the newer stream keeps the session"));
  }
  highest_stream_number_ = std::max(highest_stream_number_, stream_number);
  std::shared_ptr<FrameSink> old = std::move(sink_);
  sink_ = std::move(sink);
  ever_attached_ = true;
  ++streams_attached_;
  return old;
}

void Session::Detach(const FrameSink* sink) {
  Touch();
  absl::MutexLock lock(&mu_);
  if (sink_.get() == sink) sink_.reset();
}

bool Session::attached() const {
  absl::MutexLock lock(&mu_);
  return sink_ != nullptr;
}

v1::SessionState Session::StateLocked() const {
  if (closed_) return v1::SESSION_STATE_CLOSED;
  if (!sink_) return ever_attached_ ? v1::SESSION_STATE_DETACHED : v1::SESSION_STATE_OPEN;
  return calibration_state_ == v1::CALIBRATION_STATE_CALIBRATING ? v1::SESSION_STATE_CALIBRATING
                                                                 : v1::SESSION_STATE_TRACKING;
}

void Session::FillReplyStateLocked(v1::PoseOut* out) const {
  out->set_calibration_state(calibration_state_);
  out->set_calibration_progress(calibration_progress_);
  out->set_profile_source(profile_source_);
  out->set_profile_generation(profile_generation_);
  out->set_frames_dropped(frames_dropped_);
}

void Session::FillReplyState(v1::PoseOut* out) const {
  absl::MutexLock lock(&mu_);
  FillReplyStateLocked(out);
}

void Session::Reject(const std::shared_ptr<FrameSink>& sink, uint64_t seq, int64_t capture_time_ns,
                     int64_t receive_time_ns, const absl::Status& status) {
  Touch();
  v1::PoseOut out;
  out.set_seq(seq);
  out.set_capture_time_ns(capture_time_ns);
  out.set_server_receive_time_ns(receive_time_ns);
  ToFrameStatus(status, out.mutable_status());
  {
    absl::MutexLock lock(&mu_);
    ++frames_received_;
    ++frames_failed_;
    FillReplyStateLocked(&out);
  }
  env_->metrics->FrameFailed(status.code());
  out.set_server_send_time_ns(WallClockNanos());
  const int discarded = sink->Send(std::move(out));
  if (discarded > 0) {
    absl::MutexLock lock(&mu_);
    frames_dropped_ += discarded;
  }
  env_->metrics->FramesDropped(discarded);
}

bool Session::Submit(const std::shared_ptr<FrameSink>& sink, IncomingFrame frame) {
  Touch();
  absl::Status refuse;
  bool run_now = false;
  bool claimed = false;
  std::optional<Work> replaced;
  {
    absl::MutexLock lock(&mu_);
    if (closed_) {
      refuse = absl::FailedPreconditionError("session is closed");
    } else if (draining_) {
      refuse = absl::UnavailableError("server is shutting down; frame not lifted");
    } else if (sink_ != sink) {
      refuse = absl::AbortedError("stream was superseded by a newer stream of this session");
    }
    if (refuse.ok()) {
      ++frames_received_;
      if (echo_) {
        ++frames_lifted_;  // answered below, outside the lock
      } else if (in_flight_) {
        if (waiting_) {
          replaced = std::move(waiting_);
          ++frames_dropped_;
        }
        waiting_ = Work{sink, std::move(frame)};
      } else if (env_->lift_inline) {
        in_flight_ = true;
        claimed_ = Work{sink, std::move(frame)};
        claimed = true;
      } else {
        in_flight_ = true;
        run_now = true;
      }
    }
  }
  if (!refuse.ok()) {
    // Not counted as received by this session's stream (it is not its stream).
    v1::PoseOut out;
    out.set_seq(frame.seq);
    out.set_capture_time_ns(frame.capture_time_ns);
    out.set_server_receive_time_ns(frame.receive_time_ns);
    ToFrameStatus(refuse, out.mutable_status());
    FillReplyState(&out);
    out.set_server_send_time_ns(WallClockNanos());
    env_->metrics->FrameFailed(refuse.code());
    sink->Send(std::move(out));
    return false;
  }
  env_->metrics->FrameReceived();
  if (echo_) {
    // Baseline mode: the same messages, answered on the reactor's thread
    // without lifting.
    v1::PoseOut out;
    out.set_seq(frame.seq);
    out.set_capture_time_ns(frame.capture_time_ns);
    out.set_server_receive_time_ns(frame.receive_time_ns);
    // Its Pose from the pool, as a lifted reply's: the baseline pays what
    // the service pays for the message.
    std::unique_ptr<v1::Pose> pose = NewPose();
    EchoPoseToProto(frame.keypoints, camera_, pose.get());
    out.set_allocated_pose(pose.release());
    FillReplyState(&out);
    const int64_t send_ns = WallClockNanos();
    out.set_server_send_time_ns(send_ns);
    env_->metrics->FrameLifted(0, 1e-9 * static_cast<double>(send_ns - frame.receive_time_ns));
    const int discarded = sink->Send(std::move(out));
    if (discarded > 0) {
      absl::MutexLock lock(&mu_);
      frames_dropped_ += discarded;
    }
    env_->metrics->FramesDropped(discarded);
    return false;
  }
  if (replaced) {
    env_->metrics->FramesDropped(1);
    replaced->sink->Dropped();
  }
  if (run_now) {
    Work work{sink, std::move(frame)};
    auto self = shared_from_this();
    auto task = [self, w = std::move(work)] { self->Process(w); };
    if (!env_->lift_pool->Post(std::move(task))) {
      // The pool stops only after every session drained; not answered.
      std::vector<absl::AnyInvocable<void() &&>> settled;
      {
        absl::MutexLock lock(&mu_);
        in_flight_ = false;
        ++frames_dropped_;
        settled = TakeSettledCallbacksLocked();
      }
      sink->Dropped();
      RunAll(std::move(settled));
    }
  }
  return claimed;
}

void Session::LiftClaimed() {
  std::optional<Work> work;
  {
    absl::MutexLock lock(&mu_);
    work = std::move(claimed_);
    claimed_.reset();
  }
  if (work) Process(*work);
}

void Session::Process(const Work& work) {
  const IncomingFrame& frame = work.frame;
  v1::PoseOut out;
  bool calibrate_this = false;
  {
    absl::MutexLock lock(&mu_);
    if (next_lifter_) {
      // The profile switch: the new tables were built off this path; the
      // sequence state (warm start) carries over.
      sequence_lifter_.SetLifter(std::move(*next_lifter_));
      next_lifter_.reset();
    }
    // State as of the profile this frame is lifted with.
    FillReplyStateLocked(&out);
    // (CALIBRATING implies a calibrator; the pointer itself belongs to the
    // calibration task.) A draining or closed session's window can no
    // longer close: its frames are not collected.
    calibrate_this = calibration_state_ == v1::CALIBRATION_STATE_CALIBRATING &&
                     !calibration_window_closed_ && !draining_ && !closed_;
  }
  if (env_->test_lift_delay > absl::ZeroDuration()) absl::SleepFor(env_->test_lift_delay);

  const absl::Time t0 = absl::Now();
  absl::StatusOr<LiftResult> result = sequence_lifter_.Lift(frame.keypoints, camera_);
  const double lift_seconds = absl::ToDoubleSeconds(absl::Now() - t0);

  out.set_seq(frame.seq);
  out.set_capture_time_ns(frame.capture_time_ns);
  out.set_server_receive_time_ns(frame.receive_time_ns);
  out.set_lift_time_us(static_cast<uint32_t>(std::min(lift_seconds * 1e6, 4.0e9)));
  if (result.ok()) {
    std::unique_ptr<v1::Pose> pose = NewPose();
    LiftResultToProto(*result, pose.get());
    out.set_allocated_pose(pose.release());
  } else {
    ToFrameStatus(result.status(), out.mutable_status());
    // A failed frame says nothing about the next one's pose.
    sequence_lifter_.Reset();
  }

  bool start_calibration_task = false;
  {
    absl::MutexLock lock(&mu_);
    if (result.ok()) {
      ++frames_lifted_;
    } else {
      ++frames_failed_;
    }
    // (A session closed meanwhile has abandoned its open window: Close().)
    // Only lifted frames are collected: a window of frames no palm fits
    // (the hand out of view, a detector's garbage) would close with nothing
    // the calibrator can use.
    if (calibrate_this && result.ok() && !calibration_window_closed_ && !closed_) {
      calibration_queue_.push_back(frame.keypoints);
      ++calibration_fed_;
      float collected;
      if (calibration_duration_s_ > 0) {
        // The window spans capture time from the first frame to the latest
        // (the largest capture time yet: a clock that steps back does not
        // reopen it). A stream whose capture times do not advance (unset,
        // constant, decreasing) would never close it: after
        // calibration_frames_ frames in a row that did not advance it, the
        // window closes by frame count instead, and the message says so.
        const int64_t t = frame.capture_time_ns;
        if (!calibration_first_capture_ns_) {
          calibration_first_capture_ns_ = t;
          calibration_latest_capture_ns_ = t;
          calibration_frames_not_advancing_ = 1;
        } else if (t > calibration_latest_capture_ns_) {
          calibration_latest_capture_ns_ = t;
          calibration_frames_not_advancing_ = 1;
        } else {
          ++calibration_frames_not_advancing_;
        }
        // latest >= first, so the difference is exact in uint64_t for any
        // capture times (in int64_t it can overflow).
        const double span_s =
            1e-9 * static_cast<double>(static_cast<uint64_t>(calibration_latest_capture_ns_) -
                                       static_cast<uint64_t>(*calibration_first_capture_ns_));
        const double by_time = std::min(span_s / calibration_duration_s_, 1.0);
        const double by_stall = std::min(static_cast<double>(calibration_frames_not_advancing_) /
                                             static_cast<double>(calibration_frames_),
                                         1.0);
        collected = static_cast<float>(std::max(by_time, by_stall));
        if (span_s >= calibration_duration_s_) {
          calibration_window_closed_ = true;
        } else if (calibration_frames_not_advancing_ >= calibration_frames_) {
          calibration_window_closed_ = true;
          calibration_window_note_ = absl::StrCat(
              "calibration window closed by frame count: capture_time_ns did not advance for ",
              calibration_frames_not_advancing_,
              " frames in a row (calibration.duration_s needs the frames' capture times); ",
              calibration_fed_, " frames collected over ", span_s, " s of capture time");
          calibration_message_ = calibration_window_note_;
        }
      } else {
        collected = std::min(
            1.0f, static_cast<float>(calibration_fed_) / static_cast<float>(calibration_frames_));
        if (calibration_fed_ >= calibration_frames_) calibration_window_closed_ = true;
      }
      calibration_progress_ = std::max(calibration_progress_, kCollectShare * collected);
      if (!calibration_task_running_) {
        calibration_task_running_ = true;
        start_calibration_task = true;
      }
    }
  }
  if (start_calibration_task) {
    auto self = shared_from_this();
    if (!env_->calibration_pool->Post([self] { self->RunCalibration(); })) {
      absl::MutexLock lock(&mu_);
      calibration_task_running_ = false;
      // (Not settled: this frame is still in flight.)
    }
  }

  const int64_t send_ns = WallClockNanos();
  out.set_server_send_time_ns(send_ns);
  if (result.ok()) {
    env_->metrics->FrameLifted(lift_seconds,
                               1e-9 * static_cast<double>(send_ns - frame.receive_time_ns));
  } else {
    env_->metrics->FrameFailed(result.status().code());
  }
  // Counted before the reply, so whoever has the reply sees its deferral in
  // /metrics (posted after it: the search must not hold the reply up).
  std::shared_ptr<PendingSearch> search;
  if (env_->search_pool != nullptr) search = sequence_lifter_.pending_search();
  if (search != nullptr) env_->metrics->SearchDeferred();
  const int discarded = work.sink->Send(std::move(out));
  env_->metrics->FramesDropped(discarded);
  if (search != nullptr) {
    // Refused, or not run by the session's next lift, it runs on that lift.
    const bool posted = env_->search_pool->TryPost([search, metrics = env_->metrics] {
      if (search->Run()) metrics->DeferredSearchRanOnPool();
    });
    if (!posted) env_->metrics->DeferredSearchRefused();
  }

  std::optional<Work> next;
  std::vector<absl::AnyInvocable<void() &&>> settled;
  {
    absl::MutexLock lock(&mu_);
    frames_dropped_ += discarded;
    if (waiting_) {
      next = std::move(waiting_);
      waiting_.reset();
    } else {
      in_flight_ = false;
      settled = TakeSettledCallbacksLocked();
    }
  }
  RunAll(std::move(settled));
  if (next) {
    // Re-posted rather than looped so sessions share the pool fairly.
    auto self = shared_from_this();
    std::shared_ptr<FrameSink> next_sink = next->sink;
    auto task = [self, w = std::move(*next)] { self->Process(w); };
    if (!env_->lift_pool->Post(std::move(task))) {
      {
        absl::MutexLock lock(&mu_);
        in_flight_ = false;
        ++frames_dropped_;
        settled = TakeSettledCallbacksLocked();
      }
      next_sink->Dropped();
      RunAll(std::move(settled));
    }
  }
}

void Session::RunCalibration() {
  RunCalibrationTask();
  std::vector<absl::AnyInvocable<void() &&>> settled;
  {
    absl::MutexLock lock(&mu_);
    settled = TakeSettledCallbacksLocked();
  }
  RunAll(std::move(settled));
}

void Session::RunCalibrationTask() {
  // Feed what has been collected, a frame at a time; Solve() once the
  // window closed.
  while (true) {
    Keypoints2D kp;
    int abandoned_after = -1;  // frames collected, if abandoned
    {
      absl::MutexLock lock(&mu_);
      if ((draining_ || closed_) && !calibration_window_closed_ && !calibration_solving_) {
        // The window can no longer close (frames are not collected any
        // more), so no Solve() would come of the backlog: feeding it would
        // only hold up the drain (at the pool's low priority, seconds on a
        // busy machine). A window that had closed still finishes.
        abandoned_after = calibration_fed_;
        calibration_queue_.clear();
        AbandonCalibrationLocked();
      } else if (calibration_queue_.empty()) {
        if (calibration_window_closed_ && !calibration_solving_ && calibrator_ != nullptr) {
          calibration_solving_ = true;
          break;
        }
        calibration_task_running_ = false;
        return;
      } else {
        kp = std::move(calibration_queue_.front());
        calibration_queue_.pop_front();
      }
    }
    if (abandoned_after >= 0) {
      calibrator_.reset();
      Log(LogLevel::kInfo, "calibration_abandoned",
          {{"session", id_}, {"user", user_id_}, {"frames_collected", abandoned_after}});
      absl::MutexLock lock(&mu_);
      calibration_task_running_ = false;
      return;
    }
    if (env_->test_calibration_frame_delay > absl::ZeroDuration()) {
      absl::SleepFor(env_->test_calibration_frame_delay);
    }
    // Rejected frames are the calibrator's business (counted in its
    // progress); a non-finite frame cannot reach here (validated).
    calibrator_->AddFrame(kp).IgnoreError();
  }

  const absl::Time t0 = absl::Now();
  absl::StatusOr<CalibrationResult> result = calibrator_->Solve();
  std::shared_ptr<const HandProfile> profile;
  absl::StatusOr<Lifter> lifter = absl::UnknownError("unset");
  if (result.ok()) {
    HandProfile p = result->profile;
    p.handedness = handedness_;
    profile = std::make_shared<const HandProfile>(std::move(p));
    // Tables for the new profile are built here, off the frame path.
    lifter = Lifter::Create(profile, env_->lift_options);
  }
  const double seconds = absl::ToDoubleSeconds(absl::Now() - t0);
  const bool ok = result.ok() && lifter.ok();
  env_->metrics->Calibration(ok, seconds);
  {
    absl::MutexLock lock(&mu_);
    calibration_state_ = v1::CALIBRATION_STATE_TRACKING;
    calibration_progress_ = 1.0f;
    if (ok) {
      next_lifter_ = *std::move(lifter);
      profile_ = profile;
      profile_source_ = v1::PROFILE_SOURCE_CALIBRATED;
      ++profile_generation_;
      calibration_message_ = result->summary;
    } else {
      calibration_message_ =
          absl::StrCat("calibration failed, tracking with the start profile: ",
                       result.ok() ? lifter.status().message() : result.status().message());
    }
    if (!calibration_window_note_.empty()) {
      calibration_message_ = absl::StrCat(calibration_window_note_, ". ", calibration_message_);
    }
  }
  calibrator_.reset();
  if (ok) {
    Log(LogLevel::kInfo, "calibration_done",
        {{"session", id_},
         {"user", user_id_},
         {"seconds", seconds},
         {"confidence", result->confidence},
         {"frames_used", result->frames_used},
         {"rms_px", result->rms_residual_px},
         {"scale_from_default", result->scale_from_default}});
    if (!user_id_.empty()) {
      const absl::Status s = env_->profile_deletes->PutUnlessDeleted(env_->store, user_id_,
                                                                     deletes_at_open_, *profile);
      if (absl::IsFailedPrecondition(s)) {
        Log(LogLevel::kInfo, "profile_not_stored",
            {{"session", id_}, {"user", user_id_}, {"why", std::string(s.message())}});
      } else if (!s.ok()) {
        env_->metrics->StoreError("put");
        Log(LogLevel::kError, "profile_store_put_failed",
            {{"session", id_}, {"user", user_id_}, {"error", s.ToString()}});
      }
    }
  } else {
    Log(LogLevel::kWarn, "calibration_failed",
        {{"session", id_},
         {"user", user_id_},
         {"seconds", seconds},
         {"error", result.ok() ? lifter.status().ToString() : result.status().ToString()}});
  }
  absl::MutexLock lock(&mu_);
  calibration_task_running_ = false;
}

void Session::AbandonCalibrationLocked() {
  if (calibration_state_ != v1::CALIBRATION_STATE_CALIBRATING) return;
  calibration_state_ = v1::CALIBRATION_STATE_TRACKING;
  calibration_progress_ = 1.0f;  // as after a failed solve: nothing more to come
  calibration_message_ =
      absl::StrCat("calibration abandoned (", draining_ ? "server shutting down" : "session closed",
                   ") before its window closed; tracking with the start profile");
}

void Session::BeginDrain() {
  absl::MutexLock lock(&mu_);
  draining_ = true;
}

bool Session::WaitIdle(absl::Time deadline) {
  absl::MutexLock lock(&mu_);
  auto idle = [this]() ABSL_SHARED_LOCKS_REQUIRED(mu_) {
    return !in_flight_ && !waiting_ && !calibration_task_running_;
  };
  return mu_.AwaitWithDeadline(absl::Condition(&idle), deadline);
}

void Session::Close(const grpc::Status& status) {
  std::shared_ptr<FrameSink> sink;
  std::optional<Work> dropped;
  {
    absl::MutexLock lock(&mu_);
    if (closed_) return;
    closed_ = true;
    // An open window can no longer close (no frame is collected from now
    // on): the calibration is over, as the final SessionInfo says. One whose
    // window had closed is solved and stored (NotifyWhenSettled()).
    if (!calibration_window_closed_) AbandonCalibrationLocked();
    sink = std::move(sink_);
    sink_.reset();
    if (waiting_) {
      dropped = std::move(waiting_);
      waiting_.reset();
      ++frames_dropped_;
    }
  }
  if (dropped) {
    env_->metrics->FramesDropped(1);
    dropped->sink->Dropped();
  }
  if (sink) sink->EndStream(status);
}

void Session::NotifyWhenSettled(absl::AnyInvocable<void() &&> settled) {
  {
    absl::MutexLock lock(&mu_);
    if (!SettledLocked()) {
      on_settled_.push_back(std::move(settled));
      return;
    }
  }
  std::move(settled)();
}

bool Session::SettledLocked() const {
  return !in_flight_ && !(calibration_window_closed_ && calibration_task_running_);
}

std::vector<absl::AnyInvocable<void() &&>> Session::TakeSettledCallbacksLocked() {
  if (on_settled_.empty() || !SettledLocked()) return {};
  return std::exchange(on_settled_, {});
}

void Session::RunAll(std::vector<absl::AnyInvocable<void() &&>> callbacks) {
  for (auto& callback : callbacks) std::move(callback)();
}

v1::SessionInfo Session::Info() const {
  v1::SessionInfo info;
  absl::MutexLock lock(&mu_);
  info.set_session_id(id_);
  info.set_user_id(user_id_);
  info.set_state(StateLocked());
  info.set_calibration_state(calibration_state_);
  info.set_calibration_progress(calibration_progress_);
  info.set_calibration_message(calibration_message_);
  info.set_profile_source(profile_source_);
  ProfileToProto(*profile_, info.mutable_profile());
  info.set_profile_generation(profile_generation_);
  info.set_frames_received(frames_received_);
  info.set_frames_lifted(frames_lifted_);
  info.set_frames_failed(frames_failed_);
  info.set_frames_dropped(frames_dropped_);
  info.set_streams_attached(streams_attached_);
  return info;
}

}  // namespace handlift::server
