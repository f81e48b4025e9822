// The service's Prometheus metrics. One Metrics object per server; every
// method is thread-safe and cheap enough for the per-frame path (atomic
// adds; label lookups only on error paths).
//
// Exposed names (all prefixed handlift_):
//   sessions_active (gauge), sessions_opened_total, sessions_closed_total{reason},
//   streams_active (gauge), frames_received_total, frames_lifted_total,
//   frames_failed_total{code}, frames_dropped_total,
//   lift_seconds (histogram: core lift time of one frame),
//   frame_seconds (histogram: server receive -> reply queued),
//   rpc_errors_total{method,code}, calibrations_total{result},
//   calibration_seconds (histogram: Solve() wall time),
//   calibration_promotions_total (solves moved off SCHED_IDLE),
//   profile_store_errors_total{op}.
#ifndef HANDLIFT_SERVER_METRICS_H_
#define HANDLIFT_SERVER_METRICS_H_

#include <memory>
#include <string>
#include <vector>

#include <prometheus/counter.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace prometheus {
class Exposer;
}

namespace handlift::server {

class Metrics {
 public:
  Metrics();
  ~Metrics();

  // Serves /metrics over HTTP on `address` ("127.0.0.1:9464"; port 0 picks
  // one). Returns the bound port. Unavailable if it cannot bind.
  absl::StatusOr<int> Serve(const std::string& address);
  // Stops the HTTP endpoint (idempotent).
  void StopServing();

  // The text exposition format of everything, as /metrics would serve it.
  std::string Render() const;

  void SessionOpened();
  void SessionClosed(absl::string_view reason);  // "closed", "expired", "shutdown"
  void StreamOpened();
  void StreamClosed();
  void FrameReceived();
  void FrameLifted(double lift_seconds, double frame_seconds);
  void FrameFailed(absl::StatusCode code);
  void FramesDropped(int n);
  void RpcError(absl::string_view method, absl::StatusCode code);
  void Calibration(bool ok, double seconds);
  // A solve starved under --calibration-idle was moved to the normal policy.
  void CalibrationPromoted();
  // --defer-periodic-search: a frame left its search to the search pool;
  // the pool ran one (the rest ran on the session's next frame, or were
  // dropped with the stream state).
  void SearchDeferred();
  void DeferredSearchRanOnPool();
  // The search pool refused one (its lock was busy, or it was stopping): the
  // session's next frame runs it.
  void DeferredSearchRefused();
  void StoreError(absl::string_view op);

 private:
  std::shared_ptr<prometheus::Registry> registry_;
  std::unique_ptr<prometheus::Exposer> exposer_;
  prometheus::Gauge* sessions_active_;
  prometheus::Counter* sessions_opened_;
  prometheus::Family<prometheus::Counter>* sessions_closed_;
  prometheus::Gauge* streams_active_;
  prometheus::Counter* frames_received_;
  prometheus::Counter* frames_lifted_;
  prometheus::Family<prometheus::Counter>* frames_failed_;
  prometheus::Counter* frames_dropped_;
  prometheus::Histogram* lift_seconds_;
  prometheus::Histogram* frame_seconds_;
  prometheus::Family<prometheus::Counter>* rpc_errors_;
  prometheus::Family<prometheus::Counter>* calibrations_;
  prometheus::Histogram* calibration_seconds_;
  prometheus::Counter* calibration_promotions_;
  prometheus::Counter* searches_deferred_;
  prometheus::Counter* deferred_searches_run_on_pool_;
  prometheus::Counter* deferred_searches_refused_;
  prometheus::Family<prometheus::Counter>* store_errors_;
};

}  // namespace handlift::server

#endif  // HANDLIFT_SERVER_METRICS_H_
