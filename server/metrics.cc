#include "server/metrics.h"

#include <exception>

#include <prometheus/exposer.h>
#include <prometheus/text_serializer.h>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace handlift::server {
namespace {

// 10 us .. ~1.3 s, factor 2: lifts are ~30 us, frames up to a few ms.
prometheus::Histogram::BucketBoundaries LatencyBuckets() {
  prometheus::Histogram::BucketBoundaries b;
  for (double v = 10e-6; v < 1.5; v *= 2) b.push_back(v);
  return b;
}

}  // namespace

Metrics::Metrics() : registry_(std::make_shared<prometheus::Registry>()) {
  using prometheus::BuildCounter;
  using prometheus::BuildGauge;
  using prometheus::BuildHistogram;
  auto& r = *registry_;
  sessions_active_ = &BuildGauge()
                          .Name("handlift_sessions_active")
                          .Help("Sessions held by the registry (any state but closed)")
                          .Register(r)
                          .Add({});
  sessions_opened_ = &BuildCounter()
                          .Name("handlift_sessions_opened_total")
                          .Help("Sessions opened")
                          .Register(r)
                          .Add({});
  sessions_closed_ = &BuildCounter()
                          .Name("handlift_sessions_closed_total")
                          .Help("Sessions closed, by reason")
                          .Register(r);
  streams_active_ = &BuildGauge()
                         .Name("handlift_streams_active")
                         .Help("Attached frame streams")
                         .Register(r)
                         .Add({});
  frames_received_ = &BuildCounter()
                          .Name("handlift_frames_received_total")
                          .Help("Frames read from streams")
                          .Register(r)
                          .Add({});
  frames_lifted_ = &BuildCounter()
                        .Name("handlift_frames_lifted_total")
                        .Help("Frames answered with a pose")
                        .Register(r)
                        .Add({});
  frames_failed_ = &BuildCounter()
                        .Name("handlift_frames_failed_total")
                        .Help("Frames answered with a per-frame error, by code")
                        .Register(r);
  frames_dropped_ = &BuildCounter()
                         .Name("handlift_frames_dropped_total")
                         .Help("Frames dropped by newest-frame-wins")
                         .Register(r)
                         .Add({});
  lift_seconds_ = &BuildHistogram()
                       .Name("handlift_lift_seconds")
                       .Help("Core lift time of one frame")
                       .Register(r)
                       .Add({}, LatencyBuckets());
  frame_seconds_ = &BuildHistogram()
                        .Name("handlift_frame_seconds")
                        .Help("Server time of one frame: read -> reply queued")
                        .Register(r)
                        .Add({}, LatencyBuckets());
  rpc_errors_ = &BuildCounter()
                     .Name("handlift_rpc_errors_total")
                     .Help("RPCs that failed, by method and code")
                     .Register(r);
  calibrations_ = &BuildCounter()
                       .Name("handlift_calibrations_total")
                       .Help("Calibrations finished, by result")
                       .Register(r);
  calibration_promotions_ =
      &BuildCounter()
           .Name("handlift_calibration_promotions_total")
           .Help(
               "Solves still running after --calibration-idle-promote-after, moved off SCHED_IDLE")
           .Register(r)
           .Add({});
  searches_deferred_ = &BuildCounter()
                            .Name("handlift_searches_deferred_total")
                            .Help(
                                "Periodic searches deferred to after their frame's reply "
                                "(--defer-periodic-search)")
                            .Register(r)
                            .Add({});
  deferred_searches_run_on_pool_ =
      &BuildCounter()
           .Name("handlift_deferred_searches_run_on_pool_total")
           .Help(
               "Deferred searches the search pool ran before the session's next frame needed "
               "them")
           .Register(r)
           .Add({});
  deferred_searches_refused_ =
      &BuildCounter()
           .Name("handlift_deferred_searches_refused_total")
           .Help(
               "Deferred searches the search pool refused (its lock was busy, or the server "
               "was stopping): the session's next frame ran them")
           .Register(r)
           .Add({});
  calibration_seconds_ = &BuildHistogram()
                              .Name("handlift_calibration_seconds")
                              .Help("Calibrator Solve() wall time")
                              .Register(r)
                              .Add({}, prometheus::Histogram::BucketBoundaries{
                                           0.01, 0.025, 0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10});
  store_errors_ = &BuildCounter()
                       .Name("handlift_profile_store_errors_total")
                       .Help("Profile store operations that failed, by operation")
                       .Register(r);
}

Metrics::~Metrics() { StopServing(); }

absl::StatusOr<int> Metrics::Serve(const std::string& address) {
  // civetweb signals bind failures by exception; keep them inside.
  try {
    auto exposer = std::make_unique<prometheus::Exposer>(address, 1);
    exposer->RegisterCollectable(registry_);
    std::vector<int> ports = exposer->GetListeningPorts();
    exposer_ = std::move(exposer);
    return ports.empty() ? 0 : ports.front();
  } catch (const std::exception& e) {
    return absl::UnavailableError(absl::StrCat("--metrics-listen ", address, ": ", e.what()));
  }
}

void Metrics::StopServing() { exposer_.reset(); }

std::string Metrics::Render() const {
  prometheus::TextSerializer serializer;
  return serializer.Serialize(registry_->Collect());
}

void Metrics::SessionOpened() {
  sessions_opened_->Increment();
  sessions_active_->Increment();
}
void Metrics::SessionClosed(absl::string_view reason) {
  sessions_closed_->Add({{"reason", std::string(reason)}}).Increment();
  sessions_active_->Decrement();
}
void Metrics::StreamOpened() { streams_active_->Increment(); }
void Metrics::StreamClosed() { streams_active_->Decrement(); }
void Metrics::FrameReceived() { frames_received_->Increment(); }
void Metrics::FrameLifted(double lift_seconds, double frame_seconds) {
  frames_lifted_->Increment();
  lift_seconds_->Observe(lift_seconds);
  frame_seconds_->Observe(frame_seconds);
}
void Metrics::FrameFailed(absl::StatusCode code) {
  frames_failed_->Add({{"code", absl::StatusCodeToString(code)}}).Increment();
}
void Metrics::FramesDropped(int n) {
  if (n > 0) frames_dropped_->Increment(n);
}
void Metrics::RpcError(absl::string_view method, absl::StatusCode code) {
  rpc_errors_->Add({{"method", std::string(method)}, {"code", absl::StatusCodeToString(code)}})
      .Increment();
}
void Metrics::Calibration(bool ok, double seconds) {
  calibrations_->Add({{"result", ok ? "ok" : "failed"}}).Increment();
  calibration_seconds_->Observe(seconds);
}
void Metrics::CalibrationPromoted() { calibration_promotions_->Increment(); }
void Metrics::SearchDeferred() { searches_deferred_->Increment(); }
void Metrics::DeferredSearchRanOnPool() { deferred_searches_run_on_pool_->Increment(); }
void Metrics::DeferredSearchRefused() { deferred_searches_refused_->Increment(); }
void Metrics::StoreError(absl::string_view op) {
  store_errors_->Add({{"op", std::string(op)}}).Increment();
}

}  // namespace handlift::server
