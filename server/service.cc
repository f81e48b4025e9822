#include "server/service.h"

#include <chrono>
#include <cmath>
#include <deque>
#include <random>

#include "absl/strings/ascii.h"
#include "absl/strings/escaping.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "server/convert.h"
#include "server/log.h"
#include "server/wall_clock.h"

namespace handlift::server {
namespace {

constexpr char kSessionIdKey[] = "handlift-session-id";
constexpr char kResumeTokenKey[] = "handlift-resume-token";
constexpr char kStreamNumberKey[] = "handlift-stream-number";

std::string RandomHex(int bytes) {
  // std::random_device reads the kernel's CSPRNG on Linux (getrandom).
  static thread_local std::random_device rd;
  std::string raw(static_cast<size_t>(bytes), '\0');
  for (int i = 0; i < bytes; i += 4) {
    const uint32_t v = rd();
    for (int k = 0; k < 4 && i + k < bytes; ++k)
      raw[i + k] = static_cast<char>((v >> (8 * k)) & 0xff);
  }
  return absl::BytesToHexString(raw);
}

absl::Status Invalid(absl::string_view field, absl::string_view what) {
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", what));
}

// ---------------------------------------------------------------------------
// One Stream RPC. Also the session's FrameSink: kept alive by shared_ptr
// (gRPC's reference is dropped in OnDone; sessions and queued frames may
// hold theirs a little longer, and then find the stream finished).
//
// gRPC may run a reaction inline, on the thread that calls StartWrite or
// Finish, so those calls are made after mu_ is released: each state change
// computes the next operation under the lock (NextOpLocked) and runs it
// outside (RunOp).
class StreamReactor final : public grpc::ServerBidiReactor<v1::FrameIn, v1::PoseOut>,
                            public FrameSink,
                            public std::enable_shared_from_this<StreamReactor> {
 public:
  StreamReactor(HandLiftService* service, grpc::CallbackServerContext* ctx)
      : service_(service), ctx_(ctx), peer_(ctx->peer()) {
    service_->env()->metrics->StreamOpened();
    service_->RpcStarted();
  }

  // Called once, right after construction.
  void Start(std::shared_ptr<StreamReactor> self) {
    self_ = std::move(self);
    auto keep = self_;
    if (service_->draining()) {
      EndStream(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is shutting down"));
      return;
    }
    const auto& md = ctx_->client_metadata();
    auto id_it = md.find(kSessionIdKey);
    if (id_it != md.end()) {
      auto token_it = md.find(kResumeTokenKey);
      std::string id(id_it->second.data(), id_it->second.size());
      std::string token = token_it == md.end()
                              ? std::string()
                              : std::string(token_it->second.data(), token_it->second.size());
      uint64_t stream_number = 0;
      if (auto number_it = md.find(kStreamNumberKey); number_it != md.end()) {
        const absl::string_view v(number_it->second.data(), number_it->second.size());
        if (!absl::SimpleAtoi(v, &stream_number)) {
          EndStream(ToGrpcStatus(Invalid(
              kStreamNumberKey, absl::StrCat("metadata must be an unsigned integer, got '", v, "'"))));
          return;
        }
      }
      if (absl::Status s =
              AttachTo(absl::StrCat("metadata '", kSessionIdKey, "'"), id, token, stream_number);
          !s.ok()) {
        EndStream(ToGrpcStatus(s));
        return;
      }
    }
    ArmRead();
  }

  // --- gRPC reactions -------------------------------------------------------

  void OnReadDone(bool ok) override {
    auto keep = shared_from_this();
    if (!ok) {
      // Client half-closed (or the call broke): answer what is in flight,
      // then finish.
      Op op;
      {
        absl::MutexLock lock(&mu_);
        reads_done_ = true;
        op = NextOpLocked();
      }
      RunOp(op);
      return;
    }
    const int64_t receive_ns = WallClockNanos();
    const bool behind = std::chrono::steady_clock::now() - read_armed_ < kBehindWithin;
    std::shared_ptr<Session> session = current_session();
    if (request_.has_attach()) {
      if (!session) {
        absl::Status s =
            AttachTo("attach.session_id", request_.attach().session_id(),
                     request_.attach().resume_token(), request_.attach().stream_number());
        if (!s.ok()) {
          EndStream(ToGrpcStatus(s));
          return;
        }
        session = current_session();
      } else if (request_.attach().session_id() != session->id()) {
        RejectFrame(session, receive_ns,
                    Invalid("attach.session_id",
                            absl::StrCat("this stream is attached to session ", session->id(),
                                         ", not ", request_.attach().session_id())));
        ArmRead();
        return;
      }
      if (request_.keypoints_size() == 0) {
        // Attach-only message: acknowledged, nothing to lift.
        v1::PoseOut ack;
        ack.set_seq(request_.seq());
        ack.set_capture_time_ns(request_.capture_time_ns());
        ack.set_server_receive_time_ns(receive_ns);
        session->FillReplyState(&ack);
        ack.set_server_send_time_ns(WallClockNanos());
        AddOutstanding();
        Send(std::move(ack));
        ArmRead();
        return;
      }
    }
    if (!session) {
      EndStream(
          grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                       absl::StrCat("no session: send metadata '", kSessionIdKey, "' and '",
                                    kResumeTokenKey, "', or set attach in the first FrameIn")));
      return;
    }
    absl::StatusOr<Keypoints2D> keypoints = KeypointsFromProto(request_);
    if (!keypoints.ok()) {
      RejectFrame(session, receive_ns, keypoints.status());
    } else {
      IncomingFrame frame;
      frame.seq = request_.seq();
      frame.capture_time_ns = request_.capture_time_ns();
      frame.receive_time_ns = receive_ns;
      frame.keypoints = *std::move(keypoints);
      AddOutstanding();
      if (session->Submit(keep, std::move(frame))) {
        // Lifted here, on gRPC's thread.
        if (behind) {
          // This frame was already waiting when the read was armed, so more
          // may be queued behind it: re-armed before the lift, they take
          // the session's newest-frame-wins slot instead of each being
          // lifted in turn.
          ArmRead();
          session->LiftClaimed();
        } else {
          // Re-armed after the reply: gRPC sends its flow-control update
          // for this frame (a WINDOW_UPDATE, due as soon as a read is
          // pending) in the reply's write rather than in a segment of its
          // own, which the client would have to wake up for
          // (docs/performance.md, "Session 19"). Re-arming after a reply
          // that finished the stream is safe: gRPC holds the call until this
          // reaction returns, and the read then fails.
          session->LiftClaimed();
          ArmRead();
        }
        return;
      }
    }
    ArmRead();
  }

  void OnWriteDone(bool ok) override {
    auto keep = shared_from_this();
    Op op;
    {
      absl::MutexLock lock(&mu_);
      writing_ = false;
      if (!ok) {
        broken_ = true;  // the client is gone; the cancellation follows
        queue_.clear();
      }
      op = NextOpLocked();
    }
    RunOp(op);
  }

  void OnCancel() override {
    auto keep = shared_from_this();
    Op op;
    {
      absl::MutexLock lock(&mu_);
      broken_ = true;
      queue_.clear();
      op = NextOpLocked();
    }
    RunOp(op);
  }

  void OnDone() override {
    std::shared_ptr<Session> session;
    {
      absl::MutexLock lock(&mu_);
      done_ = true;
      session = session_;
    }
    if (session) {
      session->Detach(this);
      Log(LogLevel::kDebug, "stream_done", {{"session", session->id()}, {"peer", peer_}});
    }
    service_->env()->metrics->StreamClosed();
    service_->RpcDone();
    std::shared_ptr<StreamReactor> self = std::move(self_);
    // `this` may be destroyed when `self` goes out of scope: nothing after.
  }

  // --- FrameSink ------------------------------------------------------------

  int Send(v1::PoseOut reply) override {
    int discarded = 0;
    Op op;
    {
      absl::MutexLock lock(&mu_);
      if (outstanding_ > 0) --outstanding_;
      if (!(finished_ || broken_ || done_ || finish_status_)) {
        // Bounded: a client that does not read loses its oldest replies, not
        // the server's memory.
        while (queue_.size() >= static_cast<size_t>(service_->options().max_write_queue)) {
          queue_.pop_front();
          ++discarded;
        }
        queue_.push_back(std::move(reply));
      }
      op = NextOpLocked();
    }
    RunOp(op);
    return discarded;
  }

  void Dropped() override {
    Op op;
    {
      absl::MutexLock lock(&mu_);
      if (outstanding_ > 0) --outstanding_;
      op = NextOpLocked();
    }
    RunOp(op);
  }

  void EndStream(const grpc::Status& status) override {
    Op op;
    {
      absl::MutexLock lock(&mu_);
      if (!finish_status_) finish_status_ = status;
      op = NextOpLocked();
    }
    RunOp(op);
  }

 private:
  struct Op {
    enum Kind { kNone, kWrite, kFinish } kind = kNone;
    grpc::Status status;
  };

  std::shared_ptr<Session> current_session() {
    absl::MutexLock lock(&mu_);
    return session_;
  }
  void AddOutstanding() {
    absl::MutexLock lock(&mu_);
    ++outstanding_;
  }

  // `id_field` names where the id came from (the metadata key or
  // attach.session_id), for the errors.
  absl::Status AttachTo(absl::string_view id_field, absl::string_view id, absl::string_view token,
                        uint64_t stream_number) {
    if (id.empty()) {
      // No session named: the code docs/service.md lists for that.
      return absl::FailedPreconditionError(absl::StrCat(
          id_field, ": required, got an empty session id; send the session_id OpenSession returned",
          id_field == "attach.session_id"
              ? absl::StrCat(", or metadata '", kSessionIdKey, "'")
              : std::string(", or leave the metadata out and set attach in the first FrameIn")));
    }
    // A call cancelled before we got to it (a client that gave up on it and
    // resumed on a newer stream) must not take the session from the newer
    // stream, whose attach gRPC may have dispatched first.
    if (ctx_->IsCancelled()) return absl::CancelledError("the call was cancelled before it attached");
    auto session = service_->registry()->Find(id, token);
    if (!session.ok()) return session.status();
    auto previous = (*session)->Attach(shared_from_this(), stream_number);
    if (!previous.ok()) return previous.status();
    if (*previous) {
      (*previous)->EndStream(grpc::Status(grpc::StatusCode::ABORTED,
                                          "superseded: a newer stream attached to this session"));
    }
    {
      absl::MutexLock lock(&mu_);
      session_ = *session;
    }
    Log(LogLevel::kDebug, "stream_attached", {{"session", (*session)->id()}, {"peer", peer_}});
    return absl::OkStatus();
  }

  void RejectFrame(const std::shared_ptr<Session>& session, int64_t receive_ns,
                   const absl::Status& status) {
    AddOutstanding();
    session->Reject(shared_from_this(), request_.seq(), request_.capture_time_ns(), receive_ns,
                    status);
  }

  // A read that completes this soon after it was armed found its frame
  // already waiting in gRPC: the client is ahead of the session. (A paced
  // client's next frame comes a frame period after the reply, 16.7 ms at
  // 60 Hz.)
  static constexpr std::chrono::microseconds kBehindWithin{1000};

  // Re-arms the stream's read; the time lets the next OnReadDone tell
  // whether its frame was waiting. Only the read reactions call it, one at a
  // time, as for request_.
  void ArmRead() {
    read_armed_ = std::chrono::steady_clock::now();
    StartRead(&request_);
  }

  // The next gRPC operation due, if any; marks it started.
  Op NextOpLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    Op op;
    if (finished_ || done_ || writing_) return op;
    if (!queue_.empty() && !broken_) {
      writing_ = true;
      // The last reply written gives its Pose back for the next lift.
      if (PosePool* pool = service_->env()->pose_pool; pool != nullptr && writing_msg_.has_pose()) {
        pool->Put(std::unique_ptr<v1::Pose>(writing_msg_.release_pose()));
      }
      // The message must live until OnWriteDone; queue_ may change meanwhile.
      writing_msg_ = std::move(queue_.front());
      queue_.pop_front();
      op.kind = Op::kWrite;
      return op;
    }
    if (finish_status_) {
      op.status = *finish_status_;
    } else if (broken_) {
      op.status = grpc::Status::CANCELLED;
    } else if (reads_done_ && outstanding_ == 0) {
      op.status = grpc::Status::OK;
    } else {
      return op;
    }
    finished_ = true;
    op.kind = Op::kFinish;
    return op;
  }

  void RunOp(const Op& op) {
    // writing_msg_ is not touched while writing_ is set, so it is safe to
    // read without the lock here.
    if (op.kind == Op::kWrite) {
      StartWrite(&writing_msg_);
    } else if (op.kind == Op::kFinish) {
      Finish(op.status);
    }
  }

  HandLiftService* const service_;
  grpc::CallbackServerContext* const ctx_;
  const std::string peer_;
  v1::FrameIn request_;      // only touched by the read reactions
  std::chrono::steady_clock::time_point read_armed_;  // as request_
  v1::PoseOut writing_msg_;  // the reply being written (owned by writing_)
  std::shared_ptr<StreamReactor> self_;

  absl::Mutex mu_;
  std::shared_ptr<Session> session_ ABSL_GUARDED_BY(mu_);
  std::deque<v1::PoseOut> queue_ ABSL_GUARDED_BY(mu_);  // not yet started
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  bool reads_done_ ABSL_GUARDED_BY(mu_) = false;
  bool broken_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ ABSL_GUARDED_BY(mu_) = false;
  bool done_ ABSL_GUARDED_BY(mu_) = false;
  std::optional<grpc::Status> finish_status_ ABSL_GUARDED_BY(mu_);
  // Frames handed to the session and not yet answered or dropped.
  int outstanding_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace

absl::Status ValidateUserId(absl::string_view user_id, absl::string_view field) {
  if (user_id.empty() || user_id.size() > 128) {
    return Invalid(field, absl::StrCat("must be 1-128 bytes, got ", user_id.size()));
  }
  for (size_t i = 0; i < user_id.size(); ++i) {
    const char c = user_id[i];
    if (!(absl::ascii_isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == ':' ||
          c == '@' || c == '-')) {
      return Invalid(field, absl::StrCat("character ", i, " is not one of [A-Za-z0-9._:@-]"));
    }
  }
  return absl::OkStatus();
}

HandLiftService::HandLiftService(const SessionEnv* env, WorkerPool* control_pool,
                                 SessionRegistry* registry, ServiceOptions options)
    : env_(env), control_pool_(control_pool), registry_(registry), options_(options) {}

grpc::ServerUnaryReactor* HandLiftService::RunUnary(grpc::CallbackServerContext* ctx,
                                                    const char* method,
                                                    absl::AnyInvocable<absl::Status() &&> work) {
  return PostUnary(
      ctx, [this, method, work = std::move(work)](grpc::ServerUnaryReactor* reactor) mutable {
        FinishUnary(reactor, method, std::move(work)());
      });
}

grpc::ServerUnaryReactor* HandLiftService::PostUnary(
    grpc::CallbackServerContext* ctx, absl::AnyInvocable<void(grpc::ServerUnaryReactor*) &&> work) {
  grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
  RpcStarted();
  auto task = [reactor, work = std::move(work)]() mutable { std::move(work)(reactor); };
  if (!control_pool_->Post(std::move(task))) {
    reactor->Finish(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is shutting down"));
    RpcDone();
  }
  return reactor;
}

void HandLiftService::FinishUnary(grpc::ServerUnaryReactor* reactor, const char* method,
                                  const absl::Status& s) {
  if (!s.ok()) {
    env_->metrics->RpcError(method, s.code());
    Log(s.code() == absl::StatusCode::kInternal ? LogLevel::kError : LogLevel::kInfo, "rpc_error",
        {{"method", method}, {"status", s.ToString()}});
  }
  reactor->Finish(ToGrpcStatus(s));
  RpcDone();
}

void HandLiftService::RpcStarted() {
  absl::MutexLock lock(&rpc_mu_);
  ++active_rpcs_;
}

void HandLiftService::RpcDone() {
  absl::MutexLock lock(&rpc_mu_);
  --active_rpcs_;
}

bool HandLiftService::WaitForRpcs(absl::Time deadline) {
  absl::MutexLock lock(&rpc_mu_);
  auto none = [this]() ABSL_SHARED_LOCKS_REQUIRED(rpc_mu_) { return active_rpcs_ == 0; };
  return rpc_mu_.AwaitWithDeadline(absl::Condition(&none), deadline);
}

absl::Status HandLiftService::DoOpenSession(const v1::OpenSessionRequest& req,
                                            v1::OpenSessionResponse* resp) {
  if (draining()) return absl::UnavailableError("server is shutting down");
  if (options_.test_open_delay > absl::ZeroDuration()) absl::SleepFor(options_.test_open_delay);
  if (!req.has_camera()) return Invalid("camera", "required");
  auto camera = CameraFromProto(req.camera(), "camera");
  if (!camera.ok()) return camera.status();
  auto handedness = HandednessFromProto(req.handedness(), "handedness");
  if (!handedness.ok()) return handedness.status();
  if (auto s = CheckLayout(req.layout(), "layout"); !s.ok()) return s;
  if (!req.user_id().empty()) {
    if (auto s = ValidateUserId(req.user_id(), "user_id"); !s.ok()) return s;
  }
  const v1::CalibrationSettings& cal = req.calibration();
  if (!v1::CalibrationMode_IsValid(cal.mode())) {
    return Invalid("calibration.mode", absl::StrCat("unknown value ", cal.mode()));
  }
  constexpr uint32_t kMaxCalibrationFrames = 100000;
  if (cal.frames() > kMaxCalibrationFrames) {
    return Invalid("calibration.frames", absl::StrCat("must be <= ", kMaxCalibrationFrames));
  }
  if (!std::isfinite(cal.duration_s()) || cal.duration_s() < 0 || cal.duration_s() > 3600) {
    return Invalid("calibration.duration_s",
                   absl::StrCat("must be in [0, 3600] s, got ", cal.duration_s()));
  }
  const double kappa = cal.known_kappa_index_m();
  if (!std::isfinite(kappa) || kappa < 0) {
    return Invalid("calibration.known_kappa_index_m",
                   absl::StrCat("must be >= 0 metres, got ", kappa));
  }
  if (kappa > 0.3) {
    return Invalid("calibration.known_kappa_index_m",
                   absl::StrCat(kappa,
                                " m is not a wrist->index MCP length; the wire is in metres "
                                "(did you send millimetres?)"));
  }
  if (kappa > 0 && kappa < 0.01) {
    return Invalid("calibration.known_kappa_index_m",
                   absl::StrCat(kappa,
                                " m is too short for a wrist->index MCP length; must be 0 "
                                "(unknown) or within [0.01, 0.3] m"));
  }

  // The start profile: explicit > stored > default.
  std::shared_ptr<const HandProfile> profile;
  v1::ProfileSource source = v1::PROFILE_SOURCE_DEFAULT;
  if (req.has_profile()) {
    auto p = ProfileFromProto(req.profile(), *handedness, "profile");
    if (!p.ok()) return p.status();
    if (p->handedness != *handedness) {
      return Invalid("profile.handedness", "does not match the session's handedness");
    }
    profile = std::make_shared<const HandProfile>(*std::move(p));
    source = v1::PROFILE_SOURCE_EXPLICIT;
  } else if (!req.user_id().empty() && !options_.echo) {
    auto stored = env_->store->Get(req.user_id());
    if (stored.ok()) {
      HandProfile p = stored->profile;
      p.handedness = *handedness;  // one profile per user; the model mirrors
      profile = std::make_shared<const HandProfile>(std::move(p));
      source = v1::PROFILE_SOURCE_STORED;
    } else if (!absl::IsNotFound(stored.status())) {
      // Fail soft: a broken store, or a stored profile the server cannot use,
      // must not stop a user from tracking. (AUTO then calibrates, and the
      // calibrated profile replaces the unusable one.)
      env_->metrics->StoreError("get");
      Log(LogLevel::kError, "profile_store_get_failed",
          {{"user", req.user_id()}, {"error", stored.status().ToString()}});
    }
  }
  if (!profile)
    profile = std::make_shared<const HandProfile>(HandProfile::DefaultAdult(*handedness));

  bool calibrate = false;
  switch (cal.mode()) {
    case v1::CALIBRATION_MODE_OFF:
      calibrate = false;
      break;
    case v1::CALIBRATION_MODE_FORCE:
      calibrate = true;
      break;
    default:
      calibrate = source == v1::PROFILE_SOURCE_DEFAULT;
      break;
  }
  if (options_.echo) calibrate = false;

  if (auto s = registry_->Reserve(); !s.ok()) return s;
  SessionParams params;
  params.id = RandomHex(12);
  params.resume_token = RandomHex(24);
  params.user_id = req.user_id();
  params.camera = *camera;
  params.handedness = *handedness;
  params.start_profile = profile;
  params.profile_source = source;
  params.echo = options_.echo;
  params.calibration_frames =
      cal.frames() > 0 ? static_cast<int>(cal.frames()) : options_.default_calibration_frames;
  params.calibration_duration_s = cal.duration_s();
  if (calibrate) {
    CalibratorOptions copts = options_.calibrator;
    copts.known_kappa_index_m = kappa;
    auto calibrator = Calibrator::Create(*camera, *handedness, *profile, copts);
    if (!calibrator.ok()) {
      registry_->Release();
      // The one option of the calibrator's that the request sets is named
      // by its wire path.
      const absl::Status& s = calibrator.status();
      if (absl::StartsWith(s.message(), "known_kappa_index_m")) {
        return absl::Status(s.code(), absl::StrCat("calibration.", s.message()));
      }
      return s;
    }
    params.calibrator = *std::move(calibrator);
  }
  // Builds (or fetches the cached) lookup tables: on the control pool.
  auto lifter = Lifter::Create(profile, env_->lift_options);
  if (!lifter.ok()) {
    registry_->Release();
    return source == v1::PROFILE_SOURCE_EXPLICIT ? Invalid("profile", lifter.status().message())
                                                 : lifter.status();
  }
  const int window_frames = params.calibration_duration_s > 0 ? 0 : params.calibration_frames;
  const std::string token = params.resume_token;
  auto session = std::make_shared<Session>(env_, std::move(params), *std::move(lifter));
  registry_->Insert(session);
  if (draining()) {
    // A drain that began while the tables were built has closed the
    // sessions it found (or will, if it has not swept this one's shard
    // yet): this one must not outlive it, nor be handed out.
    registry_
        ->Remove(session->id(), token,
                 grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down"), "shutdown")
        .IgnoreError();
    return absl::UnavailableError(
        "server is shutting down (the drain began while this session was being opened)");
  }

  resp->set_session_id(session->id());
  // The token is only ever handed out here.
  resp->set_resume_token(token);
  ProfileToProto(*profile, resp->mutable_profile());
  resp->set_profile_source(source);
  resp->set_calibration_state(calibrate ? v1::CALIBRATION_STATE_CALIBRATING
                                        : v1::CALIBRATION_STATE_TRACKING);
  resp->set_calibration_frames(calibrate ? static_cast<uint32_t>(window_frames) : 0);
  resp->set_idle_timeout_ms(absl::ToInt64Milliseconds(registry_->idle_timeout()));
  Log(LogLevel::kInfo, "session_open",
      {{"session", session->id()},
       {"user", req.user_id()},
       {"hand", std::string(HandednessName(*handedness))},
       {"profile_source", v1::ProfileSource_Name(source)},
       {"calibrating", calibrate}});
  return absl::OkStatus();
}

grpc::ServerUnaryReactor* HandLiftService::OpenSession(grpc::CallbackServerContext* ctx,
                                                       const v1::OpenSessionRequest* req,
                                                       v1::OpenSessionResponse* resp) {
  return RunUnary(ctx, "OpenSession", [this, req, resp] { return DoOpenSession(*req, resp); });
}

struct HandLiftService::PendingClose {
  PendingClose(grpc::ServerUnaryReactor* reactor, v1::CloseSessionResponse* resp,
               std::shared_ptr<Session> session)
      : reactor(reactor), resp(resp), session(std::move(session)) {}

  grpc::ServerUnaryReactor* const reactor;
  v1::CloseSessionResponse* const resp;
  absl::Mutex mu;
  // Until answered; then the session's own callback (if it is still
  // registered) no longer keeps the session alive through this.
  std::shared_ptr<Session> session ABSL_GUARDED_BY(mu);
  Timer::Id deadline_timer ABSL_GUARDED_BY(mu) = 0;
};

grpc::ServerUnaryReactor* HandLiftService::CloseSession(grpc::CallbackServerContext* ctx,
                                                        const v1::CloseSessionRequest* req,
                                                        v1::CloseSessionResponse* resp) {
  return PostUnary(ctx, [this, ctx, req, resp](grpc::ServerUnaryReactor* reactor) {
    if (req->session_id().empty()) {
      return FinishUnary(reactor, "CloseSession", Invalid("session_id", "required"));
    }
    auto session =
        registry_->Remove(req->session_id(), req->resume_token(), grpc::Status::OK, "closed");
    if (!session.ok()) return FinishUnary(reactor, "CloseSession", session.status());
    // A calibration whose window had closed is solved and stored before the
    // reply (the proto's promise), within a bound. Never past the client's
    // deadline, so that the client still learns that its session is closed.
    absl::Time deadline = absl::Now() + options_.close_calibration_wait;
    if (const auto client = ctx->deadline();
        client != std::chrono::system_clock::time_point::max()) {
      deadline = std::min(deadline, absl::FromChrono(client) - absl::Milliseconds(100));
    }
    auto close = std::make_shared<PendingClose>(reactor, resp, *session);
    const Timer::Id timer =
        close_timer_.Schedule(deadline, [this, close] { AnswerClose(close, /*settled=*/false); });
    bool answered;
    {
      absl::MutexLock lock(&close->mu);
      answered = close->session == nullptr;
      close->deadline_timer = timer;
    }
    if (answered) {
      close_timer_.Cancel(timer);
      return;
    }
    (*session)->NotifyWhenSettled([this, close] { AnswerClose(close, /*settled=*/true); });
  });
}

void HandLiftService::AnswerClose(const std::shared_ptr<PendingClose>& close, bool settled) {
  std::shared_ptr<Session> session;
  Timer::Id timer;
  {
    absl::MutexLock lock(&close->mu);
    if (close->session == nullptr) return;
    session = std::move(close->session);  // leaves it null: answered
    timer = close->deadline_timer;
  }
  // (The timer's callback holds `close`; from the timer's own thread this
  // is a no-op.)
  if (settled && timer != 0) close_timer_.Cancel(timer);
  v1::SessionInfo* info = close->resp->mutable_final_info();
  *info = session->Info();
  const bool pending = !settled && info->calibration_state() == v1::CALIBRATION_STATE_CALIBRATING;
  if (pending) {
    info->set_calibration_message(absl::StrCat(
        "calibration still solving when the session closed (CloseSession waits at most ",
        absl::FormatDuration(options_.close_calibration_wait),
        ", and not past the call's deadline); it finishes in the background",
        info->user_id().empty()
            ? std::string(" (an anonymous session: nothing is stored)")
            : absl::StrCat(" and stores its profile for user '", info->user_id(), "'")));
  }
  Log(LogLevel::kInfo, "session_close",
      {{"session", info->session_id()},
       {"frames", info->frames_received()},
       {"dropped", info->frames_dropped()},
       {"calibration_pending", pending}});
  FinishUnary(close->reactor, "CloseSession", absl::OkStatus());
}

grpc::ServerUnaryReactor* HandLiftService::GetSession(grpc::CallbackServerContext* ctx,
                                                      const v1::GetSessionRequest* req,
                                                      v1::SessionInfo* resp) {
  // Cheap and non-blocking: answered on the gRPC thread.
  grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
  absl::Status s;
  if (req->session_id().empty()) {
    s = Invalid("session_id", "required");
  } else {
    auto session = registry_->Find(req->session_id(), req->resume_token());
    if (session.ok()) {
      *resp = (*session)->Info();
    } else {
      s = session.status();
    }
  }
  if (!s.ok()) env_->metrics->RpcError("GetSession", s.code());
  reactor->Finish(ToGrpcStatus(s));
  return reactor;
}

grpc::ServerBidiReactor<v1::FrameIn, v1::PoseOut>* HandLiftService::Stream(
    grpc::CallbackServerContext* ctx) {
  auto reactor = std::make_shared<StreamReactor>(this, ctx);
  StreamReactor* raw = reactor.get();
  raw->Start(std::move(reactor));
  return raw;
}

absl::Status HandLiftService::DoLift(const v1::LiftRequest& req, v1::LiftResponse* resp) {
  if (!req.has_camera()) return Invalid("camera", "required");
  auto camera = CameraFromProto(req.camera(), "camera");
  if (!camera.ok()) return camera.status();
  auto handedness = HandednessFromProto(req.handedness(), "handedness");
  if (!handedness.ok()) return handedness.status();
  if (auto s = CheckLayout(req.layout(), "layout"); !s.ok()) return s;
  std::shared_ptr<const HandProfile> profile;
  v1::ProfileSource source = v1::PROFILE_SOURCE_DEFAULT;
  if (req.has_profile()) {
    auto p = ProfileFromProto(req.profile(), *handedness, "profile");
    if (!p.ok()) return p.status();
    if (p->handedness != *handedness) {
      return Invalid("profile.handedness", "does not match the request's handedness");
    }
    profile = std::make_shared<const HandProfile>(*std::move(p));
    source = v1::PROFILE_SOURCE_EXPLICIT;
  } else if (!req.user_id().empty()) {
    if (auto s = ValidateUserId(req.user_id(), "user_id"); !s.ok()) return s;
    auto stored = env_->store->Get(req.user_id());
    if (!stored.ok()) return stored.status();
    HandProfile p = stored->profile;
    p.handedness = *handedness;
    profile = std::make_shared<const HandProfile>(std::move(p));
    source = v1::PROFILE_SOURCE_STORED;
  } else {
    profile = std::make_shared<const HandProfile>(HandProfile::DefaultAdult(*handedness));
  }
  for (int i = 0; i < req.frames_size(); ++i) {
    if (req.frames(i).has_attach()) {
      return Invalid(absl::StrCat("frames[", i, "].attach"), "must be unset in a batch lift");
    }
  }
  auto lifter = Lifter::Create(profile, env_->lift_options);
  if (!lifter.ok()) return lifter.status();
  SequenceLifter sequence(*lifter);
  resp->mutable_poses()->Reserve(req.frames_size());
  for (const v1::FrameIn& frame : req.frames()) {
    v1::PoseOut* out = resp->add_poses();
    out->set_seq(frame.seq());
    out->set_capture_time_ns(frame.capture_time_ns());
    out->set_server_receive_time_ns(WallClockNanos());
    out->set_calibration_state(v1::CALIBRATION_STATE_TRACKING);
    out->set_calibration_progress(1.0f);
    out->set_profile_source(source);
    auto keypoints = KeypointsFromProto(frame);
    if (!keypoints.ok()) {
      ToFrameStatus(keypoints.status(), out->mutable_status());
      if (req.sequence()) sequence.Reset();
      continue;
    }
    const absl::Time t0 = absl::Now();
    absl::StatusOr<LiftResult> result =
        req.sequence() ? sequence.Lift(*keypoints, *camera) : lifter->Lift(*keypoints, *camera);
    out->set_lift_time_us(static_cast<uint32_t>(absl::ToInt64Microseconds(absl::Now() - t0)));
    if (result.ok()) {
      LiftResultToProto(*result, out->mutable_pose());
    } else {
      ToFrameStatus(result.status(), out->mutable_status());
      if (req.sequence()) sequence.Reset();
    }
    out->set_server_send_time_ns(WallClockNanos());
  }
  return absl::OkStatus();
}

grpc::ServerUnaryReactor* HandLiftService::Lift(grpc::CallbackServerContext* ctx,
                                                const v1::LiftRequest* req,
                                                v1::LiftResponse* resp) {
  return RunUnary(ctx, "Lift", [this, req, resp] { return DoLift(*req, resp); });
}

grpc::ServerUnaryReactor* HandLiftService::GetProfile(grpc::CallbackServerContext* ctx,
                                                      const v1::GetProfileRequest* req,
                                                      v1::GetProfileResponse* resp) {
  return RunUnary(ctx, "GetProfile", [this, req, resp]() -> absl::Status {
    if (auto s = ValidateUserId(req->user_id(), "user_id"); !s.ok()) return s;
    auto stored = env_->store->Get(req->user_id());
    if (!stored.ok()) {
      if (!absl::IsNotFound(stored.status())) env_->metrics->StoreError("get");
      return stored.status();
    }
    ProfileToProto(stored->profile, resp->mutable_profile());
    resp->set_updated_time_ns(stored->updated_time_ns);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* HandLiftService::PutProfile(grpc::CallbackServerContext* ctx,
                                                      const v1::PutProfileRequest* req,
                                                      v1::PutProfileResponse*) {
  return RunUnary(ctx, "PutProfile", [this, req]() -> absl::Status {
    if (auto s = ValidateUserId(req->user_id(), "user_id"); !s.ok()) return s;
    if (!req->has_profile()) return Invalid("profile", "required");
    auto profile = ProfileFromProto(req->profile(), Handedness::kRight, "profile");
    if (!profile.ok()) return profile.status();
    if (absl::Status s = env_->store->Put(req->user_id(), *profile); !s.ok()) {
      env_->metrics->StoreError("put");
      return s;
    }
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* HandLiftService::DeleteProfile(grpc::CallbackServerContext* ctx,
                                                         const v1::DeleteProfileRequest* req,
                                                         v1::DeleteProfileResponse* resp) {
  return RunUnary(ctx, "DeleteProfile", [this, req, resp]() -> absl::Status {
    if (auto s = ValidateUserId(req->user_id(), "user_id"); !s.ok()) return s;
    // Counted, so that a calibration running for this user (in an open
    // session or a closed one) does not store its profile again after it.
    auto existed = env_->profile_deletes->Delete(env_->store, req->user_id());
    if (!existed.ok()) {
      env_->metrics->StoreError("delete");
      return existed.status();
    }
    resp->set_existed(*existed);
    return absl::OkStatus();
  });
}

}  // namespace handlift::server
