// The handlift.v1.HandLift service on gRPC's callback API: a thin adapter
// that validates requests, converts them (convert.h) and hands them to the
// session registry, sessions and the profile store.
//
// Threads: stream reactions run on gRPC's callback threads and only parse
// and queue; lifting runs on the lift pool. Unary RPCs that may block (the
// store, building lookup tables, batch lifts) run on the control pool.
#ifndef HANDLIFT_SERVER_SERVICE_H_
#define HANDLIFT_SERVER_SERVICE_H_

#include <atomic>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "handlift/v1/handlift.grpc.pb.h"
#include "server/session.h"
#include "server/session_registry.h"
#include "server/timer.h"

namespace handlift::server {

struct ServiceOptions {
  int default_calibration_frames = 120;  // ~2 s at 60 Hz
  int max_write_queue = 32;              // replies queued per stream before the oldest go
  bool echo = false;
  CalibratorOptions calibrator;  // known_kappa_index_m comes per session
  // CloseSession waits at most this long (and never past the client's
  // deadline) for a calibration whose window had closed to be solved and
  // stored, so that its final_info and the store show the result. The wait
  // holds no thread: the reply is sent by whichever comes first, the
  // session settling or a timer.
  absl::Duration close_calibration_wait = absl::Seconds(5);
  // Tests only: OpenSession sleeps this long after its drain check, as a
  // slow table build would.
  absl::Duration test_open_delay = absl::ZeroDuration();
};

class HandLiftService final : public v1::HandLift::CallbackService {
 public:
  // `env` pools must include a control pool; everything outlives the
  // service.
  HandLiftService(const SessionEnv* env, WorkerPool* control_pool, SessionRegistry* registry,
                  ServiceOptions options);

  // New sessions and streams are refused with UNAVAILABLE from now on.
  void SetDraining() { draining_.store(true); }
  bool draining() const { return draining_.load(); }

  grpc::ServerUnaryReactor* OpenSession(grpc::CallbackServerContext* ctx,
                                        const v1::OpenSessionRequest* req,
                                        v1::OpenSessionResponse* resp) override;
  grpc::ServerUnaryReactor* CloseSession(grpc::CallbackServerContext* ctx,
                                         const v1::CloseSessionRequest* req,
                                         v1::CloseSessionResponse* resp) override;
  grpc::ServerUnaryReactor* GetSession(grpc::CallbackServerContext* ctx,
                                       const v1::GetSessionRequest* req,
                                       v1::SessionInfo* resp) override;
  grpc::ServerBidiReactor<v1::FrameIn, v1::PoseOut>* Stream(
      grpc::CallbackServerContext* ctx) override;
  grpc::ServerUnaryReactor* Lift(grpc::CallbackServerContext* ctx, const v1::LiftRequest* req,
                                 v1::LiftResponse* resp) override;
  grpc::ServerUnaryReactor* GetProfile(grpc::CallbackServerContext* ctx,
                                       const v1::GetProfileRequest* req,
                                       v1::GetProfileResponse* resp) override;
  grpc::ServerUnaryReactor* PutProfile(grpc::CallbackServerContext* ctx,
                                       const v1::PutProfileRequest* req,
                                       v1::PutProfileResponse* resp) override;
  grpc::ServerUnaryReactor* DeleteProfile(grpc::CallbackServerContext* ctx,
                                          const v1::DeleteProfileRequest* req,
                                          v1::DeleteProfileResponse* resp) override;

  // The work behind the RPCs, callable without gRPC (tests, tools).
  absl::Status DoOpenSession(const v1::OpenSessionRequest& req, v1::OpenSessionResponse* resp);
  absl::Status DoLift(const v1::LiftRequest& req, v1::LiftResponse* resp);

  // Waits until no Stream or queued unary RPC is in progress, or
  // `deadline`; true if none is. With every session closed this is what a
  // drain waits for before gRPC's own shutdown.
  bool WaitForRpcs(absl::Time deadline);
  void RpcStarted();
  void RpcDone();
  // Answers every CloseSession still waiting for a calibration at once (as
  // its deadline would); later ones do not wait. For the drain, before
  // gRPC's shutdown, which waits for every call to be answered.
  void StopWaitingCloses() { close_timer_.Shutdown(); }

  SessionRegistry* registry() const { return registry_; }
  const SessionEnv* env() const { return env_; }
  const ServiceOptions& options() const { return options_; }

 private:
  // Runs `work` on the control pool and finishes the RPC with its status.
  grpc::ServerUnaryReactor* RunUnary(grpc::CallbackServerContext* ctx, const char* method,
                                     absl::AnyInvocable<absl::Status() &&> work);
  // Runs `work` on the control pool; `work` finishes the RPC (FinishUnary)
  // itself, there or later. UNAVAILABLE if the pool no longer takes work.
  grpc::ServerUnaryReactor* PostUnary(grpc::CallbackServerContext* ctx,
                                      absl::AnyInvocable<void(grpc::ServerUnaryReactor*) &&> work);
  // Counts an error, logs it, finishes the RPC and RpcDone().
  void FinishUnary(grpc::ServerUnaryReactor* reactor, const char* method, const absl::Status& s);
  // A CloseSession reply waiting for its session to settle.
  struct PendingClose;
  // Sends a pending CloseSession reply, once (later calls return): `settled`
  // if the session settled, false if the wait's deadline came first.
  void AnswerClose(const std::shared_ptr<PendingClose>& close, bool settled);

  const SessionEnv* const env_;
  WorkerPool* const control_pool_;
  SessionRegistry* const registry_;
  const ServiceOptions options_;
  std::atomic<bool> draining_{false};
  absl::Mutex rpc_mu_;
  int active_rpcs_ ABSL_GUARDED_BY(rpc_mu_) = 0;
  Timer close_timer_;  // CloseSession's waits for a calibration
};

// User ids: 1-128 bytes of [A-Za-z0-9._:@-]. InvalidArgument naming `field`.
absl::Status ValidateUserId(absl::string_view user_id, absl::string_view field);

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_SERVICE_H_
