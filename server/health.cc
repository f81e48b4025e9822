#include "server/health.h"

#include <optional>

namespace handlift::server {

using grpc::health::v1::HealthCheckRequest;
using grpc::health::v1::HealthCheckResponse;

// One Watch: the status when it starts, then each change. Only the newest
// status not yet written is kept, and it is read from the service when the
// write starts, so a slow reader skips stale ones instead of queueing them.
// Lock order: this call's mu_, then the service's.
class HealthService::WatchCall final : public std::enable_shared_from_this<WatchCall> {
 public:
  WatchCall(HealthService* health, grpc::ServerCompletionQueue* cq)
      : health_(health), cq_(cq), writer_(&ctx_) {}

  void Request() {
    self_ = shared_from_this();
    ctx_.AsyncNotifyWhenDone(&done_event_);
    health_->RequestWatch(&ctx_, &request_, &writer_, cq_, cq_, &requested_event_);
  }

  // The service's status for this watch may have changed. Thread-safe.
  void Changed() {
    absl::MutexLock lock(&mu_);
    dirty_ = true;
    NextOpLocked();
  }

  // Finishes the watch with `status` once a write in progress is done.
  void End(const grpc::Status& status) {
    absl::MutexLock lock(&mu_);
    if (!end_status_) end_status_ = status;
    NextOpLocked();
  }

  const std::string& service() const { return request_.service(); }

 private:
  struct Event final : CqEvent {
    Event(WatchCall* c, void (WatchCall::*f)(bool)) : call(c), on(f) {}
    void OnEvent(bool ok) override { (call->*on)(ok); }
    WatchCall* call;
    void (WatchCall::*on)(bool);
  };

  void OnRequested(bool ok) {
    if (!ok) {
      // Never started (shutdown): no other event comes.
      self_.reset();
      return;
    }
    health_->CallStarted();
    bool accepting;
    {
      absl::MutexLock lock(&health_->mu_);
      accepting = health_->accepting_;
      if (accepting) health_->watches_.insert(self_);
    }
    if (accepting) {
      health_->RequestWatchCall(cq_);
      Changed();
    } else {
      End(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is shutting down"));
    }
    std::shared_ptr<WatchCall> last;
    absl::MutexLock lock(&mu_);
    started_ = true;
    last = MaybeDoneLocked();
  }

  void OnWriteDone(bool ok) {
    std::shared_ptr<WatchCall> last;  // destroyed after the lock
    absl::MutexLock lock(&mu_);
    writing_ = false;
    if (!ok) broken_ = true;
    NextOpLocked();
    last = MaybeDoneLocked();
  }

  void OnFinishDone(bool) {
    std::shared_ptr<WatchCall> last;  // destroyed after the lock
    absl::MutexLock lock(&mu_);
    finish_done_ = true;
    last = MaybeDoneLocked();
  }

  void OnDone(bool) {
    std::shared_ptr<WatchCall> last;  // destroyed after the lock
    absl::MutexLock lock(&mu_);
    done_ = true;
    if (ctx_.IsCancelled()) broken_ = true;
    NextOpLocked();
    last = MaybeDoneLocked();
  }

  // Starts the next write or the Finish, if one is due. gRPC never runs an
  // event inline on the calling thread, so this may run under mu_.
  void NextOpLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (writing_ || finish_started_) return;
    if (dirty_ && !broken_ && !end_status_) {
      dirty_ = false;
      ServingStatus status;
      {
        absl::MutexLock lock(&health_->mu_);
        status = health_->WatchStatusLocked(request_.service());
      }
      if (last_sent_ == status) return;
      last_sent_ = status;
      message_.set_status(status);
      writing_ = true;
      writer_.Write(message_, &write_event_);
      return;
    }
    if (end_status_ || broken_) {
      finish_started_ = true;
      writer_.Finish(end_status_ ? *end_status_ : grpc::Status::CANCELLED, &finish_event_);
    }
  }

  // Once the request arrived and gRPC has handed back every event: gRPC's
  // reference, for the caller to drop after it releases mu_.
  std::shared_ptr<WatchCall> MaybeDoneLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (!started_ || !done_ || writing_ || (finish_started_ && !finish_done_) || released_) {
      return nullptr;
    }
    released_ = true;
    {
      absl::MutexLock lock(&health_->mu_);
      health_->watches_.erase(self_);
    }
    health_->CallDone();
    return std::move(self_);
  }

  HealthService* const health_;
  grpc::ServerCompletionQueue* const cq_;
  grpc::ServerContext ctx_;
  HealthCheckRequest request_;
  HealthCheckResponse message_;
  grpc::ServerAsyncWriter<HealthCheckResponse> writer_;
  Event requested_event_{this, &WatchCall::OnRequested};
  Event write_event_{this, &WatchCall::OnWriteDone};
  Event finish_event_{this, &WatchCall::OnFinishDone};
  Event done_event_{this, &WatchCall::OnDone};
  std::shared_ptr<WatchCall> self_;  // gRPC's reference, until its last event

  absl::Mutex mu_;
  bool started_ ABSL_GUARDED_BY(mu_) = false;
  bool dirty_ ABSL_GUARDED_BY(mu_) = false;
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  bool broken_ ABSL_GUARDED_BY(mu_) = false;
  bool finish_started_ ABSL_GUARDED_BY(mu_) = false;
  bool finish_done_ ABSL_GUARDED_BY(mu_) = false;
  bool done_ ABSL_GUARDED_BY(mu_) = false;
  bool released_ ABSL_GUARDED_BY(mu_) = false;
  std::optional<ServingStatus> last_sent_ ABSL_GUARDED_BY(mu_);
  std::optional<grpc::Status> end_status_ ABSL_GUARDED_BY(mu_);
};

HealthService::HealthService() {
  check_.request = [this](grpc::ServerContext* ctx, HealthCheckRequest* req,
                          CheckCall::Writer* writer, grpc::ServerCompletionQueue* cq,
                          void* tag) { RequestCheck(ctx, req, writer, cq, cq, tag); };
  check_.accepting = [this] { return accepting(); };
  check_.handle = [this](CheckCall* call) {
    std::optional<ServingStatus> status;
    {
      absl::MutexLock lock(&mu_);
      auto it = statuses_.find(call->request().service());
      if (it != statuses_.end()) status = it->second;
    }
    if (!status) {
      call->Finish(grpc::Status(grpc::StatusCode::NOT_FOUND,
                                "unknown service '" + call->request().service() + "'"));
      return;
    }
    call->response()->set_status(*status);
    call->Finish(grpc::Status::OK);
  };
}

HealthService::~HealthService() = default;

void HealthService::SetStatus(const std::string& service, ServingStatus status) {
  std::vector<std::shared_ptr<WatchCall>> watching;
  {
    absl::MutexLock lock(&mu_);
    statuses_[service] = status;
    for (const auto& w : watches_) {
      if (w->service() == service) watching.push_back(w);
    }
  }
  for (const auto& w : watching) w->Changed();
}

void HealthService::Serve(const std::vector<grpc::ServerCompletionQueue*>& queues) {
  for (grpc::ServerCompletionQueue* cq : queues) {
    CheckCall::RequestOn(&check_, cq);
    RequestWatchCall(cq);
  }
}

void HealthService::RequestWatchCall(grpc::ServerCompletionQueue* cq) {
  std::make_shared<WatchCall>(this, cq)->Request();
}

HealthService::ServingStatus HealthService::WatchStatusLocked(const std::string& service) const {
  auto it = statuses_.find(service);
  return it == statuses_.end() ? HealthCheckResponse::SERVICE_UNKNOWN : it->second;
}

void HealthService::Shutdown() {
  std::vector<std::shared_ptr<WatchCall>> watching;
  {
    absl::MutexLock lock(&mu_);
    accepting_ = false;
    watching.assign(watches_.begin(), watches_.end());
  }
  for (const auto& w : watching) {
    w->End(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is shutting down"));
  }
}

void HealthService::CallStarted() {
  absl::MutexLock lock(&mu_);
  ++active_calls_;
}

void HealthService::CallDone() {
  absl::MutexLock lock(&mu_);
  --active_calls_;
}

bool HealthService::WaitForCalls(absl::Time deadline) {
  absl::MutexLock lock(&mu_);
  auto none = [this]() ABSL_SHARED_LOCKS_REQUIRED(mu_) { return active_calls_ == 0; };
  return mu_.AwaitWithDeadline(absl::Condition(&none), deadline);
}

}  // namespace handlift::server
