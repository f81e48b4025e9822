// One unary RPC on the completion-queue API (completion_queues.h): requested
// on a queue, handed to its method's handler when it arrives, answered by
// Finish(), and deleted when gRPC hands the call's last event back.
#ifndef HANDLIFT_SERVER_UNARY_CALL_H_
#define HANDLIFT_SERVER_UNARY_CALL_H_

#include <functional>

#include <grpcpp/grpcpp.h>

#include "server/completion_queues.h"

namespace handlift::server {

template <typename Request, typename Response>
class UnaryCall final : public CqEvent {
 public:
  using Writer = grpc::ServerAsyncResponseWriter<Response>;
  // A method: how to request its next call, and what to do with one. Must
  // outlive every call requested with it.
  struct Method {
    // The generated AsyncService's Request<Name>(ctx, request, writer, cq,
    // cq, tag).
    std::function<void(grpc::ServerContext*, Request*, Writer*, grpc::ServerCompletionQueue*,
                       void*)>
        request;
    // Runs on the queue's thread when a call arrives. Must make the call
    // Finish() exactly once, from any thread, now or later.
    std::function<void(UnaryCall*)> handle;
    // False once the server is shutting down: no further call is requested.
    std::function<bool()> accepting;
  };

  // Requests one call of `method` on `cq`; when it arrives the next one is
  // requested.
  static void RequestOn(const Method* method, grpc::ServerCompletionQueue* cq) {
    new UnaryCall(method, cq);
  }

  grpc::ServerContext* context() { return &ctx_; }
  const Request& request() const { return request_; }
  Response* response() { return &response_; }

  // Sends the response (unless `status` is an error) and the status. The
  // call must not be touched afterwards.
  void Finish(const grpc::Status& status) {
    finishing_ = true;
    writer_.Finish(response_, status, this);
  }

  void OnEvent(bool ok) override {
    // A failed request is the server shutting down; a finished call is done
    // whatever `ok` says (false: the client had gone).
    if (finishing_ || !ok) {
      delete this;
      return;
    }
    if (method_->accepting()) RequestOn(method_, cq_);
    method_->handle(this);
  }

 private:
  UnaryCall(const Method* method, grpc::ServerCompletionQueue* cq)
      : method_(method), cq_(cq), writer_(&ctx_) {
    method_->request(&ctx_, &request_, &writer_, cq_, this);
  }
  ~UnaryCall() = default;

  const Method* const method_;
  grpc::ServerCompletionQueue* const cq_;
  grpc::ServerContext ctx_;
  Request request_;
  Response response_;
  Writer writer_;
  // Set before the Finish operation starts; its event is the call's last.
  bool finishing_ = false;
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_UNARY_CALL_H_
