// The handlift.v1.HandLift service on gRPC's completion-queue API: a thin
// adapter that validates requests, converts them (convert.h) and hands them
// to the session registry, sessions and the profile store.
//
// Threads: a call's events run on the thread of the queue it was requested
// on (completion_queues.h). A stream's frame is lifted there when its
// session has none in flight (SessionEnv::lift_inline), else on the lift
// pool. Unary RPCs that may block (the store, building lookup tables, batch
// lifts) run on the control pool; GetSession is answered on the queue's
// thread.
#ifndef HANDLIFT_SERVER_SERVICE_H_
#define HANDLIFT_SERVER_SERVICE_H_

#include <atomic>
#include <memory>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "handlift/v1/handlift.grpc.pb.h"
#include "server/session.h"
#include "server/session_registry.h"
#include "server/unary_call.h"

namespace handlift::server {

struct ServiceOptions {
  int default_calibration_frames = 120;  // ~2 s at 60 Hz
  int max_write_queue = 32;              // replies queued per stream before the oldest go
  bool echo = false;
  CalibratorOptions calibrator;  // known_kappa_index_m comes per session
};

class HandLiftService final : public v1::HandLift::AsyncService {
 public:
  // `env` pools must include a control pool; everything outlives the
  // service.
  HandLiftService(const SessionEnv* env, WorkerPool* control_pool, SessionRegistry* registry,
                  ServiceOptions options);

  // Requests the first call of every method on each queue. Once, after the
  // server is built.
  void Serve(const std::vector<grpc::ServerCompletionQueue*>& queues);
  // No further calls are requested: before grpc::Server::Shutdown().
  void StopAccepting() { accepting_.store(false); }
  bool accepting() const { return accepting_.load(); }
  // Requests one Stream call on `cq` (the next one when a call arrives).
  void RequestStreamCall(grpc::ServerCompletionQueue* cq);

  // New sessions and streams are refused with UNAVAILABLE from now on.
  void SetDraining() { draining_.store(true); }
  bool draining() const { return draining_.load(); }

  // The work behind the RPCs, callable without gRPC (tests, tools).
  absl::Status DoOpenSession(const v1::OpenSessionRequest& req, v1::OpenSessionResponse* resp);
  absl::Status DoCloseSession(const v1::CloseSessionRequest& req, v1::CloseSessionResponse* resp);
  absl::Status DoGetSession(const v1::GetSessionRequest& req, v1::SessionInfo* resp);
  absl::Status DoLift(const v1::LiftRequest& req, v1::LiftResponse* resp);
  absl::Status DoGetProfile(const v1::GetProfileRequest& req, v1::GetProfileResponse* resp);
  absl::Status DoPutProfile(const v1::PutProfileRequest& req, v1::PutProfileResponse* resp);
  absl::Status DoDeleteProfile(const v1::DeleteProfileRequest& req,
                               v1::DeleteProfileResponse* resp);

  // Waits until no Stream or unary RPC is in progress (a call counts from
  // its arrival until it can start no further gRPC operation), or
  // `deadline`; true if none is. With every session closed this is what a
  // drain waits for before gRPC's own shutdown, and after it what must hold
  // before the completion queues shut down.
  bool WaitForRpcs(absl::Time deadline);
  void RpcStarted();
  void RpcDone();

  SessionRegistry* registry() const { return registry_; }
  const SessionEnv* env() const { return env_; }
  const ServiceOptions& options() const { return options_; }

 private:
  template <typename Request, typename Response>
  using Method = typename UnaryCall<Request, Response>::Method;
  template <typename Request, typename Response>
  using Work = absl::Status (HandLiftService::*)(const Request&, Response*);

  // How a call of `name` is handled: `work` on the control pool (or on the
  // queue's thread if `inline_work`), then the call finished with its
  // status.
  template <typename Request, typename Response>
  void Handle(const char* name, Work<Request, Response> work, bool inline_work,
              Method<Request, Response>* method);

  Method<v1::OpenSessionRequest, v1::OpenSessionResponse> open_session_;
  Method<v1::CloseSessionRequest, v1::CloseSessionResponse> close_session_;
  Method<v1::GetSessionRequest, v1::SessionInfo> get_session_;
  Method<v1::LiftRequest, v1::LiftResponse> lift_;
  Method<v1::GetProfileRequest, v1::GetProfileResponse> get_profile_;
  Method<v1::PutProfileRequest, v1::PutProfileResponse> put_profile_;
  Method<v1::DeleteProfileRequest, v1::DeleteProfileResponse> delete_profile_;

  const SessionEnv* const env_;
  WorkerPool* const control_pool_;
  SessionRegistry* const registry_;
  const ServiceOptions options_;
  std::atomic<bool> draining_{false};
  std::atomic<bool> accepting_{true};
  absl::Mutex rpc_mu_;
  int active_rpcs_ ABSL_GUARDED_BY(rpc_mu_) = 0;
};

// User ids: 1-128 bytes of [A-Za-z0-9._:@-]. InvalidArgument naming `field`.
absl::Status ValidateUserId(absl::string_view user_id, absl::string_view field);

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_SERVICE_H_
