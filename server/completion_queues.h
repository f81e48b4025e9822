// The threads that run the server's gRPC events. Every call is requested on
// one of these completion queues, and its events (a request arrived, a read
// or write finished, the call is over) run on that queue's only thread, one
// after another.
//
// Why not gRPC's callback API: in gRPC 1.51 its reactions run on two shared
// "nexting" threads that pass the poller role to each other on every wake-up
// (a futex wake and a context switch each), and no setting changes that.
// Here the number of polling threads is --rpc-threads. With one, nothing is
// handed off: the echo baseline took 39-45 us of server CPU per frame at
// 200 streams x 60 Hz, against 66-68 us on the callback API. With two (the
// default) the hand-offs are back (66 us), but the service gets a second
// core for its lifts; on one thread its p99 was 7-15 ms at that load
// (docs/performance.md, "The completion-queue server"). Nothing that
// polls may be registered beside these queues (a callback service such as
// gRPC's default health service), or its threads join the polling.
#ifndef HANDLIFT_SERVER_COMPLETION_QUEUES_H_
#define HANDLIFT_SERVER_COMPLETION_QUEUES_H_

#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>

namespace handlift::server {

// What a completion-queue tag points at. OnEvent runs on the queue's thread;
// `ok` is gRPC's: false when the operation failed (the call is broken or
// the server is shutting down).
class CqEvent {
 public:
  virtual void OnEvent(bool ok) = 0;

 protected:
  ~CqEvent() = default;
};

class CompletionQueueThreads {
 public:
  // Adds `count` (>= 1) queues to `builder`; the threads start in Start(),
  // after the server is built.
  CompletionQueueThreads(grpc::ServerBuilder* builder, int count);
  // ShutdownAndJoin().
  ~CompletionQueueThreads();
  CompletionQueueThreads(const CompletionQueueThreads&) = delete;
  CompletionQueueThreads& operator=(const CompletionQueueThreads&) = delete;

  // One thread per queue, named `name`-i; each takes tags as CqEvent*.
  void Start(const std::string& name);
  // Valid for the object's life; calls are requested on them round-robin
  // by the services.
  const std::vector<grpc::ServerCompletionQueue*>& queues() const { return raw_; }

  // Shuts the queues down and joins their threads once every event queued
  // has run. Only after grpc::Server::Shutdown() has returned and no call
  // can start an operation any more (a gRPC operation started on a queue
  // that is shut down aborts the process). Idempotent; not from a queue
  // thread.
  void ShutdownAndJoin();

 private:
  std::vector<std::unique_ptr<grpc::ServerCompletionQueue>> queues_;
  std::vector<grpc::ServerCompletionQueue*> raw_;
  std::vector<std::thread> threads_;
  bool shut_down_ = false;
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_COMPLETION_QUEUES_H_
