// A complete handlift server: the HandLift service, health, reflection,
// Prometheus /metrics, the profile store, the worker pools and the session
// registry, with a graceful drain. handlift-server's main() is a thin shell
// around this; tests run it in-process.
#ifndef HANDLIFT_SERVER_SERVER_H_
#define HANDLIFT_SERVER_SERVER_H_

#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "handlift/core/lifter.h"
#include "server/log.h"
#include "server/metrics.h"
#include "server/pose_pool.h"
#include "server/profile_store.h"
#include "server/service.h"
#include "server/session_registry.h"
#include "server/worker_pool.h"

namespace handlift::server {

struct ServerOptions {
  std::string listen = "127.0.0.1:50051";                 // host:port; port 0 picks one
  std::string metrics_listen = "127.0.0.1:9464";          // "" = no /metrics endpoint
  std::string store = "sqlite:handlift_profiles.sqlite";  // or "memory"
  int max_sessions = 1024;
  absl::Duration idle_timeout = absl::Seconds(60);
  int workers = 0;                  // lift threads; 0 = number of cores
  int calibration_workers = 1;      // low-priority threads for Solve()
  int calibration_nice = 10;        // their nice increment (0..19)
  bool calibration_idle = false;    // SCHED_IDLE instead (WorkerPriority; docs/operations.md)
  // Under calibration_idle, a solve starved this long runs at nice calibration_nice.
  absl::Duration calibration_idle_promote_after = absl::Seconds(10);
  int control_workers = 2;          // unary RPCs (store, tables, batch lifts)
  int calibration_frames = 120;     // default window: ~2 s at 60 Hz
  int max_message_bytes = 4 << 20;  // larger requests: RESOURCE_EXHAUSTED
  int max_write_queue = 32;
  absl::Duration drain_timeout = absl::Seconds(10);
  // CloseSession's bound on waiting for a calibration whose window had
  // closed (ServiceOptions::close_calibration_wait).
  absl::Duration close_calibration_wait = absl::Seconds(5);
  absl::Duration keepalive_time = absl::Seconds(30);  // server pings idle connections
  bool echo = false;                                  // answer frames without lifting (baseline)
  LogLevel log_level = LogLevel::kInfo;
  // Lift on the reactor thread when the session is idle (SessionEnv).
  bool lift_inline = true;
  absl::Duration test_lift_delay = absl::ZeroDuration();  // tests only
  absl::Duration test_calibration_frame_delay = absl::ZeroDuration();  // tests only
  absl::Duration test_open_delay =
      absl::ZeroDuration();  // tests only: OpenSession, once drain-checked
  // The core's defaults, but with the periodic search deferred to after the
  // reply (LiftOptions::defer_periodic_search, --defer-periodic-search).
  LiftOptions lift_options = [] {
    LiftOptions o;
    o.defer_periodic_search = true;
    return o;
  }();
  CalibratorOptions calibrator_options;
};

class HandliftServer {
 public:
  // Opens the store (unless `store` is given), starts the pools, binds the
  // gRPC port and /metrics. Errors name the failing option.
  static absl::StatusOr<std::unique_ptr<HandliftServer>> Start(
      const ServerOptions& options, std::unique_ptr<ProfileStore> store = nullptr);
  // Shutdown(options.drain_timeout) if not done yet.
  ~HandliftServer();

  // The bound gRPC port and /metrics port (0 if none).
  int port() const { return port_; }
  int metrics_port() const { return metrics_port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }

  // Graceful drain, bounded by `deadline` in total: health NOT_SERVING, new
  // sessions and streams refused (UNAVAILABLE), frames already received are
  // answered, running calibrations finish and store their profiles, streams
  // are finished with UNAVAILABLE, then gRPC shuts down (cancelling what is
  // left at the deadline), the pools stop and the store is flushed.
  // Thread-safe and idempotent; later callers wait for the first.
  void Shutdown(absl::Duration deadline);
  // Blocks until Shutdown() has completed.
  void Wait();

  Metrics& metrics() { return *metrics_; }
  SessionRegistry& registry() { return *registry_; }
  ProfileStore& store() { return *store_; }
  HandLiftService& service() { return *service_; }
  const ServerOptions& options() const { return options_; }

 private:
  explicit HandliftServer(const ServerOptions& options) : options_(options) {}

  const ServerOptions options_;
  std::unique_ptr<Metrics> metrics_;
  PosePool pose_pool_{1024};  // before env_ and the sessions: outlives them
  std::unique_ptr<ProfileStore> store_;
  ProfileDeleteGuard profile_deletes_;
  std::unique_ptr<WorkerPool> lift_pool_;
  std::unique_ptr<WorkerPool> calibration_pool_;
  std::unique_ptr<WorkerPool> search_pool_;  // null unless lift_options.defer_periodic_search
  std::unique_ptr<WorkerPool> control_pool_;
  SessionEnv env_;
  std::unique_ptr<SessionRegistry> registry_;
  std::unique_ptr<HandLiftService> service_;
  std::unique_ptr<grpc::Server> grpc_server_;
  int port_ = 0;
  int metrics_port_ = 0;

  absl::Mutex shutdown_mu_;
  bool shutdown_started_ ABSL_GUARDED_BY(shutdown_mu_) = false;
  bool shutdown_done_ ABSL_GUARDED_BY(shutdown_mu_) = false;
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_SERVER_H_
