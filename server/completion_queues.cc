#include "server/completion_queues.h"

#include <pthread.h>

namespace handlift::server {

CompletionQueueThreads::CompletionQueueThreads(grpc::ServerBuilder* builder, int count) {
  for (int i = 0; i < count; ++i) {
    queues_.push_back(builder->AddCompletionQueue());
    raw_.push_back(queues_.back().get());
  }
}

CompletionQueueThreads::~CompletionQueueThreads() { ShutdownAndJoin(); }

void CompletionQueueThreads::Start(const std::string& name) {
  for (size_t i = 0; i < queues_.size(); ++i) {
    grpc::ServerCompletionQueue* cq = queues_[i].get();
    threads_.emplace_back([cq, thread_name = name + "-" + std::to_string(i)] {
      pthread_setname_np(pthread_self(), thread_name.substr(0, 15).c_str());
      void* tag = nullptr;
      bool ok = false;
      while (cq->Next(&tag, &ok)) static_cast<CqEvent*>(tag)->OnEvent(ok);
    });
  }
}

void CompletionQueueThreads::ShutdownAndJoin() {
  if (shut_down_) return;
  shut_down_ = true;
  for (auto& cq : queues_) cq->Shutdown();
  for (auto& t : threads_) t.join();
  // Queues never started (Start() not called) still hold their events.
  if (threads_.empty()) {
    for (auto& cq : queues_) {
      void* tag = nullptr;
      bool ok = false;
      while (cq->Next(&tag, &ok)) static_cast<CqEvent*>(tag)->OnEvent(ok);
    }
  }
}

}  // namespace handlift::server
