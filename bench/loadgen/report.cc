// The load report: human summary, JSON, and reading a baseline back.
#include <algorithm>
#include <cmath>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "loadgen/affinity.h"
#include "loadgen/loadgen.h"

namespace handlift::loadgen {
namespace {

using nlohmann::json;

const char* ModeName(Mode m) { return m == Mode::kOpenLoop ? "open" : "closed"; }
const char* HandsName(HandMix h) {
  return h == HandMix::kRight ? "right" : h == HandMix::kLeft ? "left" : "mixed";
}

json LatencyJson(const LatencySummary& s) {
  return {{"count", s.count},   {"mean", s.mean_ms}, {"p50", s.p50_ms}, {"p90", s.p90_ms},
          {"p99", s.p99_ms},    {"p99_9", s.p999_ms}, {"max", s.max_ms}};
}

LatencySummary LatencyFromJson(const json& j) {
  LatencySummary s;
  s.count = j.value("count", int64_t{0});
  s.mean_ms = j.value("mean", 0.0);
  s.p50_ms = j.value("p50", 0.0);
  s.p90_ms = j.value("p90", 0.0);
  s.p99_ms = j.value("p99", 0.0);
  s.p999_ms = j.value("p99_9", 0.0);
  s.max_ms = j.value("max", 0.0);
  return s;
}

json HistogramJson(const Histogram& h) {
  json buckets = json::array();
  for (const Histogram::Bucket& b : h.NonEmptyBuckets()) {
    buckets.push_back({b.lower_ns, b.upper_ns, b.count});
  }
  return {{"unit", "ns"}, {"buckets_lower_upper_count", buckets}};
}

// A turn's histogram with what FromBuckets needs to rebuild it exactly.
json TurnHistogramJson(const Histogram& h) {
  json j = HistogramJson(h);
  j["min_ns"] = h.min_ns();
  j["max_ns"] = h.max_ns();
  j["sum_ns"] = h.sum_ns();
  return j;
}

Histogram HistogramFromJson(const json& j) {
  std::vector<Histogram::Bucket> buckets;
  for (const json& b : j.at("buckets_lower_upper_count")) {
    buckets.push_back({b.at(0).get<int64_t>(), b.at(1).get<int64_t>(), b.at(2).get<int64_t>()});
  }
  return Histogram::FromBuckets(buckets, j.value("min_ns", int64_t{0}),
                                j.value("max_ns", int64_t{0}), j.value("sum_ns", int64_t{0}));
}

// The p99 ratio's spread over the run's pairs of turns: 90 % of 2000
// resamples, a fixed seed so the same reports always print the same interval.
constexpr double kIntervalLevel = 0.90;
constexpr int kResamples = 2000;

std::optional<QuantileRatioInterval> P99Interval(const LoadReport& r, const LoadReport& b) {
  const std::vector<TurnPair> pairs = TurnPairsOf(r, b);
  if (pairs.empty()) return std::nullopt;
  auto interval = PairedTurnBootstrap(pairs, 0.99, kIntervalLevel, kResamples);
  if (!interval.ok()) return std::nullopt;  // an empty turn: no interval to give
  return *interval;
}

double Ratio(double a, double b) { return b > 0 ? a / b : 0; }

double Quantile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return 0;
  const size_t i = static_cast<size_t>(std::ceil(q * static_cast<double>(sorted.size())));
  return sorted[std::min(sorted.size() - 1, i == 0 ? 0 : i - 1)];
}

// Service / baseline ratios measured in the same run of loadtest.sh.
struct Ratios {
  double throughput, p50, p90, p99, p999, sched_p99;
};
Ratios Compare(const LoadReport& r, const LoadReport& b) {
  return {Ratio(r.achieved_fps, b.achieved_fps), Ratio(r.rtt.p50_ms, b.rtt.p50_ms),
          Ratio(r.rtt.p90_ms, b.rtt.p90_ms),     Ratio(r.rtt.p99_ms, b.rtt.p99_ms),
          Ratio(r.rtt.p999_ms, b.rtt.p999_ms),
          Ratio(r.rtt_scheduled.p99_ms, b.rtt_scheduled.p99_ms)};
}

std::string LabelOf(const LoadReport& r, const char* fallback) {
  return r.options.label.empty() ? std::string(fallback) : r.options.label;
}

std::string LatencyLine(const char* name, const LatencySummary& s) {
  return absl::StrFormat("  %-26s n=%-8d p50 %7.3f  p90 %7.3f  p99 %7.3f  p99.9 %7.3f  max %8.3f ms\n",
                         name, s.count, s.p50_ms, s.p90_ms, s.p99_ms, s.p999_ms, s.max_ms);
}

// Where the window's tail lies in time: the slices holding the most replies
// over the window's p99. One or two slices holding most of them is a stall;
// an even spread is steady queueing.
std::string SlicesLines(const LoadReport& r) {
  if (r.intervals.empty() || r.rtt_scheduled.count == 0) return "";
  std::vector<const IntervalSummary*> by_tail;
  std::vector<double> p99s;
  int64_t over = 0;
  for (const IntervalSummary& i : r.intervals) {
    if (i.rtt_scheduled.count == 0) continue;
    by_tail.push_back(&i);
    p99s.push_back(i.rtt_scheduled.p99_ms);
    over += i.over_window_p99;
  }
  if (by_tail.empty()) return "";
  std::sort(p99s.begin(), p99s.end());
  std::stable_sort(by_tail.begin(), by_tail.end(),
                   [](const IntervalSummary* a, const IntervalSummary* b) {
                     return a->over_window_p99 > b->over_window_p99;
                   });
  std::string s = absl::StrFormat(
      "  over time (%g s slices, from scheduled send): slice p99 median %.3f ms, worst %.3f ms; "
      "%d replies over the window's p99 %.3f ms, most in slices:\n",
      r.interval_s, Quantile(p99s, 0.5), p99s.back(), over, r.rtt_scheduled.p99_ms);
  for (size_t k = 0; k < std::min<size_t>(3, by_tail.size()); ++k) {
    const IntervalSummary& i = *by_tail[k];
    // One-way times exist only with the server on this machine (--server-pid).
    const std::string to_server =
        i.to_server.count > 0 ? absl::StrFormat("send->server p99 %7.3f max %8.3f; ",
                                                i.to_server.p99_ms, i.to_server.max_ms)
                              : std::string();
    const std::string host = i.host_late_max_ms >= 0
                                 ? absl::StrFormat("; host late max %7.3f", i.host_late_max_ms)
                                 : std::string();
    absl::StrAppendFormat(
        &s,
        "    at %6.1f s: %5d over (%4.1f%%), p99 %7.3f max %8.3f ms; %ssend lag max %7.3f; "
        "server max %7.3f%s\n",
        i.start_s, i.over_window_p99,
        over > 0 ? 100.0 * static_cast<double>(i.over_window_p99) / static_cast<double>(over) : 0.0,
        i.rtt_scheduled.p99_ms, i.rtt_scheduled.max_ms, to_server, i.send_lag_max_ms,
        i.server_time_max_ms, host);
  }
  return s;
}

std::string HostProbeLine(const HostProbeSummary& h, double asked_ms) {
  if (!h.ran) {
    if (asked_ms <= 0) return "";
    return absl::StrCat("  host probe: not run: ", h.not_run_reason, "\n");
  }
  return absl::StrFormat(
      "  host probe (a real-time thread per CPU, every %g ms): %d of %d wake-ups %g ms or more "
      "late, %.1f ms in all, the worst %.3f ms; its fixed work unit p50 %.2f us, p99 %.2f us\n",
      h.period_ms, h.late_count, h.wakeups, h.threshold_ms, h.late_total_ms, h.max_late_ms,
      h.work_us_p50, h.work_us_p99);
}

json IntervalsJson(const LoadReport& r) {
  json slices = json::array();
  for (const IntervalSummary& i : r.intervals) {
    slices.push_back({{"start_s", i.start_s},
                      {"rtt_from_schedule", LatencyJson(i.rtt_scheduled)},
                      {"send_to_server_receive", LatencyJson(i.to_server)},
                      {"send_lag_max", i.send_lag_max_ms},
                      {"server_receive_to_send_max", i.server_time_max_ms},
                      {"over_window_p99", i.over_window_p99},
                      {"host_late_max_ms", i.host_late_max_ms}});
  }
  return {{"interval_s", r.interval_s}, {"slices", slices}};
}

}  // namespace

std::string FramesCsv(const LoadReport& r) {
  std::string s =
      "session,seq,status_code,tracked,scheduled_ms,sent_ms,server_receive_ms,server_send_ms,"
      "received_ms\n";
  auto ms = [](int64_t ns) { return absl::StrFormat("%.4f", 1e-6 * static_cast<double>(ns)); };
  for (const FrameRecord& f : r.frames) {
    // Empty fields: not answered, or no server stamps (another machine).
    const bool answered = f.status_code >= 0;
    const bool stamped = answered && r.options.server_pid > 0;
    absl::StrAppend(
        &s, f.session, ",", f.seq, ",", f.status_code, ",", f.tracked ? 1 : 0, ",",
        ms(f.scheduled_ns), ",", ms(f.sent_ns), ",", stamped ? ms(f.server_receive_ns) : "", ",",
        stamped ? ms(f.server_send_ns) : "", ",", answered ? ms(f.received_ns) : "", "\n");
  }
  return s;
}

std::string HumanSummary(const LoadReport& r, const LoadReport* baseline) {
  const LoadgenOptions& o = r.options;
  std::string s;
  absl::StrAppendFormat(&s, "handlift-loadgen [%s] %s -> %s (server mode: %s)\n",
                        o.label.empty() ? "run" : o.label, ModeName(o.mode), o.target,
                        r.server_mode);
  if (o.mode == Mode::kOpenLoop) {
    absl::StrAppendFormat(&s, "  %d sessions x %g Hz", r.sessions_opened, o.rate_hz);
  } else {
    absl::StrAppendFormat(&s, "  %d sessions, window %d in flight", r.sessions_opened, o.window);
  }
  absl::StrAppendFormat(
      &s, ", %s joints, %s hands, noise %g px, %d channels, %d pollers%s\n",
      o.all_joints ? "21" : "11", HandsName(o.hands), o.noise_px, o.channels, o.pollers,
      o.read_with_write ? ", reads armed with writes" : ", reads re-armed at once");
  absl::StrAppendFormat(&s, "  warm-up %.1f s, measured window %.1f s, load average %.2f -> %.2f\n",
                        r.warmup_used_s, r.measured_window_s, r.loadavg_start, r.loadavg_end);
  if (const InterleaveSummary& il = r.interleave; il.on) {
    absl::StrAppendFormat(&s,
                          "  interleaved with [%s] %s: %d turns of %g s each, %s, the first %g s "
                          "of every turn not measured; span %.1f s (the machine's and the "
                          "generator's figures below are the span's, the probe's late wake-ups "
                          "this server's turns')\n",
                          il.with_label, il.with_target, il.turns, il.slice_s,
                          il.position == 0 ? "this server's first" : "the other's first",
                          il.settle_s, il.span_s);
    if (r.window_sent_off_turn > 0) {
      absl::StrAppendFormat(&s, "  BROKEN TURNS: %d frames were sent in the other's turns\n",
                            r.window_sent_off_turn);
    }
  }
  absl::StrAppendFormat(&s, "  throughput: offered %.0f frames/s, achieved %.0f frames/s (OK replies)\n",
                        r.offered_fps, r.achieved_fps);
  s += "  round-trip latency (measured window):\n";
  s += LatencyLine("from send", r.rtt);
  if (o.mode == Mode::kOpenLoop) s += LatencyLine("from scheduled send", r.rtt_scheduled);
  s += LatencyLine("server receive->send", r.server_time);
  if (r.to_server.count > 0) {
    s += LatencyLine("send->server receive", r.to_server);
    s += LatencyLine("server send->receive", r.from_server);
  }
  s += LatencyLine("warm-up, from send", r.warmup_rtt);
  s += LatencyLine("send lag (sent-scheduled)", r.send_lag);
  s += SlicesLines(r);
  absl::StrAppendFormat(&s,
                        "  frames: sent %d, answered %d; dropped by newest-frame-wins: %d "
                        "(server-reported %d); unanswered at end %d; generator queue drops %d\n",
                        r.frames_sent, r.frames_answered, r.frames_skipped_by_server,
                        r.frames_dropped_reported, r.frames_unanswered_at_end,
                        r.client_queue_dropped);
  if (r.window_answered_ok > 0 && r.server_mode != "echo") {
    const double n = static_cast<double>(r.window_answered_ok);
    absl::StrAppendFormat(&s,
                          "  lifts (measured window): %.1f%% tracked, %.1f%% with the default "
                          "start profile (not calibrated yet)\n",
                          100.0 * static_cast<double>(r.window_ok_tracked) / n,
                          100.0 * static_cast<double>(r.window_ok_start_profile) / n);
  }
  absl::StrAppendFormat(&s, "  errors: %d", r.total_errors);
  for (const auto& [k, v] : r.errors) absl::StrAppendFormat(&s, "  %s=%d", k, v);
  s += "\n";
  if (r.sessions_calibrating > 0) {
    absl::StrAppendFormat(&s,
                          "  calibration: %d/%d sessions calibrated (%d failed), time from first "
                          "frame p50 %.2f s, p90 %.2f s, max %.2f s\n",
                          r.sessions_calibrated, r.sessions_calibrating,
                          r.sessions_calibration_failed, Quantile(r.calibration_times_s, 0.5),
                          Quantile(r.calibration_times_s, 0.9),
                          r.calibration_times_s.empty() ? 0.0 : r.calibration_times_s.back());
  } else {
    s += "  calibration: no session calibrated (echo server or stored profiles)\n";
  }
  if (r.server.sampled) {
    absl::StrAppendFormat(&s,
                          "  server (pid %d): %.3f CPU cores, %.1f us CPU per frame, RSS %.1f -> "
                          "%.1f MiB (peak %.1f)",
                          o.server_pid, r.server.cpu_cores, 1e6 * r.server.cpu_s_per_frame,
                          r.server.rss_mb_start, r.server.rss_mb_end, r.server.rss_mb_peak);
    if (r.server.anon_huge_mb_end >= 0) {
      absl::StrAppendFormat(&s, ", %.1f MiB of it on huge pages", r.server.anon_huge_mb_end);
    }
    s += "\n";
  }
  absl::StrAppendFormat(&s, "  loadgen itself: %.3f CPU cores", r.loadgen_cpu_cores);
  if (r.loadgen_cpus != r.machine_cpus && !r.loadgen_cpus.empty()) {
    absl::StrAppend(&s, ", its threads confined to CPU ", FormatCpuList(r.loadgen_cpus), " of ",
                    FormatCpuList(r.machine_cpus), " (--cpus)");
  }
  s += "\n";
  if (r.machine.sampled) {
    const MachineUsage& m = r.machine;
    const char* others = r.server.sampled ? "the server nor the loadgen" : "the loadgen";
    absl::StrAppendFormat(&s,
                          "  machine: %.2f of %.0f cores busy by /proc/stat's idle time, %.3f of "
                          "them neither %s",
                          m.busy_cores, m.cpus, m.other_cores, others);
    if (m.others_own_cores >= 0) {
      // The idle time strays both ways on this project's machine
      // (docs/performance.md, session 24): the processes' own accounts too.
      absl::StrAppendFormat(&s, "; by the processes' own CPU times, %.3f cores neither %s",
                            m.others_own_cores, others);
    }
    absl::StrAppendFormat(&s, "; steal %.3f", m.steal_cores);
    if (m.kdamond_cpu_s >= 0) {
      absl::StrAppendFormat(&s,
                            "; kernel DAMON (kdamond) %.2f s CPU: its bursts reach open-loop "
                            "tails (docs/performance.md)",
                            m.kdamond_cpu_s);
    }
    s += "\n";
  }
  s += HostProbeLine(r.host_probe, o.host_probe_ms);
  if (baseline != nullptr) {
    const Ratios q = Compare(r, *baseline);
    absl::StrAppendFormat(
        &s,
        "  vs %s (same run): throughput %.3fx; latency p50 %.2fx, p90 %.2fx, p99 %.2fx, "
        "p99.9 %.2fx",
        LabelOf(*baseline, "baseline"), q.throughput,
        q.p50, q.p90, q.p99, q.p999);
    if (o.mode == Mode::kOpenLoop) absl::StrAppendFormat(&s, "; from-schedule p99 %.2fx", q.sched_p99);
    s += "\n";
    if (const auto p99 = P99Interval(r, *baseline)) {
      absl::StrAppendFormat(&s,
                            "  p99 ratio's %.0f%% interval over the %d pairs of turns: "
                            "%.2fx-%.2fx (paired bootstrap, %d resamples; what changes "
                            "between runs is not in it)\n",
                            100 * p99->level, p99->turn_pairs, p99->low, p99->high, p99->resamples);
    }
    const std::vector<std::string> cautions = ComparabilityCautions(r, *baseline);
    if (!cautions.empty()) {
      absl::StrAppend(
          &s, "  caution, the two windows were not alike (the ratios say less about the server): ",
          absl::StrJoin(cautions, "; "), "\n");
    }
  }
  return s;
}

std::vector<std::string> ComparabilityCautions(const LoadReport& r, const LoadReport& baseline) {
  constexpr double kHostPauseMs = 20;
  constexpr double kHostHeldShare = 0.0025;
  constexpr double kWorkUnitRatio = 1.10;
  constexpr double kOtherCores = 0.1;
  constexpr double kInterruptedP99Us = 5;
  constexpr double kInterruptedRatio = 5;
  std::vector<std::string> out;
  const std::string this_label = LabelOf(r, "this run");
  const std::string baseline_label = LabelOf(baseline, "baseline");
  // Interleaved with each other, the two reports share the machine's
  // figures (the span's); the probe's late wake-ups are each one's own.
  const bool shared_span = r.interleave.on && baseline.interleave.on &&
                           r.interleave.with_target == baseline.options.target &&
                           baseline.interleave.with_target == r.options.target;
  if ((r.interleave.on || baseline.interleave.on) && !shared_span) {
    out.push_back(absl::StrFormat(
        "the two windows were not interleaved with each other (%s: %s, %s: %s)", this_label,
        r.interleave.on ? "interleaved with " + r.interleave.with_target : "on its own",
        baseline_label,
        baseline.interleave.on ? "interleaved with " + baseline.interleave.with_target
                               : "on its own"));
  }
  const LoadReport* both[2] = {&r, &baseline};
  for (const LoadReport* x : both) {
    const std::string& label = x == &r ? this_label : baseline_label;
    if (x->host_probe.ran && x->host_probe.max_late_ms >= kHostPauseMs) {
      out.push_back(absl::StrFormat("the %s %s had a host pause of %.1f ms", label,
                                    x->interleave.on ? "turns" : "window",
                                    x->host_probe.max_late_ms));
    }
    // The probe's late wake-ups summed, per CPU, as a share of the window:
    // the time the host held the CPUs. At a quarter of a per cent, as many
    // frames as a quarter of the slowest 1 % arrive while it holds one
    // (docs/performance.md, session 27: 0.55-1.48 % in the two pairs whose
    // p99s were 4.7-11 ms with no pause of 20 ms; at most 0.033 % in quiet
    // windows).
    if (x->host_probe.ran && x->host_probe.cpus > 0 && x->measured_window_s > 0) {
      const double held =
          x->host_probe.late_total_ms / (1e3 * x->measured_window_s * x->host_probe.cpus);
      if (held >= kHostHeldShare) {
        out.push_back(absl::StrFormat(
            "the host held the CPUs for %.2f %% of the %s %s (the probe's late wake-ups, "
            "%.0f ms on %d CPUs): enough to set part of its p99",
            100 * held, label, x->interleave.on ? "turns" : "window", x->host_probe.late_total_ms,
            x->host_probe.cpus));
      }
    }
    if (shared_span && x == &baseline) continue;
    // From the processes' own accounts where they were read: the idle-time
    // figure strays both ways here, -0.4 cores in open-loop windows and
    // +0.1 in closed-loop ones against 0.01 from the processes
    // (MachineUsage::others_own_cores).
    const double other_cores = x->machine.others_own_cores >= 0 ? x->machine.others_own_cores
                               : x->machine.sampled             ? x->machine.other_cores
                                                                : 0.0;
    if (other_cores >= kOtherCores) {
      out.push_back(absl::StrFormat(
          "%s had %.2f cores of other processes",
          shared_span ? "the interleaved span" : "the " + label + " window", other_cores));
    }
  }
  if (!r.loadgen_cpus.empty() && !baseline.loadgen_cpus.empty() &&
      r.loadgen_cpus != baseline.loadgen_cpus) {
    out.push_back(absl::StrFormat("the generator ran on CPU %s for %s and on CPU %s for %s",
                                  FormatCpuList(r.loadgen_cpus), this_label,
                                  FormatCpuList(baseline.loadgen_cpus), baseline_label));
  }
  if (r.options.read_with_write != baseline.options.read_with_write) {
    // One segment per frame against two: 6-10 us of server CPU per frame here
    // (docs/performance.md, session 20).
    const std::string& with = r.options.read_with_write ? this_label : baseline_label;
    const std::string& at_once = r.options.read_with_write ? baseline_label : this_label;
    out.push_back(absl::StrFormat(
        "the generator armed its reads with its writes for %s and at once for %s", with, at_once));
  }
  const HostProbeSummary& a = r.host_probe;
  const HostProbeSummary& b = baseline.host_probe;
  if (a.ran && b.ran && a.work_us_p50 > 0 && b.work_us_p50 > 0 &&
      std::max(a.work_us_p50 / b.work_us_p50, b.work_us_p50 / a.work_us_p50) >= kWorkUnitRatio) {
    out.push_back(absl::StrFormat(
        "the host ran the CPUs at different speeds (the probe's work unit p50 %.2f us for %s, "
        "%.2f us for %s)",
        a.work_us_p50, this_label, b.work_us_p50, baseline_label));
  }
  // The service does all the echo's work and lifts as well, so on the same
  // machine it cannot need less server CPU per frame. When it did, the
  // machine ran faster in its window (run HD, docs/performance.md, session
  // 19: 62.0 against 62.9 us, where the service needed 3-14 us more in the
  // other runs; the probe's work unit did not show it).
  if (r.server.sampled && baseline.server.sampled && r.server_mode != "echo" &&
      baseline.server_mode == "echo" && r.server.cpu_s_per_frame > 0 &&
      r.server.cpu_s_per_frame <= baseline.server.cpu_s_per_frame) {
    out.push_back(absl::StrFormat(
        "%s needed no more server CPU per frame than %s (%.1f against %.1f us): the machine "
        "ran faster in its window",
        this_label, LabelOf(baseline, "the baseline"), 1e6 * r.server.cpu_s_per_frame,
        1e6 * baseline.server.cpu_s_per_frame));
  }
  // The work unit runs on a real-time thread: only interrupts, the kernel's
  // non-preemptible sections or the host can stretch it. A p99 many times
  // the other window's means that window's CPUs were interrupted in more
  // than 1 % of the probe's wake-ups (run HA, docs/performance.md, session
  // 19: 22.3 against 0.51 us; 0.50-0.86 us in the quiet windows).
  if (a.ran && b.ran && a.work_us_p99 > 0 && b.work_us_p99 > 0) {
    const bool this_run_worse = a.work_us_p99 >= b.work_us_p99;
    const double hit = std::max(a.work_us_p99, b.work_us_p99);
    const double calm = std::min(a.work_us_p99, b.work_us_p99);
    if (hit >= kInterruptedP99Us && hit >= kInterruptedRatio * calm) {
      out.push_back(absl::StrFormat(
          "the %s window's CPUs were interrupted more often (the probe's work unit p99 %.1f us, "
          "against %.2f us for %s)",
          this_run_worse ? this_label : baseline_label, hit, calm,
          this_run_worse ? baseline_label : this_label));
    }
  }
  return out;
}

std::string ReportJson(const LoadReport& r, const LoadReport* baseline) {
  const LoadgenOptions& o = r.options;
  json j;
  j["label"] = o.label;
  j["server_mode"] = r.server_mode;
  j["options"] = {{"target", o.target},
                  {"mode", ModeName(o.mode)},
                  {"sessions", o.sessions},
                  {"rate_hz", o.rate_hz},
                  {"window", o.window},
                  {"warmup_s", o.warmup_s},
                  {"warmup_until_calibrated", o.warmup_until_calibrated},
                  {"warmup_max_s", o.warmup_max_s},
                  {"ramp_s", o.ramp_s},
                  {"duration_s", o.duration_s},
                  {"drain_s", o.drain_s},
                  {"channels", o.channels},
                  {"pollers", o.pollers},
                  {"read_with_write", o.read_with_write},
                  {"seed", o.seed},
                  {"noise_px", o.noise_px},
                  {"joints", o.all_joints ? "all" : "fl11"},
                  {"hands", HandsName(o.hands)},
                  {"sequence_frames", o.sequence_frames},
                  {"calibration_frames", o.calibration_frames},
                  {"server_pid", o.server_pid},
                  {"host_probe_ms", o.host_probe_ms},
                  {"host_probe_threshold_ms", o.host_probe_threshold_ms},
                  {"cpus", o.cpus}};
  if (const InterleaveSummary& il = r.interleave; il.on) {
    j["interleave"] = {{"with_label", il.with_label}, {"with_target", il.with_target},
                       {"slice_s", il.slice_s},       {"settle_s", il.settle_s},
                       {"turns", il.turns},           {"position", il.position},
                       {"span_s", il.span_s}};
  }
  j["sessions_opened"] = r.sessions_opened;
  j["warmup_used_s"] = r.warmup_used_s;
  j["window_start_monotonic_ns"] = r.window_start_monotonic_ns;
  j["measured_window_s"] = r.measured_window_s;
  j["offered_fps"] = r.offered_fps;
  j["achieved_fps"] = r.achieved_fps;
  j["frames"] = {{"sent", r.frames_sent},
                 {"answered", r.frames_answered},
                 {"window_sent", r.window_sent},
                 {"window_sent_off_turn", r.window_sent_off_turn},
                 {"window_answered_ok", r.window_answered_ok},
                 {"window_ok_tracked", r.window_ok_tracked},
                 {"window_ok_start_profile", r.window_ok_start_profile},
                 {"dropped_newest_frame_wins", r.frames_skipped_by_server},
                 {"dropped_server_reported", r.frames_dropped_reported},
                 {"unanswered_at_end", r.frames_unanswered_at_end},
                 {"generator_queue_dropped", r.client_queue_dropped}};
  j["errors"] = r.errors;
  j["total_errors"] = r.total_errors;
  j["latency_ms"] = {{"rtt", LatencyJson(r.rtt)},
                     {"rtt_from_schedule", LatencyJson(r.rtt_scheduled)},
                     {"server_receive_to_send", LatencyJson(r.server_time)},
                     {"send_to_server_receive", LatencyJson(r.to_server)},
                     {"server_send_to_receive", LatencyJson(r.from_server)},
                     {"warmup_rtt", LatencyJson(r.warmup_rtt)},
                     {"send_lag", LatencyJson(r.send_lag)}};
  j["intervals"] = IntervalsJson(r);
  j["histograms"] = {{"rtt", HistogramJson(r.rtt_histogram)},
                     {"rtt_from_schedule", HistogramJson(r.rtt_scheduled_histogram)}};
  if (!r.turn_rtt_histograms.empty()) {
    json turns = json::array();
    for (const Histogram& h : r.turn_rtt_histograms) turns.push_back(TurnHistogramJson(h));
    j["histograms"]["rtt_by_turn"] = turns;
  }
  j["calibration"] = {{"sessions_calibrating", r.sessions_calibrating},
                      {"sessions_calibrated", r.sessions_calibrated},
                      {"sessions_failed", r.sessions_calibration_failed},
                      {"time_s_p50", Quantile(r.calibration_times_s, 0.5)},
                      {"time_s_p90", Quantile(r.calibration_times_s, 0.9)},
                      {"time_s_max", r.calibration_times_s.empty() ? 0.0
                                                                    : r.calibration_times_s.back()},
                      {"times_s", r.calibration_times_s}};
  j["server"] = {
      {"sampled", r.server.sampled},           {"cpu_s", r.server.cpu_s},
      {"cpu_cores", r.server.cpu_cores},       {"cpu_us_per_frame", 1e6 * r.server.cpu_s_per_frame},
      {"rss_mb_start", r.server.rss_mb_start}, {"rss_mb_end", r.server.rss_mb_end},
      {"rss_mb_peak", r.server.rss_mb_peak},   {"anon_huge_mb_end", r.server.anon_huge_mb_end}};
  j["loadgen_cpu_cores"] = r.loadgen_cpu_cores;
  j["loadgen_cpus"] = r.loadgen_cpus;
  j["machine_cpus"] = r.machine_cpus;
  j["machine"] = {{"sampled", r.machine.sampled},
                  {"cpus", r.machine.cpus},
                  {"busy_cores", r.machine.busy_cores},
                  {"other_cores", r.machine.other_cores},
                  {"others_own_cores", r.machine.others_own_cores},
                  {"steal_cores", r.machine.steal_cores},
                  {"kdamond_cpu_s", r.machine.kdamond_cpu_s}};
  j["host_probe"] = {{"ran", r.host_probe.ran},
                     {"not_run_reason", r.host_probe.not_run_reason},
                     {"period_ms", r.host_probe.period_ms},
                     {"threshold_ms", r.host_probe.threshold_ms},
                     {"cpus", r.host_probe.cpus},
                     {"wakeups", r.host_probe.wakeups},
                     {"late_count", r.host_probe.late_count},
                     {"late_total_ms", r.host_probe.late_total_ms},
                     {"max_late_ms", r.host_probe.max_late_ms},
                     {"work_us_p50", r.host_probe.work_us_p50},
                     {"work_us_p99", r.host_probe.work_us_p99}};
  j["loadavg_1min"] = {{"start", r.loadavg_start}, {"end", r.loadavg_end}};
  if (baseline != nullptr) {
    const Ratios q = Compare(r, *baseline);
    j["vs_baseline"] = {{"baseline_label", baseline->options.label},
                        {"baseline_server_mode", baseline->server_mode},
                        {"baseline_achieved_fps", baseline->achieved_fps},
                        {"baseline_rtt", LatencyJson(baseline->rtt)},
                        {"throughput_ratio", q.throughput},
                        {"rtt_p50_ratio", q.p50},
                        {"rtt_p90_ratio", q.p90},
                        {"rtt_p99_ratio", q.p99},
                        {"rtt_p99_9_ratio", q.p999},
                        {"rtt_from_schedule_p99_ratio", q.sched_p99},
                        {"cautions", ComparabilityCautions(r, *baseline)}};
    if (const auto p99 = P99Interval(r, *baseline)) {
      j["vs_baseline"]["rtt_p99_ratio_interval"] = {{"level", p99->level},
                                                    {"low", p99->low},
                                                    {"high", p99->high},
                                                    {"turn_pairs", p99->turn_pairs},
                                                    {"resamples", p99->resamples}};
    }
  }
  return j.dump(2) + "\n";
}

std::vector<TurnPair> TurnPairsOf(const LoadReport& r, const LoadReport& baseline) {
  const std::vector<Histogram>& a = r.turn_rtt_histograms;
  const std::vector<Histogram>& b = baseline.turn_rtt_histograms;
  std::vector<TurnPair> pairs;
  if (a.size() != b.size() || a.size() < 2) return pairs;
  for (size_t i = 0; i < a.size(); ++i) pairs.push_back({&a[i], &b[i]});
  return pairs;
}

absl::StatusOr<LoadReport> ParseReportJson(const std::string& text, const std::string& source) {
  // nlohmann reports errors by exception; none may leave this function.
  try {
    const json j = json::parse(text);
    LoadReport r;
    r.options.label = j.value("label", std::string());
    r.options.target = j.at("options").value("target", std::string());
    if (const auto il = j.find("interleave"); il != j.end() && il->is_object()) {
      r.interleave.on = true;
      r.interleave.with_label = il->value("with_label", std::string());
      r.interleave.with_target = il->value("with_target", std::string());
      r.interleave.slice_s = il->value("slice_s", 0.0);
      r.interleave.settle_s = il->value("settle_s", 0.0);
      r.interleave.turns = il->value("turns", 0);
      r.interleave.position = il->value("position", 0);
      r.interleave.span_s = il->value("span_s", 0.0);
    }
    r.options.mode = j.at("options").value("mode", std::string("open")) == "closed"
                         ? Mode::kClosedLoop
                         : Mode::kOpenLoop;
    r.options.read_with_write = j.at("options").value("read_with_write", false);
    r.server_mode = j.value("server_mode", std::string());
    r.achieved_fps = j.at("achieved_fps").get<double>();
    r.offered_fps = j.value("offered_fps", 0.0);
    r.total_errors = j.value("total_errors", int64_t{0});
    r.measured_window_s = j.value("measured_window_s", 0.0);
    r.rtt = LatencyFromJson(j.at("latency_ms").at("rtt"));
    r.rtt_scheduled = LatencyFromJson(j.at("latency_ms").at("rtt_from_schedule"));
    // What ComparabilityCautions reads; reports from before these fields
    // existed have none, and get no cautions.
    if (const auto h = j.find("host_probe"); h != j.end() && h->is_object()) {
      r.host_probe.ran = h->value("ran", false);
      r.host_probe.max_late_ms = h->value("max_late_ms", 0.0);
      r.host_probe.late_total_ms = h->value("late_total_ms", 0.0);
      r.host_probe.cpus = h->value("cpus", 0);
      r.host_probe.work_us_p50 = h->value("work_us_p50", 0.0);
      r.host_probe.work_us_p99 = h->value("work_us_p99", 0.0);
    }
    if (const auto sv = j.find("server"); sv != j.end() && sv->is_object()) {
      r.server.sampled = sv->value("sampled", false);
      r.server.cpu_s_per_frame = 1e-6 * sv->value("cpu_us_per_frame", 0.0);
    }
    if (const auto m = j.find("machine"); m != j.end() && m->is_object()) {
      r.machine.sampled = m->value("sampled", false);
      r.machine.other_cores = m->value("other_cores", 0.0);
      r.machine.others_own_cores = m->value("others_own_cores", -1.0);
    }
    if (const auto h = j.find("histograms"); h != j.end() && h->contains("rtt_by_turn")) {
      for (const json& t : h->at("rtt_by_turn"))
        r.turn_rtt_histograms.push_back(HistogramFromJson(t));
    }
    r.loadgen_cpus = j.value("loadgen_cpus", std::vector<int>());
    r.machine_cpus = j.value("machine_cpus", std::vector<int>());
    return r;
  } catch (const json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": not a loadgen report: ", e.what()));
  }
}

}  // namespace handlift::loadgen
