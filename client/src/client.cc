// Client and Session. A session runs one supervisor thread that owns the
// stream: it attaches (a FrameIn carrying only `attach`), writes frames taken
// from the newest-frame-wins slot, and on a broken stream waits out the
// backoff and attaches again with the resume token. Each stream attempt has a
// reader thread that turns PoseOuts into Poses. Send() only touches the
// slot, so the app's thread never waits on the network.
#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <random>
#include <thread>
#include <utility>

#include <grpcpp/grpcpp.h>

#include "backoff.h"
#include "convert.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "handlift/client/client.h"
#include "handlift/v1/handlift.grpc.pb.h"
#include "latest_slot.h"
#include "rtt_stats.h"

namespace handlift::client {
namespace {

namespace v1 = ::handlift::v1;
using SteadyClock = std::chrono::steady_clock;

// Replies to frames the server dropped never come; keep the RTT bookkeeping
// bounded even against a server that stops answering.
constexpr size_t kMaxInflight = 4096;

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

  ~SessionImpl() override { Close(); }

  void Start() {
    supervisor_ = std::thread([this] { Supervise(); });
  }

  uint64_t Send(const Frame& frame) override {
    if (stopped_.load(std::memory_order_acquire)) return 0;
    internal::Pending p;
    internal::FrameToProto(frame, &p.msg);
    p.sent = SteadyClock::now();
    // Sequence numbers must reach the slot in order, even from two threads.
    std::lock_guard<std::mutex> lock(send_mu_);
    const uint64_t seq = next_seq_++;
    p.msg.set_seq(seq);
    p.seq = seq;
    slot_.Put(std::move(p));
    frames_sent_.fetch_add(1, std::memory_order_relaxed);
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
    s.frames_sent = frames_sent_.load(std::memory_order_relaxed);
    s.frames_dropped_local = slot_.drops();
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
    {
      std::unique_lock<std::mutex> lock(mu_);
      if (std::this_thread::get_id() == reader_thread_) {
        return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                            "Session::Close() called from the on_pose callback");
      }
      if (close_started_) {
        cv_.wait(lock, [this] { return close_done_; });
        return close_status_;
      }
      close_started_ = true;
      closing_ = true;
    }
    stopped_.store(true, std::memory_order_release);
    cv_.notify_all();
    slot_.Interrupt();
    if (supervisor_.joinable()) {
      // The supervisor drains within close_timeout on its own; a Write()
      // stuck on flow control is cut off here.
      std::unique_lock<std::mutex> lock(mu_);
      const auto limit = std::chrono::system_clock::now() + options_.close_timeout +
                         std::chrono::milliseconds(500);
      if (!cv_.wait_until(lock, limit, [this] { return supervisor_done_; }) && stream_ctx_) {
        stream_ctx_->TryCancel();
      }
    }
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
      grpc::ClientContext ctx;
      SetDeadline(&ctx, conn_->options.rpc_timeout);
      v1::CloseSessionRequest req;
      req.set_session_id(id);
      req.set_resume_token(token);
      v1::CloseSessionResponse resp;
      status = conn_->stub->CloseSession(&ctx, req, &resp);
      // Already gone at the server (idle expiry) is what Close() wanted.
      if (status.error_code() == grpc::StatusCode::NOT_FOUND) status = grpc::Status::OK;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      state_ = SessionState::kClosed;
      close_status_ = status;
      close_done_ = true;
    }
    cv_.notify_all();
    return status;
  }

 private:
  using Stream = grpc::ClientReaderWriter<v1::FrameIn, v1::PoseOut>;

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
          std::lock_guard<std::mutex> lock(mu_);
          last_error_ = s;
          // Reopen failures are retried like stream failures; a fatal one
          // (e.g. INVALID_ARGUMENT) cannot get better.
          if (Classify(s) == Verdict::kFatal) {
            session_lost_ = true;
            state_ = SessionState::kFailed;
            stopped_.store(true, std::memory_order_release);
            break;
          }
        }
      }
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      supervisor_done_ = true;
    }
    cv_.notify_all();
  }

  void Fail(const grpc::Status& status, bool session_lost) {
    stopped_.store(true, std::memory_order_release);
    {
      std::lock_guard<std::mutex> lock(mu_);
      last_error_ = status;
      session_lost_ = session_lost;
      if (state_ != SessionState::kClosed) state_ = SessionState::kFailed;
    }
    cv_.notify_all();
  }

  // False if Close() interrupted the wait.
  bool SleepUnlessClosing(std::chrono::nanoseconds delay) {
    std::unique_lock<std::mutex> lock(mu_);
    return !cv_.wait_for(lock, delay, [this] { return closing_; });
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

  // One stream: attach, write frames until it breaks or Close(), drain.
  grpc::Status RunStream(int attempt) {
    auto ctx = std::make_unique<grpc::ClientContext>();
    v1::FrameIn attach;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (closing_) return grpc::Status::CANCELLED;
      stream_ctx_ = ctx.get();
      attach.mutable_attach()->set_session_id(session_id_);
      attach.mutable_attach()->set_resume_token(resume_token_);
      // Numbered, so that if this stream's predecessor's attach reaches the
      // server after this one, the server keeps this one.
      attach.mutable_attach()->set_stream_number(++streams_started_);
      inflight_.clear();  // the old stream's answers are lost with it
      if (state_ != SessionState::kClosed) {
        state_ = attempt == 0 ? SessionState::kConnecting : SessionState::kReconnecting;
      }
    }
    // seq 0 marks the attach acknowledgement: frames start at 1.
    attach.set_seq(0);
    std::unique_ptr<Stream> stream = conn_->stub->Stream(ctx.get());

    bool reader_done = false;  // guarded by mu_
    // The reader runs even if the attach cannot be written: it drains the
    // dead call so that Finish() reports why it died.
    std::thread reader([this, &stream, &reader_done] {
      {
        std::lock_guard<std::mutex> lock(mu_);
        reader_thread_ = std::this_thread::get_id();
      }
      ReadLoop(stream.get());
      {
        std::lock_guard<std::mutex> lock(mu_);
        reader_thread_ = std::thread::id();
        reader_done = true;
      }
      cv_.notify_all();
      slot_.Interrupt();  // wake the writer: this stream is over
    });
    if (stream->Write(attach)) WriteLoop(stream.get());

    bool closing, done;
    {
      std::lock_guard<std::mutex> lock(mu_);
      closing = closing_;
      done = reader_done;
    }
    if (closing && !done) {
      // Clean close: the frame still waiting goes out, then half-close and
      // let the server answer what it has (it finishes the stream with OK).
      if (std::optional<internal::Pending> p = slot_.TryTake()) WriteFrame(stream.get(), &*p);
      stream->WritesDone();
      std::unique_lock<std::mutex> lock(mu_);
      if (!cv_.wait_for(lock, options_.close_timeout, [&] { return reader_done; })) {
        ctx->TryCancel();
      }
    }
    reader.join();
    grpc::Status status = stream->Finish();
    {
      std::lock_guard<std::mutex> lock(mu_);
      stream_ctx_ = nullptr;
    }
    // Re-arm the slot for the next stream. Close() sets closing_ before it
    // interrupts, so a Close() racing with this is seen by the caller.
    slot_.Resume();
    return status;
  }

  void WriteLoop(Stream* stream) {
    while (std::optional<internal::Pending> p = slot_.Take()) {
      if (!WriteFrame(stream, &*p)) return;
    }
  }

  bool WriteFrame(Stream* stream, internal::Pending* p) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (inflight_.size() >= kMaxInflight) inflight_.pop_front();
      inflight_.emplace_back(p->seq, p->sent);
    }
    if (!stream->Write(p->msg)) return false;
    std::lock_guard<std::mutex> lock(mu_);
    CountWrittenLocked(p->seq);
    return true;
  }

  // The server's answer to a frame can be read before the writer's Write()
  // has returned, so whichever of the two comes first counts the frame as
  // written: a caller who holds a frame's pose sees it in frames_written.
  // One writer writes in seq order, so only the newest frame can be pending.
  void CountWrittenLocked(uint64_t seq) {
    if (seq <= last_written_seq_) return;
    last_written_seq_ = seq;
    ++stats_.frames_written;
  }

  void ReadLoop(Stream* stream) {
    v1::PoseOut msg;
    while (stream->Read(&msg)) {
      const auto now = SteadyClock::now();
      if (msg.seq() == 0) {
        // The attach acknowledgement.
        bool first;
        {
          std::lock_guard<std::mutex> lock(mu_);
          attached_ = true;
          first = streams_attached_++ == 0;
          if (!first) ++stats_.reconnects;
          if (state_ != SessionState::kClosed) state_ = SessionState::kStreaming;
        }
        cv_.notify_all();
        continue;
      }
      Pose pose;
      internal::PoseFromProto(msg, &pose);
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
        CountWrittenLocked(pose.seq);
        ++stats_.poses_received;
        if (!pose.ok()) ++stats_.poses_failed;
        stats_.server_frames_dropped =
            std::max(stats_.server_frames_dropped, pose.server_frames_dropped);
      }
      Deliver(std::move(pose));
    }
  }

  void Deliver(Pose pose) {
    if (options_.on_pose) {
      // Exceptions must not unwind through gRPC's or our threads.
      try {
        options_.on_pose(pose);
      } catch (...) {
      }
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

  std::mutex send_mu_;  // orders seq assignment with Put()
  uint64_t next_seq_ = 1;
  std::atomic<uint64_t> frames_sent_{0};
  std::atomic<bool> stopped_{false};  // Send() refuses frames
  internal::LatestSlot<internal::Pending> slot_;

  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::string session_id_;
  std::string resume_token_;
  uint64_t streams_started_ = 0;
  SessionState state_ = SessionState::kConnecting;
  grpc::Status last_error_;
  bool closing_ = false;
  bool close_started_ = false, close_done_ = false;
  grpc::Status close_status_;
  bool supervisor_done_ = false;
  bool session_lost_ = false;  // the server does not know session_id_
  bool attached_ = false;      // the current stream was acknowledged
  int streams_attached_ = 0;
  grpc::ClientContext* stream_ctx_ = nullptr;
  std::thread::id reader_thread_;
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
    if (options.close_timeout.count() < 0) return Invalid("close_timeout: must be >= 0");
    v1::OpenSessionRequest req;
    if (grpc::Status s = internal::OpenRequestFromOptions(options, &req); !s.ok()) return s;
    grpc::ClientContext ctx;
    SetDeadline(&ctx, conn_->options.rpc_timeout);
    v1::OpenSessionResponse resp;
    grpc::Status s = conn_->stub->OpenSession(&ctx, req, &resp);
    if (!s.ok()) return s;
    auto impl = std::make_unique<SessionImpl>(conn_, options, std::move(req), resp);
    impl->Start();
    *session = std::move(impl);
    return grpc::Status::OK;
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
