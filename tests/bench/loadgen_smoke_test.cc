// A short handlift-loadgen run against a spawned handlift-server on
// 127.0.0.1 (ephemeral port, memory store): a few sessions for a few
// seconds, open and closed loop. Asserts no errors, every session finished
// calibrating with a calibrated profile, the schedule was kept and the
// report is complete; also the echo baseline and the report's JSON round
// trip.
#include <dirent.h>
#include <sched.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "absl/strings/ascii.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client_test_util.h"
#include "loadgen/affinity.h"
#include "loadgen/histogram.h"
#include "loadgen/loadgen.h"
#include "scoped_temp_dir.h"

namespace handlift::loadgen {
namespace {

// handlift-loadgen's exit code (-1 past 120 s) and output (stderr too) for `args`.
std::pair<int, std::string> RunLoadgen(std::vector<std::string> args) {
  args.insert(args.begin(), HANDLIFT_LOADGEN_BINARY);
  std::string out;
  const int code = client::testing::RunCommand(args, std::chrono::seconds(120), &out);
  return {code, out};
}

using client::testing::SpawnedServer;

LoadgenOptions Smoke(const SpawnedServer& s) {
  LoadgenOptions o;
  o.target = s.target();
  o.sessions = 4;
  o.rate_hz = 30;
  o.warmup_s = 1;
  o.warmup_until_calibrated = true;
  o.warmup_max_s = 30 * HANDLIFT_TEST_TIME_SCALE;  // calibrations finish first
  o.duration_s = 2;
  o.drain_s = 5;
  o.channels = 2;
  o.sequence_frames = 120;
  o.calibration_frames = 45;
  o.server_pid = s.pid();
  return o;
}

TEST(LoadgenSmokeTest, OpenLoopNoErrorsAndEveryoneCalibrates) {
  std::string server_error;
  const auto server = SpawnedServer::Start({}, &server_error);
  ASSERT_NE(server, nullptr) << server_error;
  LoadgenOptions o = Smoke(*server);
  o.label = "service";
  o.record_frames = true;
  auto r = RunLoad(o);
  ASSERT_TRUE(r.ok()) << r.status();
  SCOPED_TRACE(HumanSummary(*r));
  EXPECT_EQ(r->total_errors, 0);
  EXPECT_EQ(r->sessions_opened, 4);
  EXPECT_EQ(r->sessions_calibrating, 4);
  EXPECT_EQ(r->sessions_calibrated, 4);
  EXPECT_EQ(r->calibration_times_s.size(), 4u);
  EXPECT_EQ(r->server_mode, "service");
  // The measured window started after calibration and ran its length.
  EXPECT_GE(r->warmup_used_s, 1.0);
  EXPECT_NEAR(r->measured_window_s, 2.0, 0.3);
  EXPECT_TRUE(r->turn_rtt_histograms.empty());  // turns only when interleaved
  // 4 x 30 Hz offered; at this load everything is answered.
  EXPECT_NEAR(r->offered_fps, 120, 15);
  EXPECT_GT(r->achieved_fps, 0.9 * r->offered_fps);
  EXPECT_EQ(r->frames_unanswered_at_end, 0);
  // Every session had calibrated before the window, and smooth synthetic
  // motion at 1 px noise is mostly tracked.
  EXPECT_EQ(r->window_ok_start_profile, 0);
  EXPECT_GT(r->window_ok_tracked, r->window_answered_ok / 2);
  EXPECT_LE(r->window_ok_tracked, r->window_answered_ok);
  EXPECT_GT(r->rtt.count, 150);
  EXPECT_GT(r->rtt.p50_ms, 0);
  EXPECT_LE(r->rtt.p50_ms, r->rtt.p99_ms);
  EXPECT_LE(r->rtt.p99_ms, r->rtt.max_ms);
  // From the schedule is never shorter than from the send.
  EXPECT_GE(r->rtt_scheduled.p50_ms, r->rtt.p50_ms);
  // Same host: the round trip splits into its one-way legs and the server's
  // own time, each shorter than the whole.
  EXPECT_EQ(r->to_server.count, r->rtt.count);
  EXPECT_EQ(r->from_server.count, r->rtt.count);
  EXPECT_GT(r->to_server.p50_ms, 0);
  EXPECT_LE(r->to_server.p50_ms, r->rtt.p50_ms);
  EXPECT_LE(r->from_server.p50_ms, r->rtt.p50_ms);
  EXPECT_TRUE(r->server.sampled);
  EXPECT_GT(r->server.cpu_s_per_frame, 0);
  // The machine's CPUs are all accounted, and the server and the generator
  // are part of its busy time. /proc/stat counts in 10 ms ticks and idle
  // CPUs' counters lag, so over this 2 s window it may run ~0.1 cores short
  // of getrusage's exact figure (0.05 seen over 3 s).
  ASSERT_TRUE(r->machine.sampled);
  EXPECT_NEAR(r->machine.cpus, static_cast<double>(sysconf(_SC_NPROCESSORS_ONLN)), 0.2);
  EXPECT_LE(r->machine.busy_cores, r->machine.cpus + 0.05);
  EXPECT_GE(r->machine.busy_cores + 0.2, r->server.cpu_cores + r->loadgen_cpu_cores);
  EXPECT_NEAR(r->machine.other_cores,
              r->machine.busy_cores - r->server.cpu_cores - r->loadgen_cpu_cores, 1e-9);
  EXPECT_GE(r->machine.steal_cores, 0);
  // Read from every process's own account: at least none, at most every CPU
  // less the server's and the generator's.
  EXPECT_GE(r->machine.others_own_cores, 0);
  EXPECT_LE(r->machine.others_own_cores + r->server.cpu_cores + r->loadgen_cpu_cores,
            r->machine.cpus + 0.05);
  EXPECT_TRUE(r->machine.kdamond_cpu_s == -1 || r->machine.kdamond_cpu_s >= 0);
  EXPECT_GT(r->server.rss_mb_end, 1);
  // smaps_rollup is there on every kernel since 4.14.
  EXPECT_GE(r->server.anon_huge_mb_end, 0);
  EXPECT_LE(r->server.anon_huge_mb_end, r->server.rss_mb_end);

  // The window in 1 s slices holds every measured reply, and the slices'
  // counts over the window's p99 add up to the window's.
  ASSERT_EQ(r->intervals.size(), 2u);
  EXPECT_DOUBLE_EQ(r->interval_s, 1.0);
  int64_t in_slices = 0, over = 0;
  for (const IntervalSummary& i : r->intervals) {
    in_slices += i.rtt_scheduled.count;
    over += i.over_window_p99;
    EXPECT_EQ(i.to_server.count, i.rtt_scheduled.count);
    EXPECT_LE(i.rtt_scheduled.max_ms, r->rtt_scheduled.max_ms);
    EXPECT_GE(i.send_lag_max_ms, 0);
    EXPECT_GT(i.server_time_max_ms, 0);
    // The host probe ran (root) or said why not; each slice's figure is
    // within the window's.
    if (r->host_probe.ran) {
      EXPECT_GE(i.host_late_max_ms, 0);
      EXPECT_LE(i.host_late_max_ms, r->host_probe.max_late_ms);
    } else {
      EXPECT_EQ(i.host_late_max_ms, -1);
    }
  }
  if (r->host_probe.ran) {
    // 2 ms a CPU over the 2 s window, ~1000 each.
    EXPECT_EQ(r->host_probe.cpus, static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN)));
    EXPECT_GT(r->host_probe.wakeups, 200 * r->host_probe.cpus);
    EXPECT_LE(r->host_probe.wakeups, 1100 * r->host_probe.cpus);
    EXPECT_LE(r->host_probe.late_count, r->host_probe.wakeups);
    EXPECT_DOUBLE_EQ(r->host_probe.period_ms, 2);
    EXPECT_DOUBLE_EQ(r->host_probe.threshold_ms, 1);
    EXPECT_GT(r->host_probe.work_us_p50, 0);
    EXPECT_LE(r->host_probe.work_us_p50, r->host_probe.work_us_p99);
    EXPECT_NE(HumanSummary(*r).find("host probe (a real-time thread per CPU, every 2 ms)"),
              std::string::npos);
  } else {
    EXPECT_FALSE(r->host_probe.not_run_reason.empty());
    EXPECT_NE(HumanSummary(*r).find("host probe: not run: "), std::string::npos);
  }
  EXPECT_EQ(in_slices, r->rtt_scheduled.count);
  EXPECT_LE(over, r->rtt_scheduled.count / 100);
  EXPECT_DOUBLE_EQ(r->intervals[1].start_s, 1.0);

  // One record per measured frame sent, by session then seq, each answered
  // one in time order through the server (clocks mapped to within 1 ms).
  EXPECT_EQ(static_cast<int64_t>(r->frames.size()), r->window_sent);
  int64_t answered_ok = 0;
  for (size_t k = 0; k < r->frames.size(); ++k) {
    const FrameRecord& f = r->frames[k];
    if (k > 0) {
      const FrameRecord& p = r->frames[k - 1];
      ASSERT_TRUE(p.session < f.session || (p.session == f.session && p.seq < f.seq)) << k;
    }
    ASSERT_GE(f.scheduled_ns, 0);
    ASSERT_LT(f.scheduled_ns, 2'100'000'000);
    ASSERT_LE(f.scheduled_ns, f.sent_ns);
    if (f.status_code < 0) continue;
    if (f.status_code == 0) ++answered_ok;
    EXPECT_LE(f.sent_ns, f.server_receive_ns + 1'000'000) << k;
    EXPECT_LE(f.server_receive_ns, f.server_send_ns) << k;
    EXPECT_LE(f.server_send_ns, f.received_ns + 1'000'000) << k;
  }
  EXPECT_EQ(answered_ok, r->window_answered_ok);
  const std::string csv = FramesCsv(*r);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'),
            static_cast<std::ptrdiff_t>(r->frames.size() + 1));
  EXPECT_EQ(csv.rfind("session,seq,status_code,tracked,scheduled_ms,", 0), 0u);

  // The JSON report reads back the figures a comparison needs.
  auto back = ParseReportJson(ReportJson(*r), "report");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_DOUBLE_EQ(back->achieved_fps, r->achieved_fps);
  EXPECT_DOUBLE_EQ(back->rtt.p99_ms, r->rtt.p99_ms);
  EXPECT_EQ(back->options.label, "service");
}

TEST(LoadgenSmokeTest, ClosedLoopAgainstEcho) {
  std::string echo_error;
  const auto echo = SpawnedServer::Start({"--echo"}, &echo_error);
  ASSERT_NE(echo, nullptr) << echo_error;
  LoadgenOptions o = Smoke(*echo);
  o.mode = Mode::kClosedLoop;
  o.window = 2;
  o.pollers = 2;  // streams spread over two completion queues
  o.warmup_until_calibrated = false;
  o.label = "echo";
  auto e = RunLoad(o);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->total_errors, 0);
  EXPECT_EQ(e->server_mode, "echo");
  EXPECT_EQ(e->sessions_calibrating, 0);
  EXPECT_EQ(e->window_ok_tracked, 0);  // nothing is lifted
  EXPECT_GT(e->achieved_fps, 200);  // far above any open-loop rate here
  const std::string with_ratio = HumanSummary(*e, &*e);
  EXPECT_NE(with_ratio.find("throughput 1.000x"), std::string::npos) << with_ratio;
}

// With reads armed only with writes (the default, as the client library
// arms them), every frame is still answered as it comes, in both loops, and
// every stream still finishes when the run ends: a read left unarmed would
// hold the replies back, or strand the server's end of the stream. Reads
// re-armed at once (--read-at-once) lose nothing either.
TEST(LoadgenSmokeTest, ReadsArmedWithWritesLoseNoReply) {
  std::string echo_error;
  const auto echo = SpawnedServer::Start({"--echo"}, &echo_error);
  ASSERT_NE(echo, nullptr) << echo_error;
  EXPECT_TRUE(LoadgenOptions().read_with_write);
  for (const bool with_writes : {true, false}) {
    for (const Mode mode : {Mode::kOpenLoop, Mode::kClosedLoop}) {
      SCOPED_TRACE(with_writes ? "armed with writes" : "re-armed at once");
      LoadgenOptions o = Smoke(*echo);
      o.mode = mode;
      o.warmup_until_calibrated = false;
      o.read_with_write = with_writes;
      o.label = "echo";
      auto r = RunLoad(o);
      ASSERT_TRUE(r.ok()) << r.status();
      EXPECT_EQ(r->total_errors, 0);
      EXPECT_GT(r->frames_sent, 0);
      EXPECT_EQ(r->frames_answered, r->frames_sent);
      EXPECT_EQ(r->frames_unanswered_at_end, 0);
      // Replies read as they come, not held back until the half-close arms
      // the read: an echo on loopback answers in well under a millisecond.
      EXPECT_LT(r->rtt.p50_ms, 100);
      EXPECT_NE(
          HumanSummary(*r).find(with_writes ? "reads armed with writes" : "reads re-armed at once"),
          std::string::npos);
    }
  }
}

// Every thread of this process and the CPUs it may run on, from /proc.
std::vector<std::pair<std::string, std::string>> ThreadCpus() {
  std::vector<std::pair<std::string, std::string>> out;
  DIR* dir = opendir("/proc/self/task");
  if (dir == nullptr) return out;
  while (const dirent* e = readdir(dir)) {
    if (e->d_name[0] == '.') continue;
    std::ifstream status(std::string("/proc/self/task/") + e->d_name + "/status");
    std::string line;
    while (std::getline(status, line)) {
      if (line.rfind("Cpus_allowed_list:", 0) == 0) {
        out.emplace_back(e->d_name, std::string(absl::StripAsciiWhitespace(line.substr(18))));
      }
    }
  }
  closedir(dir);
  return out;
}

TEST(LoadgenSmokeTest, ConfinedToOneCpuEveryThreadRunsThereAndGetsItsCpusBack) {
  const absl::StatusOr<std::vector<int>> all = AllowedCpus();
  ASSERT_TRUE(all.ok()) << all.status();
  if (all->size() < 2) GTEST_SKIP() << "one CPU: nothing to confine to";
  std::string echo_error;
  const auto echo = SpawnedServer::Start({"--echo"}, &echo_error);
  ASSERT_NE(echo, nullptr) << echo_error;
  LoadgenOptions o = Smoke(*echo);
  o.warmup_until_calibrated = false;
  o.host_probe_ms = 0;  // its threads pin themselves to every CPU
  o.cpus = {all->back()};
  o.label = "echo-confined";
  // Midway through the window, every thread of the process (gRPC's, the
  // generator's, this watcher) should be on the one CPU, including threads
  // that earlier tests' gRPC calls left running.
  std::vector<std::pair<std::string, std::string>> during;
  std::thread watcher([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(2000));
    during = ThreadCpus();
  });
  auto r = RunLoad(o);
  watcher.join();
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->total_errors, 0);
  EXPECT_EQ(r->loadgen_cpus, o.cpus);
  EXPECT_EQ(r->machine_cpus, *all);
  ASSERT_GT(during.size(), 3u);
  for (const auto& [tid, cpus] : during) {
    EXPECT_EQ(cpus, FormatCpuList(o.cpus)) << "thread " << tid;
  }
  // Afterwards the caller's threads have their CPUs back.
  EXPECT_EQ(*AllowedCpus(), *all);
  for (const auto& [tid, cpus] : ThreadCpus()) {
    EXPECT_EQ(cpus, FormatCpuList(*all)) << "thread " << tid;
  }
  const std::string summary = HumanSummary(*r);
  EXPECT_NE(summary.find("its threads confined to CPU " + FormatCpuList(o.cpus) + " of " +
                         FormatCpuList(*all)),
            std::string::npos)
      << summary;
  // The JSON keeps the placement (ComparabilityTest checks the caution it
  // makes when the two sides differ).
  auto back = ParseReportJson(ReportJson(*r), "report");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->loadgen_cpus, o.cpus);
  EXPECT_EQ(back->machine_cpus, *all);
}

// Every measured frame of `r` (interleaved, position `position` of two
// turns of slice_s) was scheduled in its own turn, after the turn's settling
// start.
void ExpectFramesInOwnTurns(const LoadReport& r) {
  const int64_t slice = static_cast<int64_t>(r.interleave.slice_s * 1e9);
  const int64_t settle = static_cast<int64_t>(r.interleave.settle_s * 1e9);
  const int64_t from = r.interleave.position * slice + settle;
  const int64_t to = (r.interleave.position + 1) * slice;
  ASSERT_FALSE(r.frames.empty());
  for (const FrameRecord& f : r.frames) {
    const int64_t offset = f.scheduled_ns % (2 * slice);
    ASSERT_GE(offset, from) << r.options.label << " frame " << f.session << "/" << f.seq;
    ASSERT_LT(offset, to) << r.options.label << " frame " << f.session << "/" << f.seq;
  }
}

// One open-loop schedule shared by the service and the echo in turns: each
// is measured only in its own turns, less their settling starts, for the
// measured time asked; both get every frame of their turns answered, the
// service calibrates everyone, and each report names the other.
TEST(LoadgenSmokeTest, InterleavedOpenLoopMeasuresEachServerInItsOwnTurns) {
  std::string service_error;
  const auto service = SpawnedServer::Start({}, &service_error);
  std::string echo_error;
  const auto echo = SpawnedServer::Start({"--echo"}, &echo_error);
  ASSERT_NE(service, nullptr) << service_error;
  ASSERT_NE(echo, nullptr) << echo_error;
  LoadgenOptions o = Smoke(*service);
  o.label = "service";
  o.record_frames = true;
  InterleaveOptions il;
  il.target = echo->target();
  il.server_pid = echo->pid();
  il.slice_s = 1;
  il.settle_s = 0.1;
  auto reports = RunInterleaved(o, il);
  ASSERT_TRUE(reports.ok()) << reports.status();
  ASSERT_EQ(reports->size(), 2u);
  const LoadReport& s = (*reports)[0];
  const LoadReport& e = (*reports)[1];
  SCOPED_TRACE(HumanSummary(e) + HumanSummary(s, &e));
  EXPECT_EQ(s.options.target, o.target);
  EXPECT_EQ(e.options.target, il.target);
  EXPECT_EQ(e.options.label, "echo");
  EXPECT_EQ(s.server_mode, "service");
  EXPECT_EQ(e.server_mode, "echo");
  EXPECT_EQ(s.total_errors + e.total_errors, 0);
  EXPECT_EQ(s.sessions_calibrated, 4);
  EXPECT_EQ(e.sessions_calibrating, 0);
  EXPECT_EQ(s.window_ok_start_profile, 0);
  // At least 2 s of measured time in 0.9 s measured turns: 3 turns each,
  // the echo's first, a 6 s span.
  for (const LoadReport* r : {&s, &e}) {
    EXPECT_TRUE(r->interleave.on);
    EXPECT_EQ(r->interleave.turns, 3);
    EXPECT_NEAR(r->measured_window_s, 2.7, 1e-9);
    EXPECT_NEAR(r->interleave.span_s, 6.0, 0.3);
    EXPECT_EQ(r->window_sent_off_turn, 0);
    // 4 x 30 Hz over its own measured time, all answered.
    EXPECT_NEAR(r->offered_fps, 120, 15);
    EXPECT_EQ(r->window_answered_ok, r->window_sent);
    EXPECT_EQ(r->frames_unanswered_at_end, 0);
    EXPECT_EQ(static_cast<int64_t>(r->frames.size()), r->window_sent);
    ExpectFramesInOwnTurns(*r);
    EXPECT_TRUE(r->server.sampled);
    EXPECT_GT(r->server.cpu_s_per_frame, 0);
    // Its round trips turn by turn, which add up to the window's.
    ASSERT_EQ(r->turn_rtt_histograms.size(), 3u);
    Histogram turns;
    for (const Histogram& t : r->turn_rtt_histograms) {
      EXPECT_GT(t.count(), 0);
      turns.Merge(t);
    }
    EXPECT_EQ(turns.count(), r->rtt_histogram.count());
    EXPECT_EQ(turns.sum_ns(), r->rtt_histogram.sum_ns());
    EXPECT_EQ(turns.Quantile(0.99), r->rtt_histogram.Quantile(0.99));
    // Its own turns' 1 s slices only, one a turn.
    ASSERT_EQ(r->intervals.size(), 3u);
    for (size_t k = 0; k < 3; ++k) {
      EXPECT_DOUBLE_EQ(r->intervals[k].start_s, 2.0 * k + r->interleave.position);
    }
  }
  EXPECT_EQ(e.interleave.position, 0);
  EXPECT_EQ(s.interleave.position, 1);
  EXPECT_EQ(s.interleave.with_target, il.target);
  EXPECT_EQ(s.interleave.with_label, "echo");
  EXPECT_EQ(e.interleave.with_label, "service");
  EXPECT_EQ(s.window_start_monotonic_ns, e.window_start_monotonic_ns);
  // Same span: the machine's figures are shared.
  EXPECT_DOUBLE_EQ(s.machine.busy_cores, e.machine.busy_cores);
  EXPECT_DOUBLE_EQ(s.loadgen_cpu_cores, e.loadgen_cpu_cores);
  EXPECT_NE(HumanSummary(s).find("interleaved with [echo] " + il.target + ": 3 turns of 1 s"),
            std::string::npos);
  // The p99 ratio comes with its spread over the pairs of turns.
  EXPECT_NE(HumanSummary(s, &e).find("p99 ratio's 90% interval over the 3 pairs of turns: "),
            std::string::npos);
  EXPECT_NE(ReportJson(s, &e).find("\"rtt_p99_ratio_interval\""), std::string::npos);

  // The reports read back as interleaved with each other, which is no
  // caution; against a report measured on its own, it is.
  auto s_back = ParseReportJson(ReportJson(s, &e), "service.json");
  auto e_back = ParseReportJson(ReportJson(e), "echo.json");
  ASSERT_TRUE(s_back.ok()) << s_back.status();
  ASSERT_TRUE(e_back.ok()) << e_back.status();
  EXPECT_TRUE(s_back->interleave.on);
  EXPECT_EQ(s_back->interleave.with_target, il.target);
  EXPECT_EQ(s_back->interleave.turns, 3);
  // The turns read back whole, so runs can be pooled (--pool-pair).
  ASSERT_EQ(s_back->turn_rtt_histograms.size(), 3u);
  ASSERT_EQ(e_back->turn_rtt_histograms.size(), 3u);
  for (size_t t = 0; t < 3; ++t) {
    const Histogram& was = s.turn_rtt_histograms[t];
    const Histogram& back = s_back->turn_rtt_histograms[t];
    EXPECT_EQ(back.count(), was.count());
    EXPECT_EQ(back.min_ns(), was.min_ns());
    EXPECT_EQ(back.max_ns(), was.max_ns());
    EXPECT_EQ(back.sum_ns(), was.sum_ns());
    EXPECT_EQ(back.Quantile(0.5), was.Quantile(0.5));
    EXPECT_EQ(back.Quantile(0.99), was.Quantile(0.99));
  }
  EXPECT_EQ(TurnPairsOf(*s_back, *e_back).size(), 3u);
  for (const std::string& c : ComparabilityCautions(*s_back, *e_back)) {
    EXPECT_EQ(c.find("not interleaved"), std::string::npos) << c;
  }
  LoadReport alone = *e_back;
  alone.interleave = InterleaveSummary();
  const std::vector<std::string> mixed = ComparabilityCautions(*s_back, alone);
  ASSERT_FALSE(mixed.empty());
  EXPECT_EQ(mixed[0],
            "the two windows were not interleaved with each other (service: interleaved with " +
                il.target + ", echo: on its own)");

  // Runs pooled from their reports on the command line: the same run twice
  // is its own p99 ratio over twice the pairs of turns; a report without
  // turns is refused by name.
  const ScopedTempDir tmp("handlift_loadgen_test");
  const std::string service_json = tmp.File("pool_service.json"),
                    echo_json = tmp.File("pool_echo.json"),
                    alone_json = tmp.File("pool_alone.json");
  std::ofstream(service_json) << ReportJson(s, &e);
  std::ofstream(echo_json) << ReportJson(e);
  LoadReport no_turns = e;
  no_turns.turn_rtt_histograms.clear();
  std::ofstream(alone_json) << ReportJson(no_turns);
  const std::string pair = service_json + "," + echo_json;
  const auto [code, out] = RunLoadgen({"--pool-pair", pair, "--pool-pair", pair});
  EXPECT_EQ(code, 0) << out;
  const double ratio = static_cast<double>(s.rtt_histogram.Quantile(0.99)) /
                       static_cast<double>(e.rtt_histogram.Quantile(0.99));
  EXPECT_NE(out.find("pooled over 2 runs, 6 pairs of turns"), std::string::npos) << out;
  EXPECT_NE(out.find(absl::StrFormat(", x%.3f; 90%% interval x", ratio)), std::string::npos) << out;
  const auto [refused, why] = RunLoadgen({"--pool-pair", service_json + "," + alone_json});
  EXPECT_EQ(refused, 1) << why;
  EXPECT_NE(why.find(alone_json + ": no pairs of turns"), std::string::npos) << why;
}

// Closed loop in turns between two echo servers: out of its turns a
// server's windows are not refilled, so nothing is sent to it then, and in
// them it runs at full speed.
TEST(LoadgenSmokeTest, InterleavedClosedLoopSendsOnlyInEachServersTurns) {
  std::string first_error;
  const auto first = SpawnedServer::Start({"--echo"}, &first_error);
  std::string second_error;
  const auto second = SpawnedServer::Start({"--echo"}, &second_error);
  ASSERT_NE(first, nullptr) << first_error;
  ASSERT_NE(second, nullptr) << second_error;
  LoadgenOptions o = Smoke(*first);
  o.mode = Mode::kClosedLoop;
  o.window = 2;
  o.warmup_until_calibrated = false;
  o.label = "first";
  o.record_frames = true;
  InterleaveOptions il;
  il.target = second->target();
  il.label = "second";
  il.server_pid = second->pid();
  il.slice_s = 0.5;
  il.settle_s = 0.05;
  auto reports = RunInterleaved(o, il);
  ASSERT_TRUE(reports.ok()) << reports.status();
  for (const LoadReport& r : *reports) {
    SCOPED_TRACE(HumanSummary(r));
    EXPECT_EQ(r.total_errors, 0);
    EXPECT_EQ(r.server_mode, "echo");
    EXPECT_EQ(r.interleave.turns, 5);  // ceil(2 / 0.45)
    EXPECT_EQ(r.window_sent_off_turn, 0);
    EXPECT_GT(r.achieved_fps, 200);
    EXPECT_EQ(r.frames_unanswered_at_end, 0);
    ExpectFramesInOwnTurns(r);
  }
}

TEST(LoadgenSmokeTest, BadInterleaveOptionsAreNamed) {
  LoadgenOptions o;
  InterleaveOptions il;
  EXPECT_NE(RunInterleaved(o, il).status().message().find("--interleave-target: empty"),
            std::string::npos);
  il.target = o.target;
  EXPECT_NE(RunInterleaved(o, il).status().message().find("interleaving needs two servers"),
            std::string::npos);
  il.target = "127.0.0.1:1";
  il.slice_s = 0.1;
  EXPECT_NE(RunInterleaved(o, il).status().message().find("--interleave-slice"), std::string::npos);
  il.slice_s = 2;
  il.settle_s = 1.5;
  EXPECT_NE(RunInterleaved(o, il).status().message().find("--interleave-settle"),
            std::string::npos);
  il.settle_s = 0.1;
  o.ramp_s = 1;
  EXPECT_NE(RunInterleaved(o, il).status().message().find("--ramp"), std::string::npos);
  o.ramp_s = 0;
  o.sessions = 0;  // the load's own options first
  EXPECT_NE(RunInterleaved(o, il).status().message().find("--sessions"), std::string::npos);
}

TEST(LoadgenSmokeTest, BadOptionsAreNamed) {
  LoadgenOptions o;
  o.sessions = 0;
  EXPECT_NE(RunLoad(o).status().message().find("--sessions"), std::string::npos);
  o = LoadgenOptions();
  o.rate_hz = -1;
  EXPECT_NE(RunLoad(o).status().message().find("--rate"), std::string::npos);
  o = LoadgenOptions();
  o.pollers = 0;
  EXPECT_NE(RunLoad(o).status().message().find("--pollers"), std::string::npos);
  o = LoadgenOptions();
  o.cpus = {-1};
  EXPECT_NE(RunLoad(o).status().message().find("--cpus: no CPU -1"), std::string::npos);
  o = LoadgenOptions();
  o.cpus = {CPU_SETSIZE - 1};  // no machine here has that many
  EXPECT_NE(RunLoad(o).status().message().find("is not one this process may run on"),
            std::string::npos);
  EXPECT_FALSE(ParseReportJson("{", "x.json").ok());
}

// A report with the fields ComparabilityCautions reads, from a quiet window.
LoadReport QuietWindow(const std::string& label) {
  LoadReport r;
  r.options.label = label;
  r.host_probe.ran = true;
  r.host_probe.max_late_ms = 2.5;
  r.host_probe.work_us_p50 = 0.55;
  r.host_probe.work_us_p99 = 0.60;
  r.machine.sampled = true;
  r.machine.other_cores = 0.02;
  r.server_mode = label == "echo" ? "echo" : "service";
  r.server.sampled = true;
  r.server.cpu_s_per_frame = label == "echo" ? 63e-6 : 72e-6;
  return r;
}

TEST(ComparabilityTest, QuietWindowsGetNoCautionAndEachDisturbanceIsNamed) {
  const LoadReport service = QuietWindow("service");
  LoadReport echo = QuietWindow("echo");
  EXPECT_TRUE(ComparabilityCautions(service, echo).empty());
  // The service's own load slows the probe's work unit a few per cent.
  echo.host_probe.work_us_p50 = 0.53;
  EXPECT_TRUE(ComparabilityCautions(service, echo).empty());
  // Run DG's echo window's host pause and work unit (docs/performance.md,
  // session 15), and more other processes than it had.
  echo.host_probe.max_late_ms = 59.7;
  echo.host_probe.work_us_p50 = 0.64;
  echo.machine.other_cores = 0.12;
  const std::vector<std::string> c = ComparabilityCautions(service, echo);
  ASSERT_EQ(c.size(), 3u) << absl::StrJoin(c, "; ");
  EXPECT_NE(c[0].find("echo window had a host pause of 59.7 ms"), std::string::npos) << c[0];
  EXPECT_NE(c[1].find("0.12 cores of other processes"), std::string::npos) << c[1];
  EXPECT_NE(c[2].find("work unit p50 0.55 us for service, 0.64 us for echo"), std::string::npos)
      << c[2];
  // Nothing measured (no probe, no /proc): nothing to say.
  EXPECT_TRUE(ComparabilityCautions(LoadReport(), LoadReport()).empty());
  // Run A pair 2's service turns (docs/performance.md, session 27): many
  // pauses, none of 20 ms, that held the CPUs for 1.09 % of the time. A
  // quiet window's few late wake-ups are no caution. Its JSON reads back.
  LoadReport held = QuietWindow("service");
  held.measured_window_s = 63.7;
  held.host_probe.cpus = 2;
  held.host_probe.late_total_ms = 41.1;  // run A pair 1's: 0.03 %
  EXPECT_TRUE(ComparabilityCautions(held, QuietWindow("echo")).empty());
  held.interleave.on = true;
  held.host_probe.max_late_ms = 11.9;
  held.host_probe.late_total_ms = 1384.4;
  const std::vector<std::string> h = ComparabilityCautions(held, QuietWindow("echo"));
  ASSERT_EQ(h.size(), 2u) << absl::StrJoin(h, "; ");  // and "not interleaved with each other"
  EXPECT_EQ(h[1],
            "the host held the CPUs for 1.09 % of the service turns (the probe's late wake-ups, "
            "1384 ms on 2 CPUs): enough to set part of its p99");
  held.interleave.on = false;
  auto held_back = ParseReportJson(ReportJson(held), "service.json");
  ASSERT_TRUE(held_back.ok()) << held_back.status();
  const std::vector<std::string> h_back = ComparabilityCautions(*held_back, QuietWindow("echo"));
  ASSERT_EQ(h_back.size(), 1u) << absl::StrJoin(h_back, "; ");
  EXPECT_NE(h_back[0].find("1.09 % of the service window"), std::string::npos) << h_back[0];
  // The generator on one CPU for one side and anywhere for the other; the
  // same placement on both sides is no caution.
  LoadReport confined = QuietWindow("service");
  LoadReport anywhere = QuietWindow("echo");
  confined.machine_cpus = anywhere.machine_cpus = anywhere.loadgen_cpus = {0, 1};
  confined.loadgen_cpus = {1};
  const std::vector<std::string> placed = ComparabilityCautions(confined, anywhere);
  ASSERT_EQ(placed.size(), 1u) << absl::StrJoin(placed, "; ");
  EXPECT_EQ(placed[0], "the generator ran on CPU 1 for service and on CPU 0-1 for echo");
  anywhere.loadgen_cpus = {1};
  EXPECT_TRUE(ComparabilityCautions(confined, anywhere).empty());
  // The generator arming its reads with its writes in one window only; its
  // JSON reads back.
  LoadReport with_writes = QuietWindow("service");
  with_writes.options.read_with_write = true;
  LoadReport echo_at_once = QuietWindow("echo");
  echo_at_once.options.read_with_write = false;
  for (const bool service_first : {true, false}) {
    const std::vector<std::string> armed = service_first
                                               ? ComparabilityCautions(with_writes, echo_at_once)
                                               : ComparabilityCautions(echo_at_once, with_writes);
    ASSERT_EQ(armed.size(), 1u) << absl::StrJoin(armed, "; ");
    EXPECT_EQ(armed[0],
              "the generator armed its reads with its writes for service and at once for echo");
  }
  auto with_writes_back = ParseReportJson(ReportJson(with_writes), "service.json");
  ASSERT_TRUE(with_writes_back.ok()) << with_writes_back.status();
  EXPECT_TRUE(with_writes_back->options.read_with_write);
  EXPECT_EQ(ComparabilityCautions(*with_writes_back, echo_at_once).size(), 1u);
  LoadReport at_once = QuietWindow("service");
  at_once.options.read_with_write = false;
  auto at_once_back = ParseReportJson(ReportJson(at_once), "service.json");
  ASSERT_TRUE(at_once_back.ok()) << at_once_back.status();
  EXPECT_FALSE(at_once_back->options.read_with_write);
  LoadReport echo_with_writes = QuietWindow("echo");
  echo_with_writes.options.read_with_write = true;
  EXPECT_TRUE(ComparabilityCautions(with_writes, echo_with_writes).empty());
  // Run HA's service window: the probe's work unit interrupted in more than
  // 1 % of its wake-ups. Twice the other's p99, or a few us, is no caution.
  LoadReport interrupted = QuietWindow("service");
  interrupted.host_probe.work_us_p99 = 1.2;
  EXPECT_TRUE(ComparabilityCautions(interrupted, QuietWindow("echo")).empty());
  interrupted.host_probe.work_us_p99 = 22.27;
  LoadReport quiet = QuietWindow("echo");
  quiet.host_probe.work_us_p99 = 0.51;
  for (const bool service_first : {true, false}) {
    const std::vector<std::string> hit = service_first ? ComparabilityCautions(interrupted, quiet)
                                                       : ComparabilityCautions(quiet, interrupted);
    ASSERT_EQ(hit.size(), 1u) << absl::StrJoin(hit, "; ");
    EXPECT_EQ(hit[0],
              "the service window's CPUs were interrupted more often (the probe's work unit p99 "
              "22.3 us, against 0.51 us for echo)");
  }
  auto interrupted_back = ParseReportJson(ReportJson(interrupted), "service.json");
  ASSERT_TRUE(interrupted_back.ok()) << interrupted_back.status();
  EXPECT_EQ(ComparabilityCautions(*interrupted_back, quiet).size(), 1u);
  // Run HD's open loop: the service needed less server CPU per frame than
  // the echo, which only a faster machine allows. Its JSON reads back.
  LoadReport faster = QuietWindow("service");
  faster.server.cpu_s_per_frame = 62.0e-6;
  LoadReport slower = QuietWindow("echo");
  slower.server.cpu_s_per_frame = 62.9e-6;
  const std::vector<std::string> sped = ComparabilityCautions(faster, slower);
  ASSERT_EQ(sped.size(), 1u) << absl::StrJoin(sped, "; ");
  EXPECT_EQ(sped[0],
            "service needed no more server CPU per frame than echo (62.0 against 62.9 us): the "
            "machine ran faster in its window");
  auto faster_back = ParseReportJson(ReportJson(faster), "service.json");
  ASSERT_TRUE(faster_back.ok()) << faster_back.status();
  EXPECT_EQ(ComparabilityCautions(*faster_back, slower).size(), 1u);
  // Between two echo runs, or the other way round, it says nothing.
  EXPECT_TRUE(ComparabilityCautions(slower, faster).empty());
  // The summary and the JSON carry them, and the JSON reads back what they
  // need.
  EXPECT_NE(HumanSummary(service, &echo).find("caution, the two windows were not alike"),
            std::string::npos);
  auto back = ParseReportJson(ReportJson(echo), "echo.json");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(ComparabilityCautions(service, *back).size(), 3u);
  EXPECT_NE(ReportJson(service, &echo).find("\"cautions\""), std::string::npos);
}

// Two reports interleaved with each other share the span's machine figures:
// other processes are named once, for the span; each one's host pauses are
// its own turns'. Interleaved with a third server, or one interleaved and one
// not, is a caution of its own.
TEST(ComparabilityTest, InterleavedReportsShareTheSpanAndMustBeInterleavedWithEachOther) {
  LoadReport service = QuietWindow("service");
  LoadReport echo = QuietWindow("echo");
  service.options.target = "127.0.0.1:1";
  echo.options.target = "127.0.0.1:2";
  service.interleave.on = echo.interleave.on = true;
  service.interleave.with_target = echo.options.target;
  echo.interleave.with_target = service.options.target;
  EXPECT_TRUE(ComparabilityCautions(service, echo).empty());
  service.machine.other_cores = echo.machine.other_cores = 0.18;
  std::vector<std::string> c = ComparabilityCautions(service, echo);
  ASSERT_EQ(c.size(), 1u) << absl::StrJoin(c, "; ");
  EXPECT_EQ(c[0], "the interleaved span had 0.18 cores of other processes");
  // Where the processes' own accounts were read, the caution goes by them:
  // idle time read below them in open-loop windows here (session 23) and
  // above them in closed-loop ones (session 24, run M).
  service.machine.other_cores = echo.machine.other_cores = -0.2;
  service.machine.others_own_cores = echo.machine.others_own_cores = 0.15;
  c = ComparabilityCautions(service, echo);
  ASSERT_EQ(c.size(), 1u) << absl::StrJoin(c, "; ");
  EXPECT_EQ(c[0], "the interleaved span had 0.15 cores of other processes");
  service.machine.other_cores = echo.machine.other_cores = 0.109;
  service.machine.others_own_cores = echo.machine.others_own_cores = 0.013;
  EXPECT_TRUE(ComparabilityCautions(service, echo).empty());
  service.machine.other_cores = echo.machine.other_cores = 0.02;
  service.host_probe.max_late_ms = 25;
  c = ComparabilityCautions(service, echo);
  ASSERT_EQ(c.size(), 1u) << absl::StrJoin(c, "; ");
  EXPECT_EQ(c[0], "the service turns had a host pause of 25.0 ms");
  service.host_probe.max_late_ms = 2.5;
  echo.interleave.with_target = "127.0.0.1:3";
  c = ComparabilityCautions(service, echo);
  ASSERT_EQ(c.size(), 1u) << absl::StrJoin(c, "; ");
  EXPECT_EQ(c[0],
            "the two windows were not interleaved with each other (service: interleaved with "
            "127.0.0.1:2, echo: interleaved with 127.0.0.1:3)");
}

TEST(HistogramTest, QuantilesAreWithinOneBucket) {
  Histogram h;
  for (int64_t v = 1; v <= 100000; ++v) h.Record(v * 1000);  // 1 us .. 100 ms
  EXPECT_EQ(h.count(), 100000);
  EXPECT_EQ(h.min_ns(), 1000);
  EXPECT_EQ(h.max_ns(), 100000000);
  for (double q : {0.5, 0.9, 0.99, 0.999}) {
    const double exact = q * 100000 * 1000;
    EXPECT_GE(static_cast<double>(h.Quantile(q)), exact * 0.999) << q;
    EXPECT_LE(static_cast<double>(h.Quantile(q)), exact * 1.017) << q;
  }
  EXPECT_EQ(h.Quantile(1.0), h.max_ns());
  for (int i = 0; i < Histogram::kSize; ++i) {
    ASSERT_LE(Histogram::LowerBound(i), Histogram::UpperBound(i) - 1);
    if (i + 1 < Histogram::kSize) {
      ASSERT_EQ(Histogram::UpperBound(i), Histogram::LowerBound(i + 1));
    }
    ASSERT_EQ(Histogram::Index(Histogram::LowerBound(i)), i);
  }
  Histogram a, b;
  a.Record(5);
  b.Record(7'000'000);
  a.Merge(b);
  EXPECT_EQ(a.count(), 2);
  EXPECT_EQ(a.max_ns(), 7'000'000);
  EXPECT_EQ(a.min_ns(), 5);
}

TEST(HistogramTest, CountAboveIsExactOutsideTheThresholdsBucket) {
  Histogram h;
  for (int64_t v = 1; v <= 100000; ++v) h.Record(v * 1000);  // 1 us .. 100 ms
  EXPECT_EQ(h.CountAbove(0), h.count());
  EXPECT_EQ(h.CountAbove(-5), h.count());  // negative values count as 0
  EXPECT_EQ(h.CountAbove(200'000'000), 0);
  for (double q : {0.5, 0.9, 0.99, 0.999}) {
    const int64_t threshold = h.Quantile(q);
    const int64_t above = h.CountAbove(threshold);
    // Exactly the values beyond the threshold's bucket.
    const int64_t first_beyond = Histogram::UpperBound(Histogram::Index(threshold));
    const int64_t exact = std::max<int64_t>(0, 100000 - (first_beyond - 1) / 1000);
    EXPECT_EQ(above, exact) << q;
    EXPECT_LE(above, static_cast<int64_t>((1 - q) * 100000)) << q;
  }
}

}  // namespace
}  // namespace handlift::loadgen
