// grpc.health.v1.Health on the completion-queue API. gRPC's default health
// service is a callback service, and registering it would bring back the
// callback threads that completion_queues.h keeps out of the server.
//
// Check answers the status set for a service name (NOT_FOUND for a name
// never set); Watch sends the current status (SERVICE_UNKNOWN for such a
// name) and then every change, until the client cancels or Shutdown().
#ifndef HANDLIFT_SERVER_HEALTH_H_
#define HANDLIFT_SERVER_HEALTH_H_

#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "server/unary_call.h"

namespace handlift::server {

class HealthService final : public grpc::health::v1::Health::AsyncService {
 public:
  using ServingStatus = grpc::health::v1::HealthCheckResponse::ServingStatus;

  HealthService();
  ~HealthService() override;

  // Thread-safe; every Watch of `service` is sent the new status.
  void SetStatus(const std::string& service, ServingStatus status);

  // Requests the first Check and Watch calls on each queue. Once, after
  // the server is built.
  void Serve(const std::vector<grpc::ServerCompletionQueue*>& queues);

  // Finishes every Watch (UNAVAILABLE) and stops requesting calls: before
  // grpc::Server::Shutdown(), whose graceful part would otherwise wait for
  // the watches until its deadline.
  void Shutdown();

  // Waits until no call is in progress or `deadline`; true if none is.
  bool WaitForCalls(absl::Time deadline);

 private:
  class WatchCall;
  using CheckCall =
      UnaryCall<grpc::health::v1::HealthCheckRequest, grpc::health::v1::HealthCheckResponse>;

  void RequestWatchCall(grpc::ServerCompletionQueue* cq);
  // The status Watch reports for `service`. Locked.
  ServingStatus WatchStatusLocked(const std::string& service) const
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  bool accepting() {
    absl::MutexLock lock(&mu_);
    return accepting_;
  }
  void CallStarted();
  void CallDone();

  CheckCall::Method check_;
  absl::Mutex mu_;
  std::map<std::string, ServingStatus> statuses_ ABSL_GUARDED_BY(mu_);
  // Watches being served; shared with their calls, which may outlive this
  // set briefly (their last events).
  std::set<std::shared_ptr<WatchCall>> watches_ ABSL_GUARDED_BY(mu_);
  bool accepting_ ABSL_GUARDED_BY(mu_) = true;
  int active_calls_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_HEALTH_H_
