// Client and Session. A session runs one supervisor thread that owns the
// stream's lifetime: it attaches (a FrameIn carrying only `attach`), and on a
// broken stream waits out the backoff and attaches again with the resume
// token. The stream itself is a callback reactor. Send() starts the write of
// its frame when none is outstanding (else the frame waits in the
// newest-frame-wins slot for the write before it to finish), so the app's
// thread never waits on the network and no thread is woken per frame. The
// read for a frame's answer is started right after the frame's write, from
// the same thread, and not re-armed once every frame written has been
// answered: gRPC sends a stream's flow-control update when a read is started,
// and armed with the write the update leaves in the frame's segment instead
// of one of its own (docs/client.md).
#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <mutex>
#include <new>
#include <random>
#include <string>
#include <thread>
#include <utility>

#include <grpcpp/grpcpp.h>

#include "backoff.h"
#include "convert.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "handlift/client/client.h"
#include "handlift/v1/handlift.grpc.pb.h"
#include "rtt_stats.h"

namespace handlift::client {
namespace {

namespace v1 = ::handlift::v1;
using SteadyClock = std::chrono::steady_clock;

// Replies to frames the server dropped never come; keep the RTT bookkeeping
// bounded even against a server that stops answering.
constexpr size_t kMaxInflight = 4096;

// A read held back because every frame written was answered is started anyway
// once the stream has been idle this long (checked as often), so that a
// stream the server ends, or a cut connection, is noticed by an app that has
// stopped sending. An app streaming at 5 Hz or faster never waits this long.
constexpr std::chrono::milliseconds kIdleReadAfter{100};

// The session whose on_pose callback this thread is running, if any.
thread_local const void* delivering_session = nullptr;

}  // namespace

namespace internal {

// A frame between Send() and the stream.
struct Pending {
  v1::FrameIn msg;
  uint64_t seq = 0;
  SteadyClock::time_point sent;  // Send() time: RTT is what the app waits
};

}  // namespace internal

namespace {

void SetDeadline(grpc::ClientContext* ctx, std::chrono::milliseconds timeout) {
  ctx->set_deadline(std::chrono::system_clock::now() + timeout);
}

grpc::Status Invalid(const std::string& what) {
  return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, what);
}

// What a broken stream means for the session.
enum class Verdict { kRetry, kSessionLost, kFatal };

Verdict Classify(const grpc::Status& s) {
  switch (s.error_code()) {
    // OK without our half-close: the server ended the stream (session closed
    // or expired there); the next attach tells which.
    case grpc::StatusCode::OK:
    case grpc::StatusCode::UNAVAILABLE:
    case grpc::StatusCode::CANCELLED:
    case grpc::StatusCode::DEADLINE_EXCEEDED:
    case grpc::StatusCode::INTERNAL:
    case grpc::StatusCode::UNKNOWN:
      return Verdict::kRetry;
    case grpc::StatusCode::NOT_FOUND:            // expired, or the server restarted
    case grpc::StatusCode::FAILED_PRECONDITION:  // closed at the server
      return Verdict::kSessionLost;
    default:  // PERMISSION_DENIED, ABORTED (another stream took over), ...
      return Verdict::kFatal;
  }
}

struct Connection {
  ClientOptions options;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::HandLift::Stub> stub;
  std::unique_ptr<grpc::health::v1::Health::Stub> health;
};

// The CloseSession RPC for session `id`, within the connection's rpc_timeout.
grpc::Status CloseSessionRpc(const Connection& conn, const std::string& id,
                             const std::string& token) {
  grpc::ClientContext ctx;
  SetDeadline(&ctx, conn.options.rpc_timeout);
  v1::CloseSessionRequest req;
  req.set_session_id(id);
  req.set_resume_token(token);
  v1::CloseSessionResponse resp;
  return conn.stub->CloseSession(&ctx, req, &resp);
}

class SessionImpl final : public Session {
 public:
  SessionImpl(std::shared_ptr<Connection> conn, SessionOptions options,
              v1::OpenSessionRequest request, const v1::OpenSessionResponse& response)
      : conn_(std::move(conn)),
        options_(std::move(options)),
        open_request_(std::move(request)),
        info_(internal::InfoFromProto(response)),
        session_id_(response.session_id()),
        resume_token_(response.resume_token()),
        rtt_(options_.rtt_window),
        backoff_(conn_->options.reconnect, std::random_device{}()) {}

  ~SessionImpl() override {
    if (delivering_session == this) {
      // The stream's reactions, one of them this callback, still use this
      // object: neither waiting for them nor freeing it is possible. Say so,
      // rather than std::terminate() on the joinable supervisor.
      std::fputs(
          "handlift client: a Session was destroyed from its own on_pose callback, which "
          "SessionOptions::on_pose does not allow; aborting\n",
          stderr);
      std::abort();
    }
    Close();
  }

  void Start() {
    supervisor_ = std::thread([this] { Supervise(); });
  }

  // For OpenSession() when Start() failed: the session ends here without an
  // RPC (the caller closes it at the server).
  void DiscardUnstarted() {
    std::lock_guard<std::mutex> lock(mu_);
    close_started_ = close_done_ = closing_ = true;
    stopped_.store(true, std::memory_order_release);
    state_ = SessionState::kClosed;
  }

  uint64_t Send(const Frame& frame) override {
    if (stopped_.load(std::memory_order_acquire)) return 0;
    internal::Pending p;
    internal::FrameToProto(frame, &p.msg);
    p.sent = SteadyClock::now();
    std::lock_guard<std::mutex> lock(mu_);
    const uint64_t seq = next_seq_++;
    p.msg.set_seq(seq);
    p.seq = seq;
    DropSlotLocked();  // newest frame wins
    slot_ = std::move(p);
    ++frames_sent_;
    if (stream_ != nullptr) PumpLocked(stream_);
    return seq;
  }

  bool Poll(Pose* pose) override {
    std::lock_guard<std::mutex> lock(mu_);
    return PopLocked(pose);
  }

  bool WaitForPose(Pose* pose, std::chrono::system_clock::time_point deadline) override {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait_until(lock, deadline, [this] {
      return !queue_.empty() || state_ == SessionState::kClosed || state_ == SessionState::kFailed;
    });
    return PopLocked(pose);
  }

  RttStats GetRttStats() const override {
    std::lock_guard<std::mutex> lock(mu_);
    return rtt_.Snapshot();
  }

  SessionStats GetStats() const override {
    std::lock_guard<std::mutex> lock(mu_);
    SessionStats s = stats_;
    s.frames_sent = frames_sent_;
    s.frames_dropped_local = slot_drops_;
    return s;
  }

  SessionState state() const override {
    std::lock_guard<std::mutex> lock(mu_);
    return state_;
  }
  grpc::Status last_error() const override {
    std::lock_guard<std::mutex> lock(mu_);
    return last_error_;
  }
  std::string id() const override {
    std::lock_guard<std::mutex> lock(mu_);
    return session_id_;
  }
  const SessionInfo& open_info() const override { return info_; }

  grpc::Status Close() override {
    // Close() joins the supervisor, which waits for the stream's reactions,
    // one of which is running the callback.
    if (delivering_session == this) {
      return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                          "Session::Close() called from the on_pose callback");
    }
    {
      std::unique_lock<std::mutex> lock(mu_);
      if (close_started_) {
        cv_.wait(lock, [this] { return close_done_; });
        return close_status_;
      }
      close_started_ = true;
      closing_ = true;
      stopped_.store(true, std::memory_order_release);
    }
    cv_.notify_all();
    stream_cv_.notify_all();
    // The supervisor drains the stream within close_timeout, then cancels it.
    if (supervisor_.joinable()) supervisor_.join();

    grpc::Status status;
    std::string id, token;
    bool server_knows;
    {
      std::lock_guard<std::mutex> lock(mu_);
      id = session_id_;
      token = resume_token_;
      server_knows = !session_lost_;
    }
    if (server_knows) {
      status = CloseSessionRpc(*conn_, id, token);
      // Already gone at the server (idle expiry) is what Close() wanted.
      if (status.error_code() == grpc::StatusCode::NOT_FOUND) status = grpc::Status::OK;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      // A failed session stays failed (last_error() keeps saying why): an
      // app that checks state() after Close() must still see the failure.
      if (state_ != SessionState::kFailed) state_ = SessionState::kClosed;
      // A frame no stream took (Close() during a reconnect) will never be
      // written.
      DropSlotLocked();
      close_status_ = status;
      close_done_ = true;
    }
    cv_.notify_all();
    return status;
  }

 private:
  // One stream attempt. Its fields are guarded by the session's mu_, and its
  // operations are started under mu_: gRPC never runs a reaction inside a
  // Start*() call (it schedules them), so that cannot deadlock. The
  // supervisor holds the call open (AddHold) for as long as threads other
  // than the reactions may start operations, i.e. until it sets `held` false.
  class Stream final : public grpc::ClientBidiReactor<v1::FrameIn, v1::PoseOut> {
   public:
    explicit Stream(SessionImpl* session) : session_(session) {}

    void OnWriteDone(bool ok) override { session_->OnWriteDone(this, ok); }
    void OnWritesDoneDone(bool ok) override { session_->OnWriteDone(this, ok); }
    void OnReadDone(bool ok) override { session_->OnReadDone(this, ok); }
    void OnDone(const grpc::Status& status) override { session_->OnStreamDone(this, status); }

    grpc::ClientContext ctx;
    v1::FrameIn attach;
    internal::Pending out;  // owned by the outstanding frame write
    v1::PoseOut in;         // owned by the outstanding read
    bool held = true;       // Start*() allowed: the supervisor's hold is on
    bool writing = false;   // a write (the attach, a frame, the half-close) is outstanding
    bool reading = false;   // a read is outstanding, or its pose is being delivered
    bool attach_written = false, attach_acked = false;
    bool draining = false;     // Close(): half-close, then read until the server ends
    bool writes_done = false;  // the half-close was started
    bool broken = false;       // a read or write failed: the call is over
    bool done = false;         // OnDone ran; `status` is set
    // The newest frame whose write was started, and the newest answered.
    uint64_t last_started_seq = 0, last_answered_seq = 0;
    // While no read is outstanding (every frame written was answered): since
    // when.
    SteadyClock::time_point read_held_since;
    grpc::Status status;

   private:
    SessionImpl* const session_;
  };

  bool PopLocked(Pose* pose) {
    if (queue_.empty()) return false;
    *pose = std::move(queue_.front());
    queue_.pop_front();
    return true;
  }

  void SetState(SessionState s) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (state_ == SessionState::kClosed) return;
      state_ = s;
    }
    cv_.notify_all();
  }

  void Supervise() {
    int streams = 0;
    while (true) {
      grpc::Status status = RunStream(streams++);
      bool closing, attached;
      {
        std::lock_guard<std::mutex> lock(mu_);
        closing = closing_;
        attached = attached_;
        attached_ = false;
        if (!status.ok()) last_error_ = status;
      }
      if (closing) break;
      if (attached) backoff_.Reset();

      const Verdict verdict = Classify(status);
      if (verdict == Verdict::kFatal ||
          (verdict == Verdict::kSessionLost && !options_.reopen_lost_session)) {
        Fail(status, verdict == Verdict::kSessionLost);
        break;
      }
      if (backoff_.Exhausted()) {
        Fail(grpc::Status(status.error_code(),
                          "gave up reconnecting after " + std::to_string(backoff_.attempts()) +
                              " attempts; last error: " + status.error_message()),
             false);
        break;
      }
      SetState(SessionState::kReconnecting);
      if (!SleepUnlessClosing(backoff_.Next())) break;
      if (verdict == Verdict::kSessionLost) {
        grpc::Status s = Reopen();
        if (!s.ok()) {
          // Reopen failures are retried like stream failures; a fatal one
          // (e.g. INVALID_ARGUMENT, RESOURCE_EXHAUSTED) cannot get better.
          // Fail() also wakes the app's waiters.
          if (Classify(s) == Verdict::kFatal) {
            Fail(s, /*session_lost=*/true);
            break;
          }
          std::lock_guard<std::mutex> lock(mu_);
          last_error_ = s;
        }
      }
    }
  }

  void Fail(const grpc::Status& status, bool session_lost) {
    stopped_.store(true, std::memory_order_release);
    {
      std::lock_guard<std::mutex> lock(mu_);
      last_error_ = status;
      session_lost_ = session_lost;
      if (state_ != SessionState::kClosed) state_ = SessionState::kFailed;
      DropSlotLocked();
    }
    cv_.notify_all();
  }

  // A frame still waiting in the send slot will not be written (a newer one
  // replaces it, or the session ended): counted as dropped, so that every
  // frame Send() accepted is accounted for.
  void DropSlotLocked() {
    if (!slot_.has_value()) return;
    ++slot_drops_;
    slot_.reset();
  }

  // False if Close() interrupted the wait.
  bool SleepUnlessClosing(std::chrono::nanoseconds delay) {
    std::unique_lock<std::mutex> lock(mu_);
    return !stream_cv_.wait_for(lock, delay, [this] { return closing_; });
  }

  grpc::Status Reopen() {
    grpc::ClientContext ctx;
    SetDeadline(&ctx, conn_->options.rpc_timeout);
    v1::OpenSessionResponse resp;
    grpc::Status s = conn_->stub->OpenSession(&ctx, open_request_, &resp);
    if (!s.ok()) return s;
    std::lock_guard<std::mutex> lock(mu_);
    session_id_ = resp.session_id();
    resume_token_ = resp.resume_token();
    ++stats_.sessions_reopened;
    return s;
  }

  // One stream: attach, stream until it breaks or Close(), drain, and return
  // the call's status once gRPC is done with it.
  grpc::Status RunStream(int attempt) {
    auto stream = std::make_unique<Stream>(this);
    Stream* const r = stream.get();
    std::unique_lock<std::mutex> lock(mu_);
    if (closing_) return grpc::Status::CANCELLED;
    r->attach.mutable_attach()->set_session_id(session_id_);
    r->attach.mutable_attach()->set_resume_token(resume_token_);
    // Numbered, so that if this stream's predecessor's attach reaches the
    // server after this one, the server keeps this one.
    r->attach.mutable_attach()->set_stream_number(++streams_started_);
    // seq 0 marks the attach acknowledgement: frames start at 1.
    r->attach.set_seq(0);
    inflight_.clear();  // the old stream's answers are lost with it
    if (state_ != SessionState::kClosed) {
      state_ = attempt == 0 ? SessionState::kConnecting : SessionState::kReconnecting;
    }
    // Binds the reactor to a new call; nothing goes out before StartCall().
    conn_->stub->async()->Stream(&r->ctx, r);
    r->AddHold();
    r->writing = true;
    r->StartWrite(&r->attach);
    // Armed even before the attach is acknowledged: a dead call's read fails
    // at once, which ends it.
    r->reading = true;
    r->StartRead(&r->in);
    r->StartCall();
    stream_ = r;

    while (!r->broken && !closing_) {
      stream_cv_.wait_for(lock, kIdleReadAfter);
      if (!r->reading && SteadyClock::now() - r->read_held_since >= kIdleReadAfter) {
        ArmReadLocked(r);
      }
    }
    if (!r->broken) {
      // Clean close: the frame still waiting goes out, then the half-close,
      // and the server answers what it has (it finishes the stream with OK).
      r->draining = true;
      PumpLocked(r);
      ArmReadLocked(r);
      if (!stream_cv_.wait_for(lock, options_.close_timeout, [r] { return r->broken; })) {
        r->ctx.TryCancel();
      }
    }
    // From here on nothing starts an operation (PumpLocked and ArmReadLocked
    // check `held`), and the call ends once the outstanding ones are done.
    stream_ = nullptr;
    r->held = false;
    r->RemoveHold();
    stream_cv_.wait(lock, [r] { return r->done; });
    return r->status;
  }

  // Starts writing the frame waiting in the slot, or the half-close when
  // draining, if the stream can write now.
  void PumpLocked(Stream* r) {
    if (!r->held || r->writing || r->broken || r->writes_done || !r->attach_written) return;
    if (slot_.has_value()) {
      r->out = std::move(*slot_);
      slot_.reset();
      if (inflight_.size() >= kMaxInflight) inflight_.pop_front();
      inflight_.emplace_back(r->out.seq, r->out.sent);
      r->last_started_seq = r->out.seq;
      r->writing = true;
      r->StartWrite(&r->out.msg);
    } else if (r->draining) {
      r->writing = r->writes_done = true;
      r->StartWritesDone();
    } else {
      return;
    }
    // Right after the write, from the same thread: the read's flow-control
    // update then goes out with the frame.
    ArmReadLocked(r);
  }

  void ArmReadLocked(Stream* r) {
    if (!r->held || r->reading || r->broken) return;
    r->reading = true;
    r->StartRead(&r->in);
  }

  void OnWriteDone(Stream* r, bool ok) {
    std::lock_guard<std::mutex> lock(mu_);
    r->writing = false;
    if (!ok) {
      // The call is broken; its status says why. The frame is lost with it.
      r->broken = true;
      stream_cv_.notify_all();
      return;
    }
    if (!r->attach_written) {
      r->attach_written = true;
    } else if (!r->writes_done) {
      CountWrittenLocked(r->out.seq);
    }
    PumpLocked(r);
  }

  // The server's answer to a frame can be read before the write's
  // completion has been reported, so whichever of the two comes first counts
  // the frame as written: a caller who holds a frame's pose sees it in
  // frames_written. Frames are written in seq order, one at a time, so only
  // the newest frame can be pending.
  void CountWrittenLocked(uint64_t seq) {
    if (seq <= last_written_seq_) return;
    last_written_seq_ = seq;
    ++stats_.frames_written;
  }

  void OnReadDone(Stream* r, bool ok) {
    const auto now = SteadyClock::now();
    if (!ok) {
      std::lock_guard<std::mutex> lock(mu_);
      r->reading = false;
      r->broken = true;  // the server ended the stream, or it broke
      stream_cv_.notify_all();
      return;
    }
    if (r->in.seq() == 0) {
      // The attach acknowledgement.
      {
        std::lock_guard<std::mutex> lock(mu_);
        r->attach_acked = true;
        attached_ = true;
        if (streams_attached_++ > 0) ++stats_.reconnects;
        if (state_ != SessionState::kClosed) state_ = SessionState::kStreaming;
        ReadFinishedLocked(r, now);
      }
      cv_.notify_all();
      return;
    }
    // `r->in` belongs to this read until ReadFinishedLocked.
    Pose pose;
    internal::PoseFromProto(r->in, &pose);
    {
      std::lock_guard<std::mutex> lock(mu_);
      // Replies come in seq order; older entries were dropped by the server.
      while (!inflight_.empty() && inflight_.front().first < pose.seq) inflight_.pop_front();
      if (!inflight_.empty() && inflight_.front().first == pose.seq) {
        pose.rtt =
            std::chrono::duration_cast<std::chrono::nanoseconds>(now - inflight_.front().second);
        inflight_.pop_front();
        rtt_.Add(pose.rtt.count(),
                 std::max<int64_t>(0, pose.server_send_time_ns - pose.server_receive_time_ns));
      }
      r->last_answered_seq = std::max(r->last_answered_seq, pose.seq);
      CountWrittenLocked(pose.seq);
      ++stats_.poses_received;
      if (!pose.ok()) ++stats_.poses_failed;
      stats_.server_frames_dropped =
          std::max(stats_.server_frames_dropped, pose.server_frames_dropped);
    }
    // Delivered before the next read is started, so poses arrive in order
    // and the callback is never run twice at once.
    Deliver(std::move(pose));
    std::lock_guard<std::mutex> lock(mu_);
    ReadFinishedLocked(r, now);
  }

  // Re-arms the read if an answer is still owed (or the stream is
  // draining); otherwise holds it back for the next write.
  void ReadFinishedLocked(Stream* r, SteadyClock::time_point now) {
    r->reading = false;
    const bool owed = !r->attach_acked || r->last_started_seq > r->last_answered_seq;
    if (owed || r->draining) {
      ArmReadLocked(r);
    } else {
      r->read_held_since = now;
    }
  }

  void OnStreamDone(Stream* r, const grpc::Status& status) {
    std::lock_guard<std::mutex> lock(mu_);
    r->status = status;
    r->done = true;
    // Under the lock: the supervisor deletes the stream once it sees `done`.
    stream_cv_.notify_all();
  }

  void Deliver(Pose pose) {
    if (options_.on_pose) {
      delivering_session = this;
      // Exceptions must not unwind through gRPC's threads.
      try {
        options_.on_pose(pose);
      } catch (...) {
      }
      delivering_session = nullptr;
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (queue_.size() >= std::max<size_t>(1, options_.poll_queue_capacity)) {
        queue_.pop_front();
        ++stats_.poll_overflow;
      }
      queue_.push_back(std::move(pose));
    }
    cv_.notify_all();
  }

  const std::shared_ptr<Connection> conn_;
  const SessionOptions options_;
  const v1::OpenSessionRequest open_request_;
  const SessionInfo info_;

  std::atomic<bool> stopped_{false};  // Send() refuses frames

  mutable std::mutex mu_;
  std::condition_variable cv_;         // the app's waits: poses, state
  std::condition_variable stream_cv_;  // the supervisor's: stream events, Close()
  uint64_t next_seq_ = 1;
  uint64_t frames_sent_ = 0;
  // The newest frame not yet written; a frame replaced here is a local drop.
  std::optional<internal::Pending> slot_;
  uint64_t slot_drops_ = 0;
  Stream* stream_ = nullptr;  // the stream Send() may write to; owned by the supervisor
  std::string session_id_;
  std::string resume_token_;
  uint64_t streams_started_ = 0;
  SessionState state_ = SessionState::kConnecting;
  grpc::Status last_error_;
  bool closing_ = false;
  bool close_started_ = false, close_done_ = false;
  grpc::Status close_status_;
  bool session_lost_ = false;  // the server does not know session_id_
  bool attached_ = false;      // the current stream was acknowledged
  int streams_attached_ = 0;
  std::deque<std::pair<uint64_t, SteadyClock::time_point>> inflight_;
  uint64_t last_written_seq_ = 0;  // the newest frame counted in frames_written
  std::deque<Pose> queue_;
  internal::RttWindow rtt_;
  SessionStats stats_;

  internal::Backoff backoff_;  // supervisor thread only
  std::thread supervisor_;
};

class ClientImpl final : public Client {
 public:
  explicit ClientImpl(std::shared_ptr<Connection> conn) : conn_(std::move(conn)) {}

  grpc::Status OpenSession(const SessionOptions& options,
                           std::unique_ptr<Session>* session) override {
    if (session == nullptr) return Invalid("session: must not be null");
    try {
      return OpenSessionOrThrow(options, session);
    } catch (const std::bad_alloc&) {
      // Short enough to be stored without allocating.
      return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "out of memory");
    } catch (const std::exception& e) {
      return grpc::Status(grpc::StatusCode::INTERNAL,
                          std::string("cannot start the session: ") + e.what());
    }
  }

  grpc::Status CheckHealth(bool* serving, const std::string& service) override {
    if (serving == nullptr) return Invalid("serving: must not be null");
    *serving = false;
    grpc::ClientContext ctx;
    SetDeadline(&ctx, conn_->options.rpc_timeout);
    grpc::health::v1::HealthCheckRequest req;
    req.set_service(service);
    grpc::health::v1::HealthCheckResponse resp;
    grpc::Status s = conn_->health->Check(&ctx, req, &resp);
    if (s.ok()) *serving = resp.status() == grpc::health::v1::HealthCheckResponse::SERVING;
    return s;
  }

  const ClientOptions& options() const override { return conn_->options; }

 private:
  // What the session's own buffers and waits can take (the server checks
  // the rest); checked before any RPC.
  static grpc::Status CheckSessionOptions(const SessionOptions& o) {
    if (o.close_timeout.count() < 0) return Invalid("close_timeout: must be >= 0");
    if (o.close_timeout > kMaxCloseTimeout) {
      return Invalid("close_timeout: must be at most " + std::to_string(kMaxCloseTimeout.count()) +
                     " ms, got " + std::to_string(o.close_timeout.count()));
    }
    if (o.rtt_window > kMaxRttWindow) {
      return Invalid("rtt_window: must be at most " + std::to_string(kMaxRttWindow) +
                     " poses, got " + std::to_string(o.rtt_window));
    }
    if (o.poll_queue_capacity > kMaxPollQueueCapacity) {
      return Invalid("poll_queue_capacity: must be at most " +
                     std::to_string(kMaxPollQueueCapacity) + " poses, got " +
                     std::to_string(o.poll_queue_capacity));
    }
    return grpc::Status::OK;
  }

  // Best effort, never throws: the server drops the session (else it holds
  // one of its --max-sessions slots until the idle expiry).
  void CloseOnServer(const std::string& id, const std::string& token) noexcept {
    try {
      CloseSessionRpc(*conn_, id, token);
    } catch (...) {
    }
  }

  grpc::Status OpenSessionOrThrow(const SessionOptions& options,
                                  std::unique_ptr<Session>* session) {
    if (grpc::Status s = CheckSessionOptions(options); !s.ok()) return s;
    v1::OpenSessionRequest req;
    if (grpc::Status s = internal::OpenRequestFromOptions(options, &req); !s.ok()) return s;
    grpc::ClientContext ctx;
    SetDeadline(&ctx, conn_->options.rpc_timeout);
    v1::OpenSessionResponse resp;
    grpc::Status s = conn_->stub->OpenSession(&ctx, req, &resp);
    if (!s.ok()) return s;
    // The server holds the session from here on: if it cannot be started
    // here, close it there before reporting.
    std::unique_ptr<SessionImpl> impl;
    try {
      impl = std::make_unique<SessionImpl>(conn_, options, std::move(req), resp);
      impl->Start();
    } catch (...) {
      if (impl != nullptr) impl->DiscardUnstarted();
      impl.reset();
      CloseOnServer(resp.session_id(), resp.resume_token());
      throw;
    }
    *session = std::move(impl);
    return grpc::Status::OK;
  }

  std::shared_ptr<Connection> conn_;
};

}  // namespace

grpc::Status Client::Connect(const ClientOptions& options, std::unique_ptr<Client>* client) {
  if (client == nullptr) return Invalid("client: must not be null");
  if (options.target.empty()) return Invalid("target: required (host:port)");
  if (options.rpc_timeout.count() <= 0) return Invalid("rpc_timeout: must be > 0 ms");
  if (options.connect_timeout.count() < 0) return Invalid("connect_timeout: must be >= 0 ms");
  if (options.keepalive.count() < 0) return Invalid("keepalive: must be >= 0 ms");
  if (std::string why = internal::CheckBackoffPolicy(options.reconnect); !why.empty()) {
    return Invalid(why);
  }

  grpc::ChannelArguments args;
  // gRPC's own reconnect defaults (1 s initial, 120 s max) would keep the
  // channel down long after a server restart; follow our schedule instead.
  const auto ms = [](std::chrono::milliseconds d) {
    return static_cast<int>(std::min<int64_t>(d.count(), INT32_MAX));
  };
  // (Not GRPC_ARG_MIN_RECONNECT_BACKOFF_MS: gRPC uses it as the minimum
  // connect timeout, and a slow link needs its 20 s default.)
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, ms(options.reconnect.initial));
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, ms(options.reconnect.max));
  if (options.keepalive.count() > 0) {
    args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, ms(options.keepalive));
    args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, std::max(1000, ms(options.keepalive)));
    args.SetInt(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 0);
  }
  std::shared_ptr<grpc::ChannelCredentials> creds;
  if (options.use_tls) {
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = options.tls_root_certs_pem;
    creds = grpc::SslCredentials(ssl);
  } else {
    creds = grpc::InsecureChannelCredentials();
  }
  auto conn = std::make_shared<Connection>();
  conn->options = options;
  conn->channel = grpc::CreateCustomChannel(options.target, creds, args);
  if (!conn->channel->WaitForConnected(std::chrono::system_clock::now() +
                                       options.connect_timeout)) {
    return grpc::Status(grpc::StatusCode::UNAVAILABLE,
                        "cannot reach " + options.target + " within " +
                            std::to_string(options.connect_timeout.count()) + " ms");
  }
  conn->stub = v1::HandLift::NewStub(conn->channel);
  conn->health = grpc::health::v1::Health::NewStub(conn->channel);
  *client = std::make_unique<ClientImpl>(std::move(conn));
  return grpc::Status::OK;
}

}  // namespace handlift::client
