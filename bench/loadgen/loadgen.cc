#include "loadgen/loadgen.h"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <deque>
#include <limits>
#include <memory>
#include <random>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "absl/cleanup/cleanup.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "handlift/core/synth.h"
#include "handlift/v1/handlift.grpc.pb.h"
#include "loadgen/affinity.h"
#include "loadgen/host_probe.h"
#include "loadgen/proc_stats.h"

namespace handlift::loadgen {
namespace {

namespace v1 = ::handlift::v1;
using Clock = std::chrono::steady_clock;
constexpr int64_t kNever = std::numeric_limits<int64_t>::max();

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch())
      .count();
}

// The wall clock the server stamps its replies with (server/wall_clock.h):
// the kernel's CLOCK_REALTIME, not absl's per-process interpolation of it,
// so one-way delays between the two processes are real.
int64_t WallClockNanos() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// gRPC deadlines are system_clock time points.
std::chrono::system_clock::time_point DeadlineIn(double seconds) {
  return std::chrono::system_clock::now() +
         std::chrono::microseconds(static_cast<int64_t>(seconds * 1e6));
}

const char* CodeName(int code) {
  static constexpr const char* kNames[] = {
      "OK",        "CANCELLED",         "UNKNOWN",        "INVALID_ARGUMENT",
      "DEADLINE_EXCEEDED", "NOT_FOUND", "ALREADY_EXISTS", "PERMISSION_DENIED",
      "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION", "ABORTED", "OUT_OF_RANGE",
      "UNIMPLEMENTED", "INTERNAL", "UNAVAILABLE", "DATA_LOSS", "UNAUTHENTICATED"};
  return code >= 0 && code <= 16 ? kNames[code] : "CODE_OUT_OF_RANGE";
}

// One synthetic user's stream: its camera and hand, which joints every frame
// carries, and their pixel coordinates frame by frame (u, v per joint, in
// `joints` order).
struct UserInput {
  v1::CameraIntrinsics camera;
  v1::Handedness hand = v1::HANDEDNESS_RIGHT;
  std::vector<uint32_t> joints;
  std::vector<std::vector<double>> frames_uv;

  // A frame message with every keypoint in place, for SetFrame to fill in.
  v1::FrameIn MessageTemplate() const {
    v1::FrameIn f;
    for (uint32_t j : joints) f.add_keypoints()->set_joint(j);
    return f;
  }
  // Writes frame `i`'s coordinates into `f` (from MessageTemplate): the
  // message is reused, so a frame costs no allocation (copying a whole
  // FrameIn per write was ~8% of the generator's perf samples, ~3% of its
  // CPU when measured).
  void SetFrame(size_t i, v1::FrameIn* f) const {
    const std::vector<double>& uv = frames_uv[i];
    for (int k = 0; k < f->keypoints_size(); ++k) {
      v1::Keypoint* kp = f->mutable_keypoints(k);
      kp->set_u_px(uv[2 * static_cast<size_t>(k)]);
      kp->set_v_px(uv[2 * static_cast<size_t>(k) + 1]);
    }
  }
};

absl::StatusOr<UserInput> MakeUser(const LoadgenOptions& o, int index) {
  SynthOptions so;
  so.seed = o.seed + static_cast<uint64_t>(index);
  so.frames = o.sequence_frames;
  so.fps = o.mode == Mode::kOpenLoop ? o.rate_hz : 60;
  so.handedness = o.hands == HandMix::kLeft    ? Handedness::kLeft
                  : o.hands == HandMix::kRight ? Handedness::kRight
                  : (index % 2 == 0)           ? Handedness::kRight
                                               : Handedness::kLeft;
  // Mostly head-mounted cameras, every third user seen from the front.
  so.camera = index % 3 == 2 ? SynthCamera::kFrontal : SynthCamera::kEgocentric;
  absl::StatusOr<SynthSequence> seq = MakeSequence(so);
  if (!seq.ok()) {
    return absl::Status(seq.status().code(),
                        absl::StrCat("synthetic user ", index, ": ", seq.status().message()));
  }
  UserInput u;
  const CameraIntrinsics& c = seq->camera;
  u.camera.set_fx(c.fx);
  u.camera.set_fy(c.fy);
  u.camera.set_cx(c.cx);
  u.camera.set_cy(c.cy);
  u.camera.set_width(static_cast<uint32_t>(c.width));
  u.camera.set_height(static_cast<uint32_t>(c.height));
  u.hand = so.handedness == Handedness::kLeft ? v1::HANDEDNESS_LEFT : v1::HANDEDNESS_RIGHT;
  std::mt19937_64 rng(so.seed * 0x2545f4914f6cdd1dull + 7);
  std::normal_distribution<double> noise(0.0, 1.0);
  const JointMask mask = o.all_joints ? kAllJointsMask : RequiredJointsMask();
  for (int j = 0; j < kNumJoints; ++j) {
    if (((mask >> j) & 1u) != 0) u.joints.push_back(static_cast<uint32_t>(j));
  }
  for (const Joints3& joints : seq->joints) {
    std::vector<double>& uv = u.frames_uv.emplace_back();
    uv.reserve(2 * u.joints.size());
    for (uint32_t j : u.joints) {
      Eigen::Vector2d px = c.Project(joints[j]);
      if (o.noise_px > 0) px += o.noise_px * Eigen::Vector2d(noise(rng), noise(rng));
      uv.push_back(px.x());
      uv.push_back(px.y());
    }
  }
  return u;
}

// What every session reports into; guarded by `mu`.
struct RunState {
  explicit RunState(const LoadgenOptions& o) : options(o) {}
  const LoadgenOptions& options;
  // Frames scheduled in [measure_start, measure_end) are measured.
  std::atomic<int64_t> measure_start_ns{kNever};
  std::atomic<int64_t> measure_end_ns{kNever};
  std::atomic<bool> stop_sending{false};
  // Interleaved (InterleaveOptions): this server's turns are the
  // turn_ns-long turns from turn_origin_ns on whose index is `leg` modulo
  // `legs`, the first settle_ns of each not measured. Out of them a closed
  // loop does not refill its window (the turn's start primes it again). Set
  // before the first frame; turn_ns 0: not interleaved.
  std::atomic<int64_t> turn_origin_ns{0}, turn_ns{0}, settle_ns{0};
  int leg = 0, legs = 1;
  std::atomic<int> calibrations_open{0};  // sessions still CALIBRATING

  absl::Mutex mu;
  Histogram rtt ABSL_GUARDED_BY(mu);
  Histogram warmup_rtt ABSL_GUARDED_BY(mu);
  Histogram send_lag ABSL_GUARDED_BY(mu);
  Histogram server_time ABSL_GUARDED_BY(mu);
  Histogram from_server ABSL_GUARDED_BY(mu);
  std::map<std::string, int64_t> errors ABSL_GUARDED_BY(mu);
  int64_t window_sent ABSL_GUARDED_BY(mu) = 0;
  int64_t window_sent_off_turn ABSL_GUARDED_BY(mu) = 0;  // LoadReport::window_sent_off_turn
  int64_t window_ok ABSL_GUARDED_BY(mu) = 0;
  // Of window_ok: replies lifted by tracking (POSE_FLAG_TRACKED), and those
  // lifted with the start profile (calibration not done yet).
  int64_t window_ok_tracked ABSL_GUARDED_BY(mu) = 0;
  int64_t window_ok_start_profile ABSL_GUARDED_BY(mu) = 0;
  // Interleaved, what the server answered in the window's span, its turns'
  // settling starts too: what its CPU time over the span was spent on.
  int64_t window_ok_all_turns ABSL_GUARDED_BY(mu) = 0;
  uint32_t max_lift_time_us ABSL_GUARDED_BY(mu) = 0;
  // The measured window's slices (IntervalSummary), allocated before any
  // traffic so the window's start does not pay for them. The window's own
  // round trip from the schedule and send->server receive histograms are
  // their sums, merged for the report.
  struct Slice {
    Histogram rtt_scheduled, to_server;
    int64_t send_lag_max_ns = 0, server_time_max_ns = 0;
  };
  int64_t slice_ns = 1'000'000'000;
  std::vector<Slice> slices ABSL_GUARDED_BY(mu);
  // Interleaved: the round trips of each of this server's measured turns
  // (LoadReport::turn_rtt_histograms), allocated with the slices.
  std::vector<Histogram> turn_rtt ABSL_GUARDED_BY(mu);

  // Interleaved, from turn_origin_ns on: the turn `t_ns` falls in, and how
  // far into it.
  int64_t TurnOf(int64_t t_ns) const {
    return (t_ns - turn_origin_ns.load(std::memory_order_relaxed)) /
           turn_ns.load(std::memory_order_relaxed);
  }
  int64_t IntoTurn(int64_t t_ns) const {
    return (t_ns - turn_origin_ns.load(std::memory_order_relaxed)) %
           turn_ns.load(std::memory_order_relaxed);
  }
  bool OwnTurn(int64_t t_ns) const {
    if (turn_ns.load(std::memory_order_relaxed) == 0) return true;
    return t_ns >= turn_origin_ns.load(std::memory_order_relaxed) && TurnOf(t_ns) % legs == leg;
  }
  bool InWindow(int64_t sched_ns) const {
    return sched_ns >= measure_start_ns.load(std::memory_order_relaxed) &&
           sched_ns < measure_end_ns.load(std::memory_order_relaxed);
  }
  // In the window and, interleaved, in one of this server's turns after its
  // settling start.
  bool Measured(int64_t sched_ns) const {
    if (!InWindow(sched_ns)) return false;
    if (turn_ns.load(std::memory_order_relaxed) == 0) return true;
    return OwnTurn(sched_ns) && IntoTurn(sched_ns) >= settle_ns.load(std::memory_order_relaxed);
  }
  // The slice a measured instant falls in.
  size_t SliceIndex(int64_t t_ns) const ABSL_SHARED_LOCKS_REQUIRED(mu) {
    const int64_t i = (t_ns - measure_start_ns.load(std::memory_order_relaxed)) / slice_ns;
    return static_cast<size_t>(std::clamp<int64_t>(i, 0, std::ssize(slices) - 1));
  }
  Slice& SliceOf(int64_t sched_ns) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu) {
    return slices[SliceIndex(sched_ns)];
  }
  // Interleaved: the measured turn a measured instant falls in, counting
  // this server's turns only. The window starts at a cycle's start.
  Histogram& TurnRttOf(int64_t sched_ns) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu) {
    const int64_t i =
        (TurnOf(sched_ns) - TurnOf(measure_start_ns.load(std::memory_order_relaxed))) / legs;
    return turn_rtt[static_cast<size_t>(std::clamp<int64_t>(i, 0, std::ssize(turn_rtt) - 1))];
  }
  void Error(const std::string& key) {
    absl::MutexLock lock(&mu);
    ++errors[key];
  }
};

class SessionStream;

// What completed on a completion queue: one operation of one stream.
enum class Op : uint8_t { kStart, kRead, kWrite, kWritesDone, kFinish };
struct Tag {
  SessionStream* stream;
  Op op;
};

// One session's Stream RPC on gRPC's asynchronous completion-queue API.
// Its events are handled by the poller thread that owns its queue; frames are
// written from the scheduler thread (open loop) or from the poller (closed
// loop refills, queued frames), one outstanding write at a time as the API
// requires, through a queue of unsent frames. Replies are matched to sent
// frames by seq, which the server answers in increasing order, skipping
// frames it dropped.
//
// Why not the callback API: gRPC 1.51 runs client callbacks on two shared
// "nexting" threads that hand every event to each other through a futex, so
// the generator spent ~50 us of CPU per reply on its own receive path and
// competed with the server it measures for the same two cores.
class SessionStream {
 public:
  SessionStream(RunState* run, int index, const UserInput* input, v1::HandLift::Stub* stub,
                grpc::CompletionQueue* cq, const v1::OpenSessionResponse& open)
      : run_(run),
        index_(index),
        input_(input),
        write_msg_(input->MessageTemplate()),
        calibrating_(open.calibration_state() == v1::CALIBRATION_STATE_CALIBRATING) {
    ctx_.AddMetadata("handlift-session-id", open.session_id());
    ctx_.AddMetadata("handlift-resume-token", open.resume_token());
    if (calibrating_) run_->calibrations_open.fetch_add(1);
    // Prepared only: nothing is sent and no event arrives before Start().
    absl::MutexLock lock(&mu_);
    rw_ = stub->PrepareAsyncStream(&ctx_, cq);
  }

  int index() const { return index_; }

  void Start() {
    absl::MutexLock lock(&mu_);
    ++pending_ops_;
    rw_->StartCall(&start_tag_);
  }

  // Queues the next frame of the user's sequence, scheduled at sched_ns.
  void Schedule(int64_t sched_ns) {
    if (run_->stop_sending.load(std::memory_order_relaxed)) return;
    absl::MutexLock lock(&mu_);
    if (finishing_ || finish_started_) return;
    QueueLocked(sched_ns);
    PumpLocked();
  }

  // Closed loop: fills the window (what is still in flight from this
  // server's last turn counts).
  void Prime() {
    if (run_->stop_sending.load(std::memory_order_relaxed)) return;
    const int64_t now = NowNs();
    absl::MutexLock lock(&mu_);
    if (finishing_ || finish_started_) return;
    for (int i = static_cast<int>(unsent_.size() + inflight_.size()); i < run_->options.window;
         ++i) {
      QueueLocked(now);
    }
    PumpLocked();
  }

  // Frames sent or queued but not answered.
  int Outstanding() {
    absl::MutexLock lock(&mu_);
    return static_cast<int>(unsent_.size() + inflight_.size());
  }

  // After the run: drops unsent frames, half-closes when the last write is
  // done. The server then answers what it holds and ends the stream.
  void Finish() {
    absl::MutexLock lock(&mu_);
    if (finishing_) return;
    finishing_ = true;
    unanswered_at_end_ += static_cast<int64_t>(unsent_.size());
    unsent_.clear();
    PumpLocked();
  }

  bool WaitDone(absl::Duration timeout) {
    absl::MutexLock lock(&mu_);
    return mu_.AwaitWithTimeout(absl::Condition(&done_), timeout);
  }
  void Cancel() {
    {
      absl::MutexLock lock(&mu_);
      cancelled_ = true;
    }
    ctx_.TryCancel();
  }

  // On the poller thread: `op` completed, successfully if `ok`.
  void OnEvent(Op op, bool ok) {
    absl::MutexLock lock(&mu_);
    --pending_ops_;
    switch (op) {
      case Op::kStart:
        if (!ok) {
          // The call never started; Finish reports why.
          write_failed_ = true;
          unsent_.clear();
          FinishCallLocked();
          break;
        }
        started_ = true;
        StartReadLocked();
        PumpLocked();
        break;
      case Op::kRead:
        if (!ok) {
          FinishCallLocked();  // the server ended the stream
          break;
        }
        OnReplyLocked();
        if (run_->options.read_with_write && inflight_.empty() && !finishing_ && !write_failed_) {
          read_deferred_ = true;  // armed with the next write
        } else {
          StartReadLocked();
        }
        PumpLocked();
        break;
      case Op::kWrite:
        writing_ = false;
        if (!ok) {
          // The stream is broken; Finish reports why.
          write_failed_ = true;
          unsent_.clear();
          ArmDeferredReadLocked();  // the read fails at once and finishes the call
          break;
        }
        PumpLocked();
        break;
      case Op::kWritesDone:
        break;
      case Op::kFinish:
        finished_ = true;
        unanswered_at_end_ += static_cast<int64_t>(inflight_.size() + unsent_.size());
        inflight_.clear();
        unsent_.clear();
        break;
    }
    done_ = finished_ && pending_ops_ == 0;
  }

  // Valid after WaitDone.
  struct Totals {
    int64_t sent = 0, answered = 0, skipped = 0, unmatched = 0, dropped_reported = 0,
            unanswered_at_end = 0, client_queue_dropped = 0;
    bool calibrating = false, calibration_over = false, calibrated = false;
    double calibration_time_s = 0;
    grpc::Status status;
    bool cancelled = false, write_failed = false;
    std::vector<FrameRecord> frames;  // with record_frames; absolute steady-clock times
  };
  Totals totals() {
    absl::MutexLock lock(&mu_);
    Totals t;
    t.sent = sent_;
    t.answered = answered_;
    t.skipped = skipped_;
    t.unmatched = unmatched_;
    t.dropped_reported = frames_dropped_reported_;
    t.unanswered_at_end = unanswered_at_end_;
    t.client_queue_dropped = client_queue_dropped_;
    t.calibrating = calibrating_;
    t.calibration_over = calibration_over_;
    t.calibrated = calibration_over_ && calibration_time_s_ > 0;
    t.calibration_time_s = calibration_time_s_;
    t.status = status_;
    t.cancelled = cancelled_;
    t.write_failed = write_failed_;
    t.frames.assign(records_.begin(), records_.end());
    return t;
  }

 private:
  struct Queued {
    uint64_t seq;
    int64_t sched_ns;
  };
  struct Inflight {
    uint64_t seq;
    int64_t sched_ns, sent_ns, sent_wall_ns;
    int64_t record;  // index in records_, or -1
  };

  void QueueLocked(int64_t sched_ns) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (static_cast<int>(unsent_.size()) >= run_->options.max_client_queue) {
      // Like a device: the newest frame wins over a backlog.
      unsent_.pop_front();
      ++client_queue_dropped_;
    }
    unsent_.push_back({next_seq_++, sched_ns});
    if (run_->Measured(sched_ns)) {
      absl::MutexLock lock(&run_->mu);
      ++run_->window_sent;
    } else if (run_->InWindow(sched_ns) && !run_->OwnTurn(sched_ns)) {
      absl::MutexLock lock(&run_->mu);
      ++run_->window_sent_off_turn;
    }
  }

  void StartReadLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    ++pending_ops_;
    rw_->Read(&read_msg_, &read_tag_);
  }

  // The read LoadgenOptions::read_with_write held back, if any.
  void ArmDeferredReadLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (!read_deferred_) return;
    read_deferred_ = false;
    StartReadLocked();
  }

  void FinishCallLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (finish_started_) return;
    finish_started_ = true;
    ++pending_ops_;
    rw_->Finish(&status_, &finish_tag_);
  }

  // Starts the next write if none is outstanding: a waiting frame, or the
  // half-close once Finish() was called and nothing is left to send.
  void PumpLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (!started_ || writing_ || write_failed_ || writes_done_ || finish_started_) return;
    if (unsent_.empty()) {
      if (!finishing_) return;
      writes_done_ = true;  // nothing may be written after WritesDone
      ++pending_ops_;
      rw_->WritesDone(&writes_done_tag_);
      ArmDeferredReadLocked();
      return;
    }
    const Queued q = unsent_.front();
    unsent_.pop_front();
    const int n = static_cast<int>(input_->frames_uv.size());
    // Play the sequence forward and back so the motion stays smooth.
    const int period = std::max(1, 2 * n - 2);
    int idx = static_cast<int>(frame_counter_++ % static_cast<uint64_t>(period));
    if (idx >= n) idx = period - idx;
    input_->SetFrame(static_cast<size_t>(idx), &write_msg_);
    write_msg_.set_seq(q.seq);
    write_msg_.set_capture_time_ns(q.sched_ns);
    const int64_t sent = NowNs();
    if (first_sent_ns_ == 0) first_sent_ns_ = sent;
    int64_t record = -1;
    const bool measured = run_->Measured(q.sched_ns);
    if (measured && run_->options.record_frames) {
      record = std::ssize(records_);
      FrameRecord& f = records_.emplace_back();
      f.session = index_;
      f.status_code = -1;
      f.seq = q.seq;
      f.scheduled_ns = q.sched_ns;
      f.sent_ns = sent;
    }
    // The server stamps its receive and send times with the wall clock.
    inflight_.push_back({q.seq, q.sched_ns, sent, WallClockNanos(), record});
    ++sent_;
    writing_ = true;
    if (measured) {
      absl::MutexLock rl(&run_->mu);
      run_->send_lag.Record(sent - q.sched_ns);
      RunState::Slice& slice = run_->SliceOf(q.sched_ns);
      slice.send_lag_max_ns = std::max(slice.send_lag_max_ns, sent - q.sched_ns);
    }
    ++pending_ops_;
    rw_->Write(write_msg_, &write_tag_);
    ArmDeferredReadLocked();
  }

  void OnReplyLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    const int64_t recv_ns = NowNs();
    const int64_t recv_wall_ns = WallClockNanos();
    const v1::PoseOut& r = read_msg_;
    const uint64_t seq = r.seq();
    int64_t sched_ns = -1, sent_ns = -1, sent_wall_ns = -1, record = -1;
    ++answered_;
    while (!inflight_.empty() && inflight_.front().seq < seq) {
      ++skipped_;
      inflight_.pop_front();
    }
    if (!inflight_.empty() && inflight_.front().seq == seq) {
      sched_ns = inflight_.front().sched_ns;
      sent_ns = inflight_.front().sent_ns;
      sent_wall_ns = inflight_.front().sent_wall_ns;
      record = inflight_.front().record;
      inflight_.pop_front();
    } else {
      ++unmatched_;
    }
    frames_dropped_reported_ =
        std::max<int64_t>(frames_dropped_reported_, static_cast<int64_t>(r.frames_dropped()));
    if (calibrating_ && !calibration_over_ &&
        r.calibration_state() == v1::CALIBRATION_STATE_TRACKING) {
      calibration_over_ = true;
      if (r.profile_source() == v1::PROFILE_SOURCE_CALIBRATED) {
        calibration_time_s_ = 1e-9 * static_cast<double>(recv_ns - first_sent_ns_);
      }
      run_->calibrations_open.fetch_sub(1);
    }
    if (run_->options.mode == Mode::kClosedLoop &&
        !run_->stop_sending.load(std::memory_order_relaxed) && run_->OwnTurn(recv_ns) &&
        !finishing_) {
      const int outstanding = static_cast<int>(unsent_.size() + inflight_.size());
      for (int i = std::max(0, run_->options.window - outstanding); i > 0; --i) {
        QueueLocked(recv_ns);
      }
    }
    const int code = r.has_status() ? r.status().code() : 0;
    const bool tracked = r.has_pose() && (r.pose().flags() & v1::POSE_FLAG_TRACKED) != 0;
    if (record >= 0) {
      FrameRecord& f = records_[static_cast<size_t>(record)];
      f.status_code = code;
      f.received_ns = recv_ns;
      f.tracked = tracked;
      if (run_->options.server_pid > 0) {
        // Wall to steady by the offset at send.
        const int64_t offset = sent_wall_ns - sent_ns;
        f.server_receive_ns = static_cast<int64_t>(r.server_receive_time_ns()) - offset;
        f.server_send_ns = static_cast<int64_t>(r.server_send_time_ns()) - offset;
      }
    }
    if (sched_ns < 0) {
      run_->Error(code != 0 ? absl::StrCat("frame/", CodeName(code)) : "frame/UNMATCHED_SEQ");
      return;
    }
    absl::MutexLock lock(&run_->mu);
    run_->max_lift_time_us = std::max(run_->max_lift_time_us, r.lift_time_us());
    if (code != 0) ++run_->errors[absl::StrCat("frame/", CodeName(code))];
    if (code == 0 && run_->InWindow(sched_ns)) ++run_->window_ok_all_turns;
    if (run_->Measured(sched_ns)) {
      RunState::Slice& slice = run_->SliceOf(sched_ns);
      const int64_t server_time = r.server_send_time_ns() - r.server_receive_time_ns();
      run_->rtt.Record(recv_ns - sent_ns);
      if (!run_->turn_rtt.empty()) run_->TurnRttOf(sched_ns).Record(recv_ns - sent_ns);
      slice.rtt_scheduled.Record(recv_ns - sched_ns);
      run_->server_time.Record(server_time);
      slice.server_time_max_ns = std::max(slice.server_time_max_ns, server_time);
      if (run_->options.server_pid > 0) {
        const int64_t to_server = r.server_receive_time_ns() - sent_wall_ns;
        slice.to_server.Record(to_server);
        run_->from_server.Record(recv_wall_ns - r.server_send_time_ns());
      }
      if (code == 0) {
        ++run_->window_ok;
        if (tracked) ++run_->window_ok_tracked;
        if (r.profile_source() == v1::PROFILE_SOURCE_DEFAULT) ++run_->window_ok_start_profile;
      }
    } else if (sched_ns < run_->measure_start_ns.load(std::memory_order_relaxed)) {
      run_->warmup_rtt.Record(recv_ns - sent_ns);
    }
  }

  RunState* const run_;
  const int index_;
  const UserInput* const input_;
  grpc::ClientContext ctx_;
  Tag start_tag_{this, Op::kStart}, read_tag_{this, Op::kRead}, write_tag_{this, Op::kWrite},
      writes_done_tag_{this, Op::kWritesDone}, finish_tag_{this, Op::kFinish};

  absl::Mutex mu_;
  std::unique_ptr<grpc::ClientAsyncReaderWriter<v1::FrameIn, v1::PoseOut>> rw_ ABSL_GUARDED_BY(mu_);
  v1::FrameIn write_msg_ ABSL_GUARDED_BY(mu_);  // owned by the outstanding write
  v1::PoseOut read_msg_ ABSL_GUARDED_BY(mu_);   // owned by the outstanding read
  grpc::Status status_ ABSL_GUARDED_BY(mu_);    // set by Finish
  int pending_ops_ ABSL_GUARDED_BY(mu_) = 0;    // tags not yet returned by the queue
  std::deque<Queued> unsent_ ABSL_GUARDED_BY(mu_);
  std::deque<Inflight> inflight_ ABSL_GUARDED_BY(mu_);
  uint64_t next_seq_ ABSL_GUARDED_BY(mu_) = 1;
  uint64_t frame_counter_ ABSL_GUARDED_BY(mu_) = 0;
  bool started_ ABSL_GUARDED_BY(mu_) = false;
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  // LoadgenOptions::read_with_write, and every sent frame was answered: the
  // next read is armed right after the next write (or the half-close, or a
  // failed write, so that the call still finishes).
  bool read_deferred_ ABSL_GUARDED_BY(mu_) = false;
  bool writes_done_ ABSL_GUARDED_BY(mu_) = false;
  bool finishing_ ABSL_GUARDED_BY(mu_) = false;
  bool finish_started_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ ABSL_GUARDED_BY(mu_) = false;
  bool done_ ABSL_GUARDED_BY(mu_) = false;  // finished and no tag outstanding
  bool cancelled_ ABSL_GUARDED_BY(mu_) = false;
  bool write_failed_ ABSL_GUARDED_BY(mu_) = false;
  int64_t first_sent_ns_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t sent_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t answered_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t skipped_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t unmatched_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t frames_dropped_reported_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t unanswered_at_end_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t client_queue_dropped_ ABSL_GUARDED_BY(mu_) = 0;
  // A deque: a vector's doubling would copy every session's records at the
  // same moment (they grow in step), a stall of tens of ms in the window.
  std::deque<FrameRecord> records_ ABSL_GUARDED_BY(mu_);
  const bool calibrating_;
  bool calibration_over_ ABSL_GUARDED_BY(mu_) = false;
  double calibration_time_s_ ABSL_GUARDED_BY(mu_) = 0;
};

// The poller threads, one completion queue each. Destroying it shuts the
// queues down and joins the threads, which returns only once every call on
// them has finished.
class Pollers {
 public:
  explicit Pollers(int n) {
    for (int i = 0; i < n; ++i) queues_.push_back(std::make_unique<grpc::CompletionQueue>());
    for (auto& q : queues_) {
      threads_.emplace_back([cq = q.get()] {
        void* tag = nullptr;
        bool ok = false;
        while (cq->Next(&tag, &ok)) {
          Tag* t = static_cast<Tag*>(tag);
          t->stream->OnEvent(t->op, ok);
        }
      });
    }
  }
  ~Pollers() {
    for (auto& q : queues_) q->Shutdown();
    for (auto& t : threads_) t.join();
  }
  grpc::CompletionQueue* queue(size_t i) { return queues_[i % queues_.size()].get(); }

 private:
  std::vector<std::unique_ptr<grpc::CompletionQueue>> queues_;
  std::vector<std::thread> threads_;
};

absl::Status Validate(const LoadgenOptions& o) {
  auto bad = [](const std::string& why) { return absl::InvalidArgumentError(why); };
  if (o.target.empty()) return bad("--target: empty");
  if (o.sessions < 1 || o.sessions > 100000) return bad("--sessions: must be in 1..100000");
  if (!(o.rate_hz > 0) || o.rate_hz > 100000) return bad("--rate: must be in (0, 100000] Hz");
  if (o.window < 1 || o.window > 1000) return bad("--window: must be in 1..1000");
  if (!(o.duration_s > 0) || o.duration_s > 86400) return bad("--duration: must be in (0, 86400] s");
  if (!(o.warmup_s >= 0) || o.warmup_s > 3600) return bad("--warmup: must be in [0, 3600] s");
  if (!(o.warmup_max_s >= o.warmup_s)) return bad("--warmup-max: must be >= --warmup");
  if (!(o.drain_s >= 0) || o.drain_s > 600) return bad("--drain: must be in [0, 600] s");
  if (!(o.ramp_s >= 0) || o.ramp_s > 3600) return bad("--ramp: must be in [0, 3600] s");
  if (o.channels < 1 || o.channels > 1024) return bad("--channels: must be in 1..1024");
  if (o.pollers < 1 || o.pollers > 64) return bad("--pollers: must be in 1..64");
  for (int c : o.cpus) {
    if (c < 0) return bad(absl::StrCat("--cpus: no CPU ", c));
  }
  if (!(o.noise_px >= 0) || o.noise_px > 100) return bad("--noise-px: must be in [0, 100]");
  if (o.sequence_frames < 2 || o.sequence_frames > 100000) {
    return bad("--sequence-frames: must be in 2..100000");
  }
  if (o.calibration_frames < 0) return bad("--calibration-frames: must be >= 0");
  if (o.max_client_queue < 1) return bad("--max-client-queue: must be >= 1");
  if (!(o.open_timeout_s > 0)) return bad("open timeout: must be > 0");
  if (!(o.host_probe_ms >= 0) || o.host_probe_ms > 1000) {
    return bad("--host-probe-ms: must be in [0, 1000] (0: off)");
  }
  if (!(o.host_probe_threshold_ms >= 0) || o.host_probe_threshold_ms > 10000) {
    return bad("--host-probe-threshold-ms: must be in [0, 10000]");
  }
  return absl::OkStatus();
}

void SleepUntilNs(int64_t t_ns) {
  const int64_t d = t_ns - NowNs();
  if (d > 0) std::this_thread::sleep_for(std::chrono::nanoseconds(d));
}

}  // namespace

LatencySummary LatencySummary::Of(const Histogram& h) {
  LatencySummary s;
  s.count = h.count();
  s.mean_ms = 1e-6 * h.mean_ns();
  s.p50_ms = 1e-6 * static_cast<double>(h.Quantile(0.5));
  s.p90_ms = 1e-6 * static_cast<double>(h.Quantile(0.9));
  s.p99_ms = 1e-6 * static_cast<double>(h.Quantile(0.99));
  s.p999_ms = 1e-6 * static_cast<double>(h.Quantile(0.999));
  s.max_ms = 1e-6 * static_cast<double>(h.max_ns());
  return s;
}

namespace {

// One server of a run: its options (the run's, with its own target, label
// and server pid), sessions and samples. Not movable: `run` refers to
// `options`, the streams to `run`.
struct Leg {
  explicit Leg(const LoadgenOptions& o) : options(o), run(options) {}
  LoadgenOptions options;
  RunState run;
  std::vector<std::shared_ptr<grpc::Channel>> channels;
  std::vector<std::unique_ptr<v1::HandLift::Stub>> stubs;
  std::vector<std::unique_ptr<SessionStream>> streams;
  std::vector<SessionStream*> by_session;  // nullptr where the open failed
  std::vector<v1::OpenSessionResponse> opened;
  ProcSample server_start, server_end;
  double server_huge_mb = -1;
};

absl::Status ValidateInterleave(const LoadgenOptions& o, const InterleaveOptions& il) {
  auto bad = [](const std::string& why) { return absl::InvalidArgumentError(why); };
  if (il.target.empty()) return bad("--interleave-target: empty");
  if (il.target == o.target) {
    return bad(absl::StrCat("--interleave-target: ", il.target,
                            " is --target too; interleaving needs two servers"));
  }
  if (!(il.slice_s >= 0.5) || il.slice_s > 600) {
    return bad("--interleave-slice: must be in [0.5, 600] s");
  }
  if (!(il.settle_s >= 0) || il.settle_s > il.slice_s / 2) {
    return bad("--interleave-settle: must be in [0, half of --interleave-slice]");
  }
  if (o.ramp_s > 0) return bad("--ramp: not with --interleave-target (every turn starts at once)");
  return absl::OkStatus();
}

// The load of `o` against every leg's server, in turns of `il` when there
// are two legs (il unused with one).
absl::StatusOr<std::vector<LoadReport>> RunLegs(const LoadgenOptions& o,
                                                std::vector<std::unique_ptr<Leg>>& legs,
                                                const InterleaveOptions& il) {
  const bool interleaved = legs.size() > 1;
  std::vector<LoadReport> reports(legs.size());
  std::vector<int> machine_cpus;
  {
    absl::StatusOr<std::vector<int>> allowed = AllowedCpus();
    if (!allowed.ok()) return allowed.status();
    machine_cpus = *std::move(allowed);
  }
  std::vector<int> loadgen_cpus = machine_cpus;
  if (!o.cpus.empty()) {
    for (int c : o.cpus) {
      if (!std::binary_search(machine_cpus.begin(), machine_cpus.end(), c)) {
        return absl::InvalidArgumentError(absl::StrCat("--cpus: CPU ", c,
                                                       " is not one this process may run on (",
                                                       FormatCpuList(machine_cpus), ")"));
      }
    }
    // Before any traffic, and before this run's gRPC threads start, so they
    // inherit it; threads gRPC started earlier are moved too.
    if (absl::Status s = ConfineProcess(o.cpus); !s.ok()) return s;
    loadgen_cpus = o.cpus;
  }
  // The caller's threads get their CPUs back however the run ends.
  absl::Cleanup restore_cpus = [confined = !o.cpus.empty(), cpus = machine_cpus] {
    if (confined) ConfineProcess(cpus).IgnoreError();
  };
  std::string prefix = o.user_prefix;
  if (prefix.empty()) {
    prefix = absl::StrCat("loadgen-", getpid(), "-", absl::ToUnixMillis(absl::Now()), "-");
  }

  // The synthetic users (the slow part of start-up, before any traffic),
  // the same for every server.
  std::vector<UserInput> users;
  users.reserve(static_cast<size_t>(o.sessions));
  for (int i = 0; i < o.sessions; ++i) {
    absl::StatusOr<UserInput> u = MakeUser(o, i);
    if (!u.ok()) return u.status();
    users.push_back(*std::move(u));
  }

  for (auto& leg : legs) {
    for (int c = 0; c < o.channels; ++c) {
      grpc::ChannelArguments args;
      // Separate connections: one HTTP/2 connection per channel.
      args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
      args.SetInt("handlift.loadgen.channel", c);
      leg->channels.push_back(
          grpc::CreateCustomChannel(leg->options.target, grpc::InsecureChannelCredentials(), args));
      leg->stubs.push_back(v1::HandLift::NewStub(leg->channels.back()));
    }
    for (auto& ch : leg->channels) {
      if (!ch->WaitForConnected(DeadlineIn(o.open_timeout_s))) {
        return absl::UnavailableError(
            absl::StrCat(leg->options.target, ": cannot connect within ", o.open_timeout_s, " s"));
      }
    }
  }

  // The measured window: `duration_s` long, or, interleaved, as many cycles
  // of one turn per server as give each server duration_s of measured time.
  const int64_t slice_ns = static_cast<int64_t>(il.slice_s * 1e9);
  const int64_t settle_ns = static_cast<int64_t>(il.settle_s * 1e9);
  const int64_t cycle_ns = interleaved ? slice_ns * std::ssize(legs) : 0;
  const int turns =
      interleaved ? static_cast<int>(std::ceil(o.duration_s / (il.slice_s - il.settle_s) - 1e-9))
                  : 0;
  const int64_t span_ns =
      interleaved ? turns * cycle_ns : static_cast<int64_t>(std::ceil(o.duration_s * 1e9));
  for (auto& leg : legs) {
    RunState& run = leg->run;
    constexpr int64_t kMaxSlices = 600;
    run.slice_ns = std::max<int64_t>(1'000'000'000, (span_ns + kMaxSlices - 1) / kMaxSlices);
    absl::MutexLock lock(&run.mu);
    run.slices.resize(static_cast<size_t>((span_ns + run.slice_ns - 1) / run.slice_ns));
    run.turn_rtt.resize(static_cast<size_t>(turns));
  }
  // Declared after the legs' streams, so it is destroyed first: its threads
  // are joined before the streams their events refer to go away. One set of
  // pollers for every leg, as for one: the generator's threads are the same.
  Pollers pollers(o.pollers);
  // Open every session first, so session set-up is not in the measurement.
  for (auto& leg : legs) {
    leg->by_session.assign(static_cast<size_t>(o.sessions), nullptr);
    for (int i = 0; i < o.sessions; ++i) {
      v1::OpenSessionRequest req;
      *req.mutable_camera() = users[static_cast<size_t>(i)].camera;
      req.set_handedness(users[static_cast<size_t>(i)].hand);
      req.set_layout(v1::KEYPOINT_LAYOUT_MEDIAPIPE_21);
      req.set_user_id(absl::StrCat(prefix, i));
      req.mutable_calibration()->set_mode(v1::CALIBRATION_MODE_AUTO);
      req.mutable_calibration()->set_frames(static_cast<uint32_t>(o.calibration_frames));
      grpc::ClientContext ctx;
      ctx.set_deadline(DeadlineIn(o.open_timeout_s));
      v1::OpenSessionResponse resp;
      v1::HandLift::Stub* stub = leg->stubs[static_cast<size_t>(i % o.channels)].get();
      grpc::Status s = stub->OpenSession(&ctx, req, &resp);
      if (!s.ok()) {
        leg->run.Error(absl::StrCat("open/", CodeName(s.error_code())));
        continue;
      }
      leg->opened.push_back(resp);
      leg->streams.push_back(
          std::make_unique<SessionStream>(&leg->run, i, &users[static_cast<size_t>(i)], stub,
                                          pollers.queue(static_cast<size_t>(i)), resp));
      leg->by_session[static_cast<size_t>(i)] = leg->streams.back().get();
    }
    if (leg->streams.empty()) {
      absl::MutexLock lock(&leg->run.mu);
      std::string why;
      for (const auto& [k, v] : leg->run.errors) absl::StrAppend(&why, " ", k, " x", v);
      return absl::UnavailableError(
          absl::StrCat(leg->options.target, ": no session could be opened:", why));
    }
  }
  // Before the traffic: starting its threads takes a while, and must not
  // delay the window's first sends. It counts from the window's start.
  std::unique_ptr<HostProbe> host_probe;
  std::string host_probe_not_run;
  if (o.host_probe_ms > 0) {
    // Every CPU of the machine, the server's too, not only the generator's.
    auto probe =
        HostProbe::Start(static_cast<int64_t>(o.host_probe_ms * 1e6),
                         static_cast<int64_t>(o.host_probe_threshold_ms * 1e6), machine_cpus);
    if (probe.ok()) {
      host_probe = *std::move(probe);
    } else {
      host_probe_not_run = std::string(probe.status().message());
    }
  }
  for (auto& leg : legs) {
    for (auto& s : leg->streams) s->Start();
  }

  const int n = o.sessions;
  const int64_t t0 = NowNs() + 20'000'000;  // first frame in 20 ms
  const int64_t period = static_cast<int64_t>(1e9 / o.rate_hz);
  if (interleaved) {
    for (size_t l = 0; l < legs.size(); ++l) {
      RunState& run = legs[l]->run;
      run.leg = static_cast<int>(l);
      run.legs = static_cast<int>(legs.size());
      run.turn_origin_ns.store(t0);
      run.settle_ns.store(settle_ns);
      run.turn_ns.store(slice_ns);
    }
  }
  // Whose turn it is at `t` (from t0 on): turns of slice_ns, legs in order.
  auto leg_at = [&](int64_t t) -> size_t {
    if (!interleaved || t < t0) return 0;
    return static_cast<size_t>(legs[0]->run.TurnOf(t) % std::ssize(legs));
  };
  MachineSample machine_start, machine_end;
  // Every process's CPU at the window's start, read on a thread of its own:
  // reading a hundred /proc files would hold the sends up for a millisecond.
  ProcessesSample processes_start, processes_end;
  std::thread processes_start_reader;
  auto join_processes_start = absl::MakeCleanup([&processes_start_reader] {
    if (processes_start_reader.joinable()) processes_start_reader.join();
  });
  const std::vector<int> kdamonds = FindKdamondThreads();
  double kdamond_start_s = 0, kdamond_end_s = 0;
  auto kdamond_cpu_s = [&kdamonds] {
    double s = 0;
    for (int pid : kdamonds) s += SampleProcess(pid).cpu_s;
    return s;
  };
  rusage self_start{}, self_end{};
  int64_t window_start_ns = 0;
  const double loadavg_start = LoadAverage1();

  // The measured window is planned once the warm-up is over (every leg's
  // calibrations too, if asked), to start at once, or, interleaved, at the
  // next cycle's start; it starts (the samples it is measured by are taken)
  // when that moment has come.
  int64_t planned_start_ns = kNever;
  bool window_started = false;
  auto window_tick = [&](int64_t now) {
    if (window_started) return;
    if (planned_start_ns == kNever) {
      const double since = 1e-9 * static_cast<double>(now - t0);
      if (since < o.warmup_s) return;
      int calibrations_open = 0;
      for (auto& leg : legs) calibrations_open += leg->run.calibrations_open.load();
      if (o.warmup_until_calibrated && calibrations_open > 0 && since < o.warmup_max_s) return;
      planned_start_ns = now;
      if (interleaved) {
        planned_start_ns = t0 + (now - t0 + cycle_ns - 1) / cycle_ns * cycle_ns;
      }
      for (auto& leg : legs) {
        leg->run.measure_end_ns.store(planned_start_ns + span_ns);
        leg->run.measure_start_ns.store(planned_start_ns);
      }
    }
    if (now < planned_start_ns) return;
    window_started = true;
    window_start_ns = now;
    for (auto& leg : legs) {
      if (leg->options.server_pid > 0) leg->server_start = SampleProcess(leg->options.server_pid);
    }
    machine_start = SampleMachine();
    processes_start_reader =
        std::thread([&processes_start] { processes_start = SampleAllProcesses(); });
    kdamond_start_s = kdamond_cpu_s();
    getrusage(RUSAGE_SELF, &self_start);
    if (host_probe) host_probe->CountFrom(planned_start_ns);
  };
  auto window_end = [&] {
    return planned_start_ns == kNever ? kNever : planned_start_ns + span_ns;
  };

  if (o.mode == Mode::kOpenLoop) {
    // Session i's k-th frame is due at t0 + k T + i T / n (an even spread),
    // from its ramp start on, to the server whose turn it is then.
    const int64_t ramp_ns = static_cast<int64_t>(o.ramp_s * 1e9);
    for (int64_t event = 0;; ++event) {
      const int i = static_cast<int>(event % n);
      const int64_t k = event / n;
      const int64_t due = t0 + k * period + static_cast<int64_t>(i) * period / n;
      window_tick(NowNs());
      if (due >= window_end()) break;
      if (due - t0 < ramp_ns / n * i) continue;  // not started yet
      if (due > NowNs()) SleepUntilNs(due);
      SessionStream* stream = legs[leg_at(due)]->by_session[static_cast<size_t>(i)];
      if (stream != nullptr) stream->Schedule(due);
    }
  } else {
    SleepUntilNs(t0);
    size_t primed = 0;  // of legs[0]'s streams, on the ramp (one leg only)
    size_t turn = std::numeric_limits<size_t>::max();
    while (NowNs() < window_end()) {
      const int64_t now = NowNs();
      if (interleaved) {
        if (const size_t l = leg_at(now); l != turn) {
          // Turn over: the other servers' replies are no longer refilled
          // (RunState::OwnTurn), this one's windows are filled again.
          turn = l;
          for (auto& s : legs[l]->streams) s->Prime();
        }
      } else {
        // Sessions join on the ramp.
        std::vector<std::unique_ptr<SessionStream>>& streams = legs[0]->streams;
        for (; primed < streams.size(); ++primed) {
          const double at = n > 1 ? o.ramp_s * static_cast<double>(primed) / n : 0;
          if (NowNs() < t0 + static_cast<int64_t>(at * 1e9)) break;
          streams[primed]->Prime();
        }
      }
      window_tick(NowNs());
      int64_t wake = std::min(window_end(), NowNs() + 5'000'000);
      if (interleaved) wake = std::min(wake, t0 + (legs[0]->run.TurnOf(now) + 1) * slice_ns);
      SleepUntilNs(wake);
    }
  }
  const int64_t window_end_ns = NowNs();
  if (host_probe) host_probe->CountUntil(window_end());
  for (auto& leg : legs) leg->run.stop_sending.store(true);
  for (auto& leg : legs) {
    if (leg->options.server_pid > 0) leg->server_end = SampleProcess(leg->options.server_pid);
  }
  machine_end = SampleMachine();
  if (processes_start_reader.joinable()) {
    processes_start_reader.join();
    processes_end = SampleAllProcesses();
  }
  kdamond_end_s = kdamond_cpu_s();
  getrusage(RUSAGE_SELF, &self_end);
  const double loadavg_end = LoadAverage1();
  HostProbeResult probed;
  if (host_probe) probed = host_probe->Stop();
  // Last: reading it walks the servers' page tables, in this process's time.
  for (auto& leg : legs) {
    if (leg->options.server_pid > 0) leg->server_huge_mb = AnonHugePagesMb(leg->options.server_pid);
  }

  // Drain: wait for the replies still due, then end every stream.
  const int64_t drain_deadline = NowNs() + static_cast<int64_t>(o.drain_s * 1e9);
  while (NowNs() < drain_deadline) {
    int outstanding = 0;
    for (auto& leg : legs) {
      for (auto& s : leg->streams) outstanding += s->Outstanding();
    }
    if (outstanding == 0) break;
    SleepUntilNs(NowNs() + 5'000'000);
  }
  for (auto& leg : legs) {
    for (auto& s : leg->streams) s->Finish();
  }
  for (auto& leg : legs) {
    for (auto& s : leg->streams) {
      const double left = std::max(0.5, 1e-9 * static_cast<double>(drain_deadline - NowNs()));
      if (!s->WaitDone(absl::Seconds(left))) {
        s->Cancel();
        s->WaitDone(absl::InfiniteDuration());
      }
    }
  }
  for (auto& leg : legs) {
    for (size_t i = 0; i < leg->opened.size(); ++i) {
      grpc::ClientContext ctx;
      ctx.set_deadline(DeadlineIn(5));
      v1::CloseSessionRequest req;
      req.set_session_id(leg->opened[i].session_id());
      req.set_resume_token(leg->opened[i].resume_token());
      v1::CloseSessionResponse resp;
      const size_t channel = static_cast<size_t>(leg->streams[i]->index()) % leg->stubs.size();
      grpc::Status s = leg->stubs[channel]->CloseSession(&ctx, req, &resp);
      if (!s.ok()) leg->run.Error(absl::StrCat("close/", CodeName(s.error_code())));
    }
  }

  // The reports.
  const int64_t measure_start = planned_start_ns;
  const bool measured = window_started;
  const double span_s = measured ? 1e-9 * static_cast<double>(window_end_ns - window_start_ns) : 0;
  // Interleaved, each server's own measured time: its turns, less their
  // settling starts.
  const double own_s = !measured ? 0 : interleaved ? turns * (il.slice_s - il.settle_s) : span_s;
  double servers_cpu_s = 0;
  for (auto& leg : legs) {
    if (leg->server_start.ok && leg->server_end.ok) {
      servers_cpu_s += leg->server_end.cpu_s - leg->server_start.cpu_s;
    }
  }
  // The span's, shared by every leg's report.
  double others_own_cores = -1;
  {
    std::vector<int> excluded = {static_cast<int>(getpid())};
    for (auto& leg : legs) {
      if (leg->options.server_pid > 0) excluded.push_back(leg->options.server_pid);
    }
    const double others_s = OtherProcessesCpuS(processes_start, processes_end, excluded);
    if (others_s >= 0 && span_s > 0) others_own_cores = others_s / span_s;
  }
  for (size_t l = 0; l < legs.size(); ++l) {
    Leg& leg = *legs[l];
    RunState& run = leg.run;
    LoadReport& report = reports[l];
    report.options = leg.options;
    report.machine_cpus = machine_cpus;
    report.loadgen_cpus = loadgen_cpus;
    report.loadavg_start = loadavg_start;
    report.loadavg_end = loadavg_end;
    report.host_probe.not_run_reason = host_probe_not_run;
    report.sessions_opened = static_cast<int>(leg.streams.size());
    if (interleaved) {
      InterleaveSummary& s = report.interleave;
      const Leg& other = *legs[1 - l];
      s.on = true;
      s.with_label = other.options.label;
      s.with_target = other.options.target;
      s.slice_s = il.slice_s;
      s.settle_s = il.settle_s;
      s.turns = turns;
      s.position = static_cast<int>(l);
      s.span_s = span_s;
    }
    for (auto& st : leg.streams) {
      SessionStream::Totals t = st->totals();
      for (FrameRecord& f : t.frames) {
        f.scheduled_ns -= measure_start;
        f.sent_ns -= measure_start;
        if (f.status_code < 0) continue;  // unanswered: the rest stay -1
        f.received_ns -= measure_start;
        if (leg.options.server_pid > 0) {
          f.server_receive_ns -= measure_start;
          f.server_send_ns -= measure_start;
        }
      }
      report.frames.insert(report.frames.end(), t.frames.begin(), t.frames.end());
      report.frames_sent += t.sent;
      report.frames_answered += t.answered;
      report.frames_skipped_by_server += t.skipped;
      report.frames_dropped_reported += t.dropped_reported;
      report.frames_unanswered_at_end += t.unanswered_at_end;
      report.client_queue_dropped += t.client_queue_dropped;
      if (t.cancelled) {
        run.Error("stream/CANCELLED_AT_DRAIN_TIMEOUT");
      } else if (!t.status.ok()) {
        run.Error(absl::StrCat("stream/", CodeName(t.status.error_code())));
      }
      if (t.calibrating) {
        ++report.sessions_calibrating;
        if (t.calibrated) {
          ++report.sessions_calibrated;
          report.calibration_times_s.push_back(t.calibration_time_s);
        } else if (t.calibration_over) {
          ++report.sessions_calibration_failed;
        }
      }
    }
    std::sort(report.calibration_times_s.begin(), report.calibration_times_s.end());
    int64_t own_late_count = 0, own_late_total_ns = 0, own_late_max_ns = 0;
    int64_t answered_all_turns = 0;
    {
      absl::MutexLock lock(&run.mu);
      report.errors = run.errors;
      for (const auto& [k, v] : run.errors) report.total_errors += v;
      report.window_sent = run.window_sent;
      report.window_sent_off_turn = run.window_sent_off_turn;
      report.window_answered_ok = run.window_ok;
      report.window_ok_tracked = run.window_ok_tracked;
      report.window_ok_start_profile = run.window_ok_start_profile;
      Histogram rtt_scheduled, to_server;
      for (const RunState::Slice& slice : run.slices) {
        rtt_scheduled.Merge(slice.rtt_scheduled);
        to_server.Merge(slice.to_server);
      }
      report.rtt = LatencySummary::Of(run.rtt);
      report.rtt_scheduled = LatencySummary::Of(rtt_scheduled);
      report.warmup_rtt = LatencySummary::Of(run.warmup_rtt);
      report.send_lag = LatencySummary::Of(run.send_lag);
      report.server_time = LatencySummary::Of(run.server_time);
      report.to_server = LatencySummary::Of(to_server);
      report.from_server = LatencySummary::Of(run.from_server);
      report.rtt_histogram = run.rtt;
      report.turn_rtt_histograms = run.turn_rtt;
      report.rtt_scheduled_histogram = rtt_scheduled;
      report.interval_s = 1e-9 * static_cast<double>(run.slice_ns);
      const int64_t window_p99 = rtt_scheduled.Quantile(0.99);
      std::vector<int> interval_of(run.slices.size(), -1);
      for (size_t i = 0; i < run.slices.size(); ++i) {
        const RunState::Slice& slice = run.slices[i];
        // Interleaved, the other server's turns are not this one's intervals.
        if (interleaved && slice.rtt_scheduled.count() == 0 && slice.send_lag_max_ns == 0) continue;
        interval_of[i] = static_cast<int>(report.intervals.size());
        IntervalSummary& out = report.intervals.emplace_back();
        out.start_s = report.interval_s * static_cast<double>(i);
        out.rtt_scheduled = LatencySummary::Of(slice.rtt_scheduled);
        out.to_server = LatencySummary::Of(slice.to_server);
        out.send_lag_max_ms = 1e-6 * static_cast<double>(slice.send_lag_max_ns);
        out.server_time_max_ms = 1e-6 * static_cast<double>(slice.server_time_max_ns);
        out.over_window_p99 = slice.rtt_scheduled.CountAbove(window_p99);
        if (host_probe) out.host_late_max_ms = 0;
      }
      // The probe's late wake-ups, into the slices their deadlines fall in;
      // interleaved, those of this server's turns are its own figures.
      for (const LateWakeup& w : probed.late) {
        if (!run.Measured(w.deadline_ns)) continue;
        ++own_late_count;
        own_late_total_ns += w.late_ns;
        own_late_max_ns = std::max(own_late_max_ns, w.late_ns);
        const int k = interval_of[run.SliceIndex(w.deadline_ns)];
        if (k < 0) continue;
        double& worst = report.intervals[static_cast<size_t>(k)].host_late_max_ms;
        worst = std::max(worst, 1e-6 * static_cast<double>(w.late_ns));
      }
      const bool any_calibration = report.sessions_calibrating > 0;
      report.server_mode = run.max_lift_time_us == 0 && !any_calibration ? "echo" : "service";
      answered_all_turns = run.window_ok_all_turns;
    }
    report.measured_window_s = own_s;
    report.warmup_used_s = measured ? 1e-9 * static_cast<double>(measure_start - t0) : 0;
    report.window_start_monotonic_ns = measured ? measure_start : 0;
    if (own_s > 0) {
      report.offered_fps = static_cast<double>(report.window_sent) / own_s;
      report.achieved_fps = static_cast<double>(report.window_answered_ok) / own_s;
      auto cpu = [](const rusage& u) {
        return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
               1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
      };
      report.loadgen_cpu_cores = (cpu(self_end) - cpu(self_start)) / span_s;
    }
    if (const MachineCores cores = CoresBetween(machine_start, machine_end);
        cores.ok && span_s > 0) {
      MachineUsage& m = report.machine;
      m.sampled = true;
      m.cpus = cores.cpus;
      m.busy_cores = cores.busy;
      m.steal_cores = cores.steal;
      m.other_cores = m.busy_cores - report.loadgen_cpu_cores - servers_cpu_s / span_s;
      if (!kdamonds.empty()) m.kdamond_cpu_s = kdamond_end_s - kdamond_start_s;
    }
    report.machine.others_own_cores = others_own_cores;
    if (host_probe) {
      HostProbeSummary& h = report.host_probe;
      h.ran = true;
      h.period_ms = 1e-6 * static_cast<double>(host_probe->period_ns());
      h.threshold_ms = 1e-6 * static_cast<double>(host_probe->threshold_ns());
      h.cpus = probed.cpus;
      h.wakeups = probed.wakeups;
      h.late_count = probed.late_count;
      h.late_total_ms = 1e-6 * static_cast<double>(probed.late_total_ns);
      h.max_late_ms = 1e-6 * static_cast<double>(probed.max_late_ns);
      if (interleaved) {
        // The pauses that fell in this server's measured turns.
        h.late_count = own_late_count;
        h.late_total_ms = 1e-6 * static_cast<double>(own_late_total_ns);
        h.max_late_ms = 1e-6 * static_cast<double>(own_late_max_ns);
      }
      h.work_us_p50 = 1e-3 * static_cast<double>(probed.work.Quantile(0.5));
      h.work_us_p99 = 1e-3 * static_cast<double>(probed.work.Quantile(0.99));
    }
    if (leg.options.server_pid > 0 && leg.server_start.ok && leg.server_end.ok) {
      ServerUsage& u = report.server;
      u.sampled = true;
      u.cpu_s = leg.server_end.cpu_s - leg.server_start.cpu_s;
      // Interleaved: over its turns, settling starts included (idle in the
      // other's, it spends next to nothing there).
      const double turns_s = interleaved ? turns * il.slice_s : own_s;
      const int64_t answered = interleaved ? answered_all_turns : report.window_answered_ok;
      u.cpu_cores = turns_s > 0 ? u.cpu_s / turns_s : 0;
      u.cpu_s_per_frame = answered > 0 ? u.cpu_s / static_cast<double>(answered) : 0;
      u.rss_mb_start = leg.server_start.rss_mb;
      u.rss_mb_end = leg.server_end.rss_mb;
      u.rss_mb_peak = leg.server_end.hwm_mb;
      u.anon_huge_mb_end = leg.server_huge_mb;
    }
  }
  return reports;
}

}  // namespace

absl::StatusOr<LoadReport> RunLoad(const LoadgenOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  std::vector<std::unique_ptr<Leg>> legs;
  legs.push_back(std::make_unique<Leg>(options));
  absl::StatusOr<std::vector<LoadReport>> reports = RunLegs(options, legs, InterleaveOptions());
  if (!reports.ok()) return reports.status();
  return std::move(reports->front());
}

absl::StatusOr<std::vector<LoadReport>> RunInterleaved(const LoadgenOptions& options,
                                                       const InterleaveOptions& other) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  if (absl::Status s = ValidateInterleave(options, other); !s.ok()) return s;
  LoadgenOptions second = options;
  second.target = other.target;
  second.label = other.label;
  second.server_pid = other.server_pid;
  // The other server's turn comes first in every cycle.
  std::vector<std::unique_ptr<Leg>> legs;
  legs.push_back(std::make_unique<Leg>(second));
  legs.push_back(std::make_unique<Leg>(options));
  absl::StatusOr<std::vector<LoadReport>> reports = RunLegs(options, legs, other);
  if (!reports.ok()) return reports.status();
  std::vector<LoadReport> out;
  out.push_back(std::move((*reports)[1]));
  out.push_back(std::move((*reports)[0]));
  return out;
}

}  // namespace handlift::loadgen
