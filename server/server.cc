#include "server/server.h"

#include <chrono>
#include <thread>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "server/convert.h"

namespace handlift::server {
namespace {

constexpr char kServiceName[] = "handlift.v1.HandLift";

std::chrono::system_clock::time_point ToChrono(absl::Time t) {
  // gRPC deadlines are system_clock time points.
  return std::chrono::system_clock::from_time_t(0) +
         std::chrono::microseconds(absl::ToUnixMicros(t));
}

}  // namespace

absl::StatusOr<std::unique_ptr<HandliftServer>> HandliftServer::Start(
    const ServerOptions& options, std::unique_ptr<ProfileStore> store) {
  if (options.max_sessions < 1) return absl::InvalidArgumentError("--max-sessions: must be >= 1");
  if (options.idle_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("--idle-timeout: must be > 0");
  }
  if (options.calibration_frames < 1) {
    return absl::InvalidArgumentError("--calibration-frames: must be >= 1");
  }
  if (options.keepalive_time < absl::Seconds(1)) {
    return absl::InvalidArgumentError("--keepalive-time: must be >= 1s");
  }
  if (options.max_message_bytes < 1024) {
    return absl::InvalidArgumentError("--max-message-bytes: must be >= 1024");
  }
  if (options.calibration_nice < 0 || options.calibration_nice > 19) {
    return absl::InvalidArgumentError("--calibration-nice: must be in 0..19");
  }
  if (options.lift_options.track_search_every < 0) {
    return absl::InvalidArgumentError("--track-search-every: must be >= 0");
  }
  SetLogLevel(options.log_level);
  std::unique_ptr<HandliftServer> server(new HandliftServer(options));
  HandliftServer& s = *server;
  s.metrics_ = std::make_unique<Metrics>();
  if (store) {
    s.store_ = std::move(store);
  } else {
    auto opened = OpenProfileStore(options.store);
    if (!opened.ok()) return opened.status();
    s.store_ = *std::move(opened);
  }
  int workers = options.workers;
  if (workers <= 0) workers = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  s.lift_pool_ = std::make_unique<WorkerPool>("lift", workers);
  s.calibration_pool_ = std::make_unique<WorkerPool>(
      "calib", std::max(1, options.calibration_workers),
      WorkerPriority{.nice_increment = options.calibration_nice,
                     .idle_policy = options.calibration_idle,
                     .idle_promote_after = options.calibration_idle_promote_after},
      [metrics = s.metrics_.get()] { metrics->CalibrationPromoted(); });
  s.control_pool_ = std::make_unique<WorkerPool>("control", std::max(1, options.control_workers));
  if (options.lift_options.defer_periodic_search) {
    // The deferred periodic searches (~36 us each, lift_bench track:0, one per session every
    // track_search_every frames) yield to frames: at nice 19 a waking frame
    // thread preempts them at once. Not SCHED_IDLE: a thread preempted
    // inside a lock the frames share (malloc's, say) waits for its share of
    // a busy CPU, and SCHED_IDLE's is a fifth of nice 19's (one 60 ms stall
    // of every read was seen under it; docs/performance.md, session 28).
    // A search that has not run by the session's next frame runs on that
    // frame.
    s.search_pool_ =
        std::make_unique<WorkerPool>("search", 1, WorkerPriority{.nice_increment = 19});
    s.env_.search_pool = s.search_pool_.get();
  }
  s.env_.lift_pool = s.lift_pool_.get();
  s.env_.calibration_pool = s.calibration_pool_.get();
  s.env_.store = s.store_.get();
  s.env_.profile_deletes = &s.profile_deletes_;
  s.env_.metrics = s.metrics_.get();
  s.env_.pose_pool = &s.pose_pool_;
  s.env_.lift_options = options.lift_options;
  s.env_.test_lift_delay = options.test_lift_delay;
  s.env_.lift_inline = options.lift_inline;
  s.env_.test_calibration_frame_delay = options.test_calibration_frame_delay;
  s.registry_ = std::make_unique<SessionRegistry>(options.max_sessions, options.idle_timeout,
                                                  s.metrics_.get());
  ServiceOptions service_options;
  service_options.default_calibration_frames = options.calibration_frames;
  service_options.max_write_queue = std::max(1, options.max_write_queue);
  service_options.echo = options.echo;
  service_options.calibrator = options.calibrator_options;
  service_options.close_calibration_wait = options.close_calibration_wait;
  service_options.test_open_delay = options.test_open_delay;
  s.service_ = std::make_unique<HandLiftService>(&s.env_, s.control_pool_.get(), s.registry_.get(),
                                                 service_options);

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.listen, grpc::InsecureServerCredentials(), &s.port_);
  builder.SetMaxReceiveMessageSize(options.max_message_bytes);
  // Keepalive finds connections that died without a FIN/RST (a phone that
  // lost its network), so their sessions become DETACHED and resumable
  // promptly. Clients may ping every 5 s or slower, even between calls.
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS,
                             static_cast<int>(absl::ToInt64Milliseconds(options.keepalive_time)));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 10000);
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS, 5000);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MAX_PING_STRIKES, 0);
  builder.RegisterService(s.service_.get());
  s.grpc_server_ = builder.BuildAndStart();
  if (!s.grpc_server_ || s.port_ == 0) {
    return absl::UnavailableError(absl::StrCat("--listen ", options.listen, ": cannot bind"));
  }
  grpc::HealthCheckServiceInterface* health = s.grpc_server_->GetHealthCheckService();
  health->SetServingStatus(true);
  health->SetServingStatus(kServiceName, true);

  if (!options.metrics_listen.empty()) {
    auto port = s.metrics_->Serve(options.metrics_listen);
    if (!port.ok()) {
      s.grpc_server_->Shutdown();
      return port.status();
    }
    s.metrics_port_ = *port;
  }
  Log(LogLevel::kInfo, "server_start",
      {{"listen", options.listen},
       {"port", s.port_},
       {"metrics_port", s.metrics_port_},
       {"store", s.store_->Describe()},
       {"workers", workers},
       {"echo", options.echo},
       {"max_sessions", options.max_sessions},
       {"idle_timeout_s", absl::ToDoubleSeconds(options.idle_timeout)}});
  return server;
}

HandliftServer::~HandliftServer() { Shutdown(options_.drain_timeout); }

void HandliftServer::Shutdown(absl::Duration deadline_in) {
  {
    absl::MutexLock lock(&shutdown_mu_);
    if (shutdown_started_) {
      shutdown_mu_.Await(absl::Condition(&shutdown_done_));
      return;
    }
    shutdown_started_ = true;
  }
  const absl::Time t0 = absl::Now();
  const absl::Time deadline = t0 + deadline_in;
  Log(LogLevel::kInfo, "drain_start",
      {{"sessions", registry_ ? registry_->size() : 0},
       {"deadline_s", absl::ToDoubleSeconds(deadline_in)}});
  if (grpc_server_) {
    grpc::HealthCheckServiceInterface* health = grpc_server_->GetHealthCheckService();
    health->SetServingStatus(false);
    health->SetServingStatus(kServiceName, false);
  }
  if (service_) service_->SetDraining();
  int idle = 0, busy = 0;
  if (registry_) {
    auto sessions = registry_->All();
    for (auto& session : sessions) session->BeginDrain();
    for (auto& session : sessions) (session->WaitIdle(deadline) ? idle : busy)++;
    registry_->CloseAll(grpc::Status(grpc::StatusCode::UNAVAILABLE,
                                     "server shutting down; open a new session elsewhere"),
                        "shutdown");
  }
  Log(LogLevel::kDebug, "drain_sessions_done",
      {{"seconds", absl::ToDoubleSeconds(absl::Now() - t0)}});
  // Streams finish once their queued replies are written; unary RPCs
  // already queued complete.
  const bool rpcs_done = service_ ? service_->WaitForRpcs(deadline) : true;
  // A CloseSession still waiting for a calibration is answered now.
  if (service_) service_->StopWaitingCloses();
  if (grpc_server_) {
    // Every RPC of ours is over (or the deadline passed): gRPC's shutdown
    // only has idle connections left, whose graceful GOAWAY would wait for
    // the client to poll (an idle C++ client polls every ~5 s). A short grace
    // for RPCs that raced the drain, then gRPC cancels what is left.
    const absl::Time grpc_deadline =
        rpcs_done ? std::min(deadline, absl::Now() + absl::Milliseconds(200)) : absl::Now();
    grpc_server_->Shutdown(ToChrono(grpc_deadline));
    grpc_server_->Wait();
  }
  Log(LogLevel::kDebug, "drain_grpc_done", {{"seconds", absl::ToDoubleSeconds(absl::Now() - t0)}});
  if (control_pool_) control_pool_->Shutdown();
  if (lift_pool_) lift_pool_->Shutdown();
  if (calibration_pool_) calibration_pool_->Shutdown();
  if (search_pool_) search_pool_->Shutdown();
  absl::Status flushed = store_ ? store_->Flush() : absl::OkStatus();
  Log(LogLevel::kDebug, "drain_store_flushed",
      {{"seconds", absl::ToDoubleSeconds(absl::Now() - t0)}});
  if (metrics_) metrics_->StopServing();
  Log(flushed.ok() ? LogLevel::kInfo : LogLevel::kError, "drain_done",
      {{"seconds", absl::ToDoubleSeconds(absl::Now() - t0)},
       {"sessions_idle", idle},
       {"sessions_busy_at_deadline", busy},
       {"store_flush", flushed.ToString()}});
  absl::MutexLock lock(&shutdown_mu_);
  shutdown_done_ = true;
}

void HandliftServer::Wait() {
  absl::MutexLock lock(&shutdown_mu_);
  shutdown_mu_.Await(absl::Condition(&shutdown_done_));
}

}  // namespace handlift::server
