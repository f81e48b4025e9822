// handlift-loadgen: see loadgen.h and docs/performance.md.
#include <cstdio>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "loadgen/affinity.h"
#include "loadgen/loadgen.h"

namespace {

constexpr char kUsage[] =
    R"(usage: handlift-loadgen [options]
Streams synthetic users' 2D keypoints to a handlift server and reports
round-trip latency, throughput, drops, errors and calibration times.
  --target HOST:PORT        server (default 127.0.0.1:50051)
  --label NAME              names the run in the report (e.g. service, echo)
  --sessions N              concurrent sessions, each a different synthetic user (default 10)
  --mode open|closed        open: fixed schedule at --rate per session (default);
                            closed: --window frames in flight per session
  --rate HZ                 frames per second per session, open loop (default 60)
  --window K                frames in flight per session, closed loop (default 1)
  --duration S              measured window, seconds (default 10)
  --warmup S                unmeasured start, seconds (default 5)
  --warmup-until-calibrated the measured window starts once every session has
                            finished calibrating (at most --warmup-max S, default 120)
  --ramp S                  sessions join evenly over S seconds (default 0: all at once)
  --drain S                 wait for outstanding replies after the window (default 5)
  --channels N              HTTP/2 connections (default 4)
  --pollers N               completion-queue threads handling the streams (default 1)
  --read-at-once            re-arm a stream's read as soon as a reply is read, as a
                            blocking reader loop does (and the client library did until
                            session 22): gRPC's flow-control update for the reply then
                            leaves in a segment of its own. Default (--read-with-write):
                            when every frame sent has been answered, the next read is
                            armed with the next write, as the client library does, and
                            the update rides in the frame's segment
  --seed N                  session i is synthetic user N + i (default 1)
  --noise-px S              Gaussian keypoint noise, pixels (default 1)
  --joints all|fl11         send all 21 joints or the paper's 11 (default all)
  --hands mixed|right|left  (default mixed: even sessions right, odd left)
  --sequence-frames N       synthetic frames per user, played back and forth (default 300)
  --calibration-frames N    calibration window per session; 0 = server default
  --user-prefix P           user ids P0, P1, ... (default: unique per run, so every
                            session calibrates)
  --max-client-queue N      unsent frames per session before the oldest is dropped (1000)
  --server-pid PID          sample the server's CPU and RSS from /proc (same machine)
  --host-probe-ms MS        a real-time thread per CPU wakes every MS during the window
                            and counts wake-ups late by --host-probe-threshold-ms or
                            more: time the host did not run this machine's CPUs,
                            which steal time may not show (default 2; 0 = off;
                            needs root, else reported as not run)
  --host-probe-threshold-ms MS  (default 1)
  --cpus LIST               run the generator's threads on these CPUs only, e.g. 1 or
                            2-3 (default: wherever it may run). On the server's machine
                            this keeps its wake-ups off the server's other CPUs; the
                            host probe still watches every CPU
  --json PATH               write the report as JSON
  --frames-csv PATH         write every measured frame's times as CSV (ms from the
                            window's start; 64 bytes of memory per frame while running)
  --baseline PATH           a JSON report of the echo server from the same run: adds
                            the service / echo ratios
  --interleave-target HOST:PORT
                            a second server (normally the echo) measured in the same
                            run: both sets of sessions stay open and the one schedule
                            goes to each server in turn, so both are measured on the
                            same machine (its speed drifts over tens of seconds here).
                            Each server gets --duration of measured turns; its report
                            has the ratios to the other's. Not with --baseline or --ramp
  --interleave-label NAME   names the second server's report (default echo)
  --interleave-server-pid PID  as --server-pid, for the second server
  --interleave-json PATH    write the second server's report as JSON
  --interleave-frames-csv PATH  as --frames-csv, for the second server
  --interleave-slice S      how long each server's turn lasts (default 5)
  --interleave-settle S     the first S of every turn is not measured (default 0.1):
                            streams idle for a turn start again on cold caches
  --fail-on-errors          exit 3 if any error was counted
  --pool-pair SERVICE.json,ECHO.json
                            no run: pool the measured turns of interleaved runs' two
                            reports (repeat for each run) and print the p99 ratio of
                            all their frames with its interval over the pairs of turns
Exit codes: 0 ok, 1 the run failed, 2 usage error, 3 errors counted (--fail-on-errors).
)";

int UsageError(const std::string& why) {
  std::fprintf(stderr, "handlift-loadgen: %s\n\n%s", why.c_str(), kUsage);
  return 2;
}

bool ReadFile(const std::string& path, std::string* out) {
  std::ifstream f(path);
  if (!f) return false;
  std::ostringstream ss;
  ss << f.rdbuf();
  *out = ss.str();
  return static_cast<bool>(f) || f.eof();
}

absl::StatusOr<handlift::loadgen::LoadReport> ReadReport(const std::string& path) {
  std::string text;
  if (!ReadFile(path, &text)) return absl::NotFoundError(path + ": cannot read");
  return handlift::loadgen::ParseReportJson(text, path);
}

// --pool-pair: every run's turns together, as if one longer run. A run whose
// reports hold no turns (not interleaved, or from before the turns were
// written) is refused by name rather than left out.
int PoolPairs(const std::vector<std::pair<std::string, std::string>>& paths) {
  using handlift::loadgen::Histogram;
  using handlift::loadgen::LoadReport;
  std::vector<LoadReport> reports;  // service, echo, service, echo, ...
  reports.reserve(2 * paths.size());
  for (const auto& [service, echo] : paths) {
    for (const std::string& path : {service, echo}) {
      auto r = ReadReport(path);
      if (!r.ok()) {
        std::fprintf(stderr, "handlift-loadgen: %s\n", std::string(r.status().message()).c_str());
        return 1;
      }
      reports.push_back(*std::move(r));
    }
  }
  std::vector<handlift::loadgen::TurnPair> pairs;
  Histogram service_all, echo_all;
  for (size_t k = 0; k < paths.size(); ++k) {
    const LoadReport& s = reports[2 * k];
    const LoadReport& e = reports[2 * k + 1];
    const std::vector<handlift::loadgen::TurnPair> run = handlift::loadgen::TurnPairsOf(s, e);
    if (run.empty()) {
      std::fprintf(stderr,
                   "handlift-loadgen: --pool-pair %s,%s: no pairs of turns (both reports need "
                   "histograms.rtt_by_turn, as many in each, from one interleaved run)\n",
                   paths[k].first.c_str(), paths[k].second.c_str());
      return 1;
    }
    pairs.insert(pairs.end(), run.begin(), run.end());
    for (const auto& p : run) {
      service_all.Merge(*p.first);
      echo_all.Merge(*p.second);
    }
  }
  auto interval = handlift::loadgen::PairedTurnBootstrap(pairs, 0.99, 0.90, 2000);
  if (!interval.ok()) {
    std::fprintf(stderr, "handlift-loadgen: %s\n",
                 std::string(interval.status().message()).c_str());
    return 1;
  }
  std::printf(
      "pooled over %zu runs, %d pairs of turns, %lld / %lld frames: p99 %.3f ms vs %.3f ms, "
      "x%.3f; 90%% interval x%.3f-x%.3f (paired bootstrap over the turns, %d resamples)\n",
      paths.size(), interval->turn_pairs, static_cast<long long>(service_all.count()),
      static_cast<long long>(echo_all.count()), 1e-6 * service_all.Quantile(0.99),
      1e-6 * echo_all.Quantile(0.99), interval->ratio, interval->low, interval->high,
      interval->resamples);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  using handlift::loadgen::HandMix;
  using handlift::loadgen::LoadgenOptions;
  using handlift::loadgen::Mode;
  // The generator measures the server, so it spends as little as it can on
  // itself: Debian's abseil checks every mutex acquisition (gRPC's too) for
  // lock-order cycles under a global lock unless told not to.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  LoadgenOptions o;
  handlift::loadgen::InterleaveOptions il;
  std::string json_path, baseline_path, frames_csv_path, il_json_path, il_frames_csv_path;
  bool fail_on_errors = false;
  std::vector<std::pair<std::string, std::string>> pool_pairs;  // --pool-pair
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (a == "--warmup-until-calibrated") {
      o.warmup_until_calibrated = true;
      continue;
    }
    if (a == "--read-with-write") {
      o.read_with_write = true;
      continue;
    }
    if (a == "--read-at-once") {
      o.read_with_write = false;
      continue;
    }
    if (a == "--fail-on-errors") {
      fail_on_errors = true;
      continue;
    }
    if (i + 1 >= argc) return UsageError(a + ": needs a value (or is unknown)");
    const std::string v = argv[++i];
    auto dbl = [&](double* out) { return absl::SimpleAtod(v, out); };
    auto integer = [&](int* out) { return absl::SimpleAtoi(v, out); };
    bool ok = true;
    if (a == "--target") {
      o.target = v;
    } else if (a == "--label") {
      o.label = v;
    } else if (a == "--sessions") {
      ok = integer(&o.sessions);
    } else if (a == "--mode") {
      ok = v == "open" || v == "closed";
      o.mode = v == "closed" ? Mode::kClosedLoop : Mode::kOpenLoop;
    } else if (a == "--rate") {
      ok = dbl(&o.rate_hz);
    } else if (a == "--window") {
      ok = integer(&o.window);
    } else if (a == "--duration") {
      ok = dbl(&o.duration_s);
    } else if (a == "--warmup") {
      ok = dbl(&o.warmup_s);
      if (o.warmup_max_s < o.warmup_s) o.warmup_max_s = o.warmup_s;
    } else if (a == "--warmup-max") {
      ok = dbl(&o.warmup_max_s);
    } else if (a == "--ramp") {
      ok = dbl(&o.ramp_s);
    } else if (a == "--drain") {
      ok = dbl(&o.drain_s);
    } else if (a == "--channels") {
      ok = integer(&o.channels);
    } else if (a == "--pollers") {
      ok = integer(&o.pollers);
    } else if (a == "--seed") {
      ok = absl::SimpleAtoi(v, &o.seed);
    } else if (a == "--noise-px") {
      ok = dbl(&o.noise_px);
    } else if (a == "--joints") {
      ok = v == "all" || v == "fl11";
      o.all_joints = v == "all";
    } else if (a == "--hands") {
      ok = v == "mixed" || v == "right" || v == "left";
      o.hands = v == "right" ? HandMix::kRight : v == "left" ? HandMix::kLeft : HandMix::kMixed;
    } else if (a == "--sequence-frames") {
      ok = integer(&o.sequence_frames);
    } else if (a == "--calibration-frames") {
      ok = integer(&o.calibration_frames);
    } else if (a == "--user-prefix") {
      o.user_prefix = v;
    } else if (a == "--max-client-queue") {
      ok = integer(&o.max_client_queue);
    } else if (a == "--server-pid") {
      ok = integer(&o.server_pid);
    } else if (a == "--host-probe-ms") {
      ok = dbl(&o.host_probe_ms);
    } else if (a == "--host-probe-threshold-ms") {
      ok = dbl(&o.host_probe_threshold_ms);
    } else if (a == "--cpus") {
      auto cpus = handlift::loadgen::ParseCpuList(v);
      if (!cpus.ok()) return UsageError("--cpus: " + std::string(cpus.status().message()));
      o.cpus = *std::move(cpus);
    } else if (a == "--json") {
      json_path = v;
    } else if (a == "--frames-csv") {
      frames_csv_path = v;
      o.record_frames = true;
    } else if (a == "--baseline") {
      baseline_path = v;
    } else if (a == "--interleave-target") {
      il.target = v;
    } else if (a == "--interleave-label") {
      il.label = v;
    } else if (a == "--interleave-server-pid") {
      ok = integer(&il.server_pid);
    } else if (a == "--interleave-json") {
      il_json_path = v;
    } else if (a == "--interleave-frames-csv") {
      il_frames_csv_path = v;
      o.record_frames = true;
    } else if (a == "--interleave-slice") {
      ok = dbl(&il.slice_s);
    } else if (a == "--interleave-settle") {
      ok = dbl(&il.settle_s);
    } else if (a == "--pool-pair") {
      const size_t comma = v.find(',');
      ok = comma != std::string::npos && comma > 0 && comma + 1 < v.size();
      if (ok) pool_pairs.emplace_back(v.substr(0, comma), v.substr(comma + 1));
    } else {
      return UsageError("unknown option " + a);
    }
    if (!ok) return UsageError(a + ": bad value '" + v + "'");
  }

  if (!pool_pairs.empty()) return PoolPairs(pool_pairs);

  const bool interleaved = !il.target.empty();
  if (interleaved && !baseline_path.empty()) {
    return UsageError(
        "--baseline: not with --interleave-target (the other server is the baseline)");
  }
  if (!interleaved && (!il_json_path.empty() || !il_frames_csv_path.empty())) {
    return UsageError("--interleave-json/--interleave-frames-csv: need --interleave-target");
  }
  std::optional<handlift::loadgen::LoadReport> baseline;
  if (!baseline_path.empty()) {
    auto b = ReadReport(baseline_path);
    if (!b.ok()) {
      std::fprintf(stderr, "handlift-loadgen: %s\n", std::string(b.status().message()).c_str());
      return 1;
    }
    baseline = *std::move(b);
  }

  auto write = [](const std::string& path, const std::string& text) {
    std::ofstream f(path);
    f << text;
    if (f) return true;
    std::fprintf(stderr, "handlift-loadgen: %s: cannot write\n", path.c_str());
    return false;
  };
  if (interleaved) {
    auto reports = handlift::loadgen::RunInterleaved(o, il);
    if (!reports.ok()) {
      const bool usage = reports.status().code() == absl::StatusCode::kInvalidArgument;
      std::fprintf(stderr, "handlift-loadgen: %s\n",
                   std::string(reports.status().message()).c_str());
      return usage ? 2 : 1;
    }
    const handlift::loadgen::LoadReport& mine = (*reports)[0];
    const handlift::loadgen::LoadReport& other = (*reports)[1];
    std::fputs(handlift::loadgen::HumanSummary(other).c_str(), stdout);
    std::fputs(handlift::loadgen::HumanSummary(mine, &other).c_str(), stdout);
    if (!json_path.empty() && !write(json_path, handlift::loadgen::ReportJson(mine, &other))) {
      return 1;
    }
    if (!il_json_path.empty() && !write(il_json_path, handlift::loadgen::ReportJson(other))) {
      return 1;
    }
    if (!frames_csv_path.empty() && !write(frames_csv_path, handlift::loadgen::FramesCsv(mine))) {
      return 1;
    }
    if (!il_frames_csv_path.empty() &&
        !write(il_frames_csv_path, handlift::loadgen::FramesCsv(other))) {
      return 1;
    }
    if (fail_on_errors && mine.total_errors + other.total_errors > 0) return 3;
    return 0;
  }

  auto report = handlift::loadgen::RunLoad(o);
  if (!report.ok()) {
    const bool usage = report.status().code() == absl::StatusCode::kInvalidArgument;
    std::fprintf(stderr, "handlift-loadgen: %s\n", std::string(report.status().message()).c_str());
    return usage ? 2 : 1;
  }
  const auto* base = baseline ? &*baseline : nullptr;
  std::fputs(handlift::loadgen::HumanSummary(*report, base).c_str(), stdout);
  if (!json_path.empty() && !write(json_path, handlift::loadgen::ReportJson(*report, base))) {
    return 1;
  }
  if (!frames_csv_path.empty() && !write(frames_csv_path, handlift::loadgen::FramesCsv(*report))) {
    return 1;
  }
  if (fail_on_errors && report->total_errors > 0) return 3;
  return 0;
}
