// handlift-loadgen: N concurrent sessions of synthetic users streaming 2D
// keypoints to a handlift server, measuring what a device would see.
//
// Open loop (default): every session sends at a fixed rate on a fixed
// schedule, whatever the server does; latency is measured both from the
// moment a frame was handed to gRPC and from the moment it was SCHEDULED, so
// a stalled server or a stalled generator (coordinated omission) shows up in
// the second. Closed loop: every session keeps `window` frames in flight and
// sends the next as soon as one is answered — the saturation throughput.
//
// Runs on gRPC's completion-queue API: one scheduler thread, `pollers`
// threads that each own a completion queue and handle its streams' events
// directly, and gRPC's own few threads, so the generator stays small next to
// the server on the same machine (its own CPU use is reported).
#ifndef HANDLIFT_BENCH_LOADGEN_LOADGEN_H_
#define HANDLIFT_BENCH_LOADGEN_LOADGEN_H_

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "loadgen/histogram.h"
#include "loadgen/turn_bootstrap.h"

namespace handlift::loadgen {

enum class Mode { kOpenLoop, kClosedLoop };
enum class HandMix { kRight, kLeft, kMixed };

struct LoadgenOptions {
  std::string target = "127.0.0.1:50051";  // host:port of the server
  std::string label;                       // names the run in the report ("service", "echo")
  int sessions = 10;
  Mode mode = Mode::kOpenLoop;
  double rate_hz = 60;  // per session (open loop); also the synthetic motion's frame rate
  int window = 1;       // frames in flight per session (closed loop)
  // Frames scheduled in the first warmup_s are not measured. With
  // warmup_until_calibrated, the measured window starts only when every
  // session has finished calibrating (or at warmup_max_s).
  double warmup_s = 5;
  bool warmup_until_calibrated = false;
  double warmup_max_s = 120;
  // Session i starts streaming ramp_s * i / sessions after the first (0: all
  // at once). The warm-up counts from the first session's start.
  double ramp_s = 0;
  double duration_s = 10;  // the measured window
  double drain_s = 5;      // after the window: wait this long for replies
  int channels = 4;        // HTTP/2 connections; sessions round-robin over them
  int pollers = 1;         // completion-queue threads; sessions round-robin over them
  uint64_t seed = 1;       // session i is synthetic user seed + i
  double noise_px = 1.0;   // N(0, noise^2) on every keypoint
  bool all_joints = true;  // all 21 joints, else the paper's 11
  HandMix hands = HandMix::kMixed;
  int sequence_frames = 300;     // synthetic frames per user, played back and forth
  int calibration_frames = 0;    // per session; 0 = the server's default
  std::string user_prefix;       // user ids are prefix + i; "" = a unique per-run prefix
  int max_client_queue = 1000;   // per-session unsent frames before the oldest is dropped
  // > 0: sample this process's CPU and RSS from /proc. The server then runs
  // on this machine, so its wall-clock stamps can be compared with ours and
  // one-way latencies are reported.
  int server_pid = 0;
  double open_timeout_s = 10;
  // > 0: one real-time thread per CPU wakes this often during the measured
  // window and counts wake-ups at least host_probe_threshold_ms late
  // (host_probe.h): the time the host did not run this VM's CPUs, which
  // steal time may not show. Needs SCHED_FIFO (root); refused, the report
  // says so and the run goes on. Costs ~1000 context switches a second
  // at the default 2 ms on 2 CPUs.
  double host_probe_ms = 2;
  double host_probe_threshold_ms = 1;
  // Non-empty: every thread of the process runs on these CPUs only
  // (affinity.h) for the run, and afterwards on the CPUs the calling thread
  // had at its start (a thread pinned elsewhere before is not). The host probe
  // still watches every CPU the process had at the start. On a machine
  // shared with the server, this keeps the generator's wake-ups off the
  // server's other CPUs (docs/performance.md, session 18).
  std::vector<int> cpus;
  // After a reply that leaves no frame unanswered, arm the stream's next
  // read only with its next write. gRPC 1.51 sends a stream's flow-control
  // update (WINDOW_UPDATE) as soon as a read is pending after a message was
  // consumed; armed at once, as a reader loop does (and the client library
  // did until session 22), it leaves in a segment of its own, which the
  // server reads and wakes for separately. Armed with the write, it rides in
  // the frame's segment. On by default since session 22, because the client
  // library arms its reads so: the generator loads the server as a fleet of
  // its devices does. false (--read-at-once) is the old reader loop's load
  // (docs/performance.md, sessions 20 and 22).
  bool read_with_write = true;
  // Keep a record of every frame scheduled in the measured window
  // (LoadReport::frames, 64 bytes each: 46 MB for 200 sessions x 60 Hz x 60 s).
  bool record_frames = false;
};

// Latency summary of one histogram, milliseconds.
struct LatencySummary {
  int64_t count = 0;
  double mean_ms = 0, p50_ms = 0, p90_ms = 0, p99_ms = 0, p999_ms = 0, max_ms = 0;
  static LatencySummary Of(const Histogram& h);
};

// One slice of the measured window, by the frames' scheduled send times: is
// a tail spread over the whole window (steady queueing) or held by a few
// slices (a stall)?
struct IntervalSummary {
  double start_s = 0;             // from the window's start
  LatencySummary rtt_scheduled;   // round trip from the scheduled send
  LatencySummary to_server;       // send -> server receive (with server_pid)
  double send_lag_max_ms = 0;     // the generator's own lateness
  double server_time_max_ms = 0;  // server receive -> send
  // Of this slice's replies: how many took longer than the whole window's
  // p99 from the scheduled send.
  int64_t over_window_p99 = 0;
  // How late the probe's worst wake-up due in this slice was, if at least
  // the threshold; 0 if none was that late; -1 if the probe did not run.
  double host_late_max_ms = -1;
};

// One frame of the measured window (LoadgenOptions::record_frames). Times in
// ns from the window's start on the generator's steady clock; the server's
// two stamps are its wall clock mapped onto that clock by the offset at
// send, so they mean something only when the server shares the machine
// (server_pid), and are -1 otherwise or if the frame was not answered.
struct FrameRecord {
  int32_t session = 0;
  int32_t status_code = 0;  // the reply's google.rpc code; -1 unanswered
  uint64_t seq = 0;
  int64_t scheduled_ns = 0, sent_ns = 0, server_receive_ns = -1, server_send_ns = -1,
          received_ns = -1;
  bool tracked = false;
};

struct ServerUsage {
  bool sampled = false;
  double cpu_s = 0;              // user + system over the measured window
  // Interleaved: over the server's turns, their settling starts included.
  double cpu_s_per_frame = 0;    // cpu_s / answered frames in the window
  double cpu_cores = 0;          // cpu_s / window length
  double rss_mb_start = 0, rss_mb_end = 0, rss_mb_peak = 0;  // VmRSS, VmHWM
  // Of rss_mb_end, anonymous memory on transparent huge pages (the lookup
  // tables' chunks, core/src/table_memory.h); -1 if unreadable.
  double anon_huge_mb_end = -1;
};

// The whole machine over the measured window, to tell a clean measurement
// from one shared with other work.
struct MachineUsage {
  bool sampled = false;
  double cpus = 0;         // CPUs /proc/stat lists
  double busy_cores = 0;   // cpus minus idle and iowait time / window (MachineSample)
  double other_cores = 0;  // busy_cores minus the server's (if sampled) and the generator's
  // The other processes' CPU from their own accounts (OtherProcessesCpuS:
  // everything but the generator and the servers sampled), -1 if unread.
  // other_cores, from idle time, read up to 0.4 cores below it in open-loop
  // windows on this project's machine and 0.1 above it in closed-loop ones
  // (docs/performance.md, session 24); the "other processes" caution goes by
  // this one where it was read.
  double others_own_cores = -1;
  double steal_cores = 0;  // time the hypervisor ran something else
  // The kernel's DAMON threads (kdamond.N), -1 if none runs. Their periodic
  // bursts of CPU reach open-loop tails on small machines (docs/performance.md).
  double kdamond_cpu_s = -1;
};

// What the host probe saw over the measured window (LoadgenOptions::host_probe_ms).
struct HostProbeSummary {
  bool ran = false;
  std::string not_run_reason;  // when asked for but refused (no SCHED_FIFO)
  double period_ms = 0, threshold_ms = 0;
  int cpus = 0;
  int64_t wakeups = 0;
  int64_t late_count = 0;    // at least threshold_ms late
  double late_total_ms = 0;  // their lateness summed
  double max_late_ms = 0;    // of every wake-up
  // Interleaved (InterleaveSummary), the three figures above are of the
  // wake-ups due in this server's measured turns, and max_late_ms only of
  // those at least threshold_ms late (0: none was); the rest are the span's.
  // The probe's fixed work unit (HostProbeResult::work), microseconds.
  double work_us_p50 = 0, work_us_p99 = 0;
};

// A second server measured in the same run as LoadgenOptions::target
// (RunInterleaved): the generator keeps both sets of sessions open and
// sends the one schedule to each server in turn, slice_s at a time, so that
// both are measured while the machine is the same. On this machine the
// host's speed drifts over tens of seconds, by more than the lift's cost:
// windows measured one after the other compare two different machines
// (docs/performance.md, session 23).
struct InterleaveOptions {
  std::string target;          // host:port of the other server (normally the echo)
  std::string label = "echo";  // names its report
  int server_pid = 0;          // as LoadgenOptions::server_pid, for the other server
  double slice_s = 5;          // how long each server's turn lasts
  // The first settle_s of every turn is not measured, for either server:
  // the streams of a server idle for slice_s start again on cold caches and
  // sleeping threads, which continuous traffic never does.
  double settle_s = 0.1;
};

// How a report's window was shared with another server's (RunInterleaved).
struct InterleaveSummary {
  bool on = false;
  std::string with_label, with_target;  // the other server
  double slice_s = 0, settle_s = 0;
  int turns = 0;      // this server's turns in the measured window (the other's as many)
  int position = 0;   // 0: this server's turn comes first in every pair of turns
  double span_s = 0;  // the measured window from its first turn's start to the last's end
};

struct LoadReport {
  LoadgenOptions options;
  InterleaveSummary interleave;
  std::string server_mode;  // "echo" if every session answered with lift_time_us 0 and no calibration
  double measured_window_s = 0;
  double warmup_used_s = 0;  // when the measured window started, s after the first frame
  // The same instant on CLOCK_MONOTONIC (steady_clock here), to line the
  // window's times up with system traces (perf -k CLOCK_MONOTONIC).
  int64_t window_start_monotonic_ns = 0;
  int sessions_opened = 0;
  int64_t frames_sent = 0;        // whole run
  int64_t frames_answered = 0;    // whole run, any status
  int64_t window_sent = 0;        // scheduled inside the measured window
  // Interleaved: scheduled inside the window's span but in the other
  // server's turns. 0 unless the turns are broken: the open loop sends each
  // frame to the server whose turn it is, the closed loop refills only in its
  // own.
  int64_t window_sent_off_turn = 0;
  int64_t window_answered_ok = 0;
  // Of those: lifted by tracking the previous pose (POSE_FLAG_TRACKED; the
  // cheap path), and lifted with the default start profile because the
  // session had not calibrated yet. Both explain a service's cost per frame.
  int64_t window_ok_tracked = 0;
  int64_t window_ok_start_profile = 0;
  double offered_fps = 0;         // window_sent / window
  double achieved_fps = 0;        // window_answered_ok / window
  // Frames without a reply, inferred from the reply sequence numbers
  // (a later frame answered first), and the server's own count
  // (sum over sessions of the last PoseOut.frames_dropped).
  int64_t frames_skipped_by_server = 0;
  int64_t frames_dropped_reported = 0;
  int64_t frames_unanswered_at_end = 0;  // still pending after the drain
  int64_t client_queue_dropped = 0;      // open loop: the generator's own overflow
  // "open/CODE", "stream/CODE", "frame/CODE" -> count.
  std::map<std::string, int64_t> errors;
  int64_t total_errors = 0;
  LatencySummary rtt;            // measured window, from the actual send
  LatencySummary rtt_scheduled;  // measured window, from the scheduled send
  LatencySummary warmup_rtt;     // warm-up, from the actual send
  LatencySummary send_lag;       // actual send - scheduled send (generator health)
  LatencySummary server_time;    // server_send - server_receive, measured window
  // One way, from the wall clocks of generator and server; only with
  // options.server_pid (they share the clock), else empty.
  LatencySummary to_server;    // server_receive - send
  LatencySummary from_server;  // receive - server_send
  Histogram rtt_histogram, rtt_scheduled_histogram;
  // Interleaved: rtt_histogram split by this server's measured turns, in
  // order (interleave.turns of them; they sum to rtt_histogram). Turn i of
  // both servers' reports lie next to each other in time, the pair that
  // PairedTurnBootstrap (turn_bootstrap.h) resamples. Empty otherwise.
  std::vector<Histogram> turn_rtt_histograms;
  // The measured window in slices of interval_s (1 s; longer for windows
  // over 600 s, so there are at most 600), in order.
  double interval_s = 0;
  std::vector<IntervalSummary> intervals;
  // With options.record_frames: every frame scheduled in the window that was
  // sent, by session, then seq. Not in the JSON (see FramesCsv).
  std::vector<FrameRecord> frames;
  // Calibration: sessions that started CALIBRATING and later reported
  // TRACKING with a CALIBRATED profile, and the seconds from their first
  // frame to the first such reply.
  int sessions_calibrating = 0;
  int sessions_calibrated = 0;
  int sessions_calibration_failed = 0;  // TRACKING, but not with a calibrated profile
  std::vector<double> calibration_times_s;
  ServerUsage server;
  double loadgen_cpu_cores = 0;  // the generator's own CPU over the window
  // The CPUs the generator's threads ran on, and those the process had at
  // the start (equal unless LoadgenOptions::cpus confined them).
  std::vector<int> loadgen_cpus, machine_cpus;
  MachineUsage machine;
  HostProbeSummary host_probe;
  double loadavg_start = 0, loadavg_end = 0;
};

// Runs one load test. Errors: InvalidArgument for bad options (naming the
// option); Unavailable if no session could be opened. Per-frame and
// per-session failures are counted in the report, not returned.
absl::StatusOr<LoadReport> RunLoad(const LoadgenOptions& options);

// The same load against two servers in one run, their turns interleaved
// (InterleaveOptions): `options` describes the load and the first server,
// `other` the second, which gets the same synthetic users. Each server's
// measured turns add up to at least options.duration_s; the warm-up
// (options.warmup_s, warmup_until_calibrated for whichever server
// calibrates) alternates too, and the window starts with the other
// server's turn. Reports: [0] for options.target, [1] for other.target. In
// both, the machine's and the generator's figures cover the whole span
// (both servers' turns), the host probe's late wake-ups only the server's
// own turns (HostProbeSummary), and measured_window_s is the server's own
// measured time. Errors: as RunLoad(); InvalidArgument also for
// a bad InterleaveOptions (naming the option), the same target twice, or
// options.ramp_s > 0.
absl::StatusOr<std::vector<LoadReport>> RunInterleaved(const LoadgenOptions& options,
                                                       const InterleaveOptions& other);

// The human summary, and the report as JSON (nlohmann; stable keys,
// documented in docs/performance.md). `baseline`, if given, is another
// run's report (normally the echo server's) and adds the service / baseline
// ratios for throughput and latency.
std::string HumanSummary(const LoadReport& r, const LoadReport* baseline = nullptr);
std::string ReportJson(const LoadReport& r, const LoadReport* baseline = nullptr);
// The frame records as CSV, milliseconds, one header line.
std::string FramesCsv(const LoadReport& r);
// Reads back the parts of a JSON report that comparisons need.
absl::StatusOr<LoadReport> ParseReportJson(const std::string& text, const std::string& source);
// Why a service / baseline ratio may say more about the machine (or the
// generator) than about the server: a host pause of 20 ms or more in either
// window (the probe's worst late wake-up; a quiet window's is a few ms), the
// host holding the CPUs for 0.25 % or more of either window (the probe's
// late wake-ups summed per CPU; quiet windows stay under 0.04 %), 0.1
// cores or more of other processes in either, the generator on different
// CPUs or arming its reads differently (read_with_write) in the two, the
// host running the CPUs 10 % or more slower in one (the probe's work unit
// p50; the service's own load makes ~5 %), the service needing no more
// server CPU per frame than the echo, or one window's work unit p99 at least
// 5 us and 5 times the other's. Empty when none applies or nothing was
// measured.
std::vector<std::string> ComparabilityCautions(const LoadReport& r, const LoadReport& baseline);
// The two reports' measured turns paired by index (turn_rtt_histograms), for
// PairedTurnBootstrap: empty unless both hold the same number of turns, at
// least 2. The pointers are into the reports, which must outlive them.
std::vector<TurnPair> TurnPairsOf(const LoadReport& r, const LoadReport& baseline);

}  // namespace handlift::loadgen

#endif  // HANDLIFT_BENCH_LOADGEN_LOADGEN_H_
