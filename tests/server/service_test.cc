// In-process integration tests of the lifting service: a real gRPC server on
// an ephemeral 127.0.0.1 port, real core lifting, synthetic hands.
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <random>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "server/convert.h"
#include "server/metrics.h"
#include "server_test_util.h"

namespace handlift::server::testing {
namespace {

using ::testing::HasSubstr;

constexpr int kHealthServing = 1;
constexpr int kHealthNotServing = 2;

double JointError(const v1::Pose& pose, const Joints3& truth) {
  double worst = 0;
  for (int j = 0; j < kNumJoints; ++j) {
    const v1::Vec3& p = pose.joints(j);
    worst = std::max(worst, (Eigen::Vector3d(p.x(), p.y(), p.z()) - truth[j]).norm());
  }
  return worst;
}

class ServiceTest : public ::testing::Test {
 protected:
  void Start(ServerOptions options = TestOptions()) {
    ts_ = StartTestServer(options);
    ASSERT_NE(ts_, nullptr);
  }
  // Start() with a memory store the test can read after the server's
  // shutdown (the server owns it; it lives as long as ts_).
  ProfileStore* StartWithMemoryStore(const ServerOptions& options) {
    auto store = NewMemoryProfileStore();
    ProfileStore* const view = store.get();
    ts_ = StartTestServer(options, std::move(store));
    EXPECT_NE(ts_, nullptr);
    return view;
  }
  v1::HandLift::Stub* stub() { return ts_->stub.get(); }
  // Start() with each collected calibration frame taking `frame_delay` to
  // feed and CloseSession waiting at most `close_wait`, then
  // CloseACalibrationWindow() for `user`: its session, still solving.
  v1::OpenSessionResponse StartAndCloseAWindow(absl::Duration frame_delay,
                                               absl::Duration close_wait, const std::string& user,
                                               int control_workers = 2);
  std::unique_ptr<TestServer> ts_;
};

TEST_F(ServiceTest, SessionLifecycle) {
  Start();
  SynthInput in = MakeSynthInput(/*seed=*/11, /*frames=*/30);
  ASSERT_EQ(in.frames.size(), 30u);
  v1::OpenSessionResponse open = MustOpen(stub(), OpenRequest(in));
  EXPECT_FALSE(open.session_id().empty());
  EXPECT_GE(open.resume_token().size(), 32u);
  EXPECT_EQ(open.profile_source(), v1::PROFILE_SOURCE_DEFAULT);
  EXPECT_EQ(open.calibration_state(), v1::CALIBRATION_STATE_TRACKING);  // mode OFF

  v1::SessionInfo info;
  ASSERT_TRUE(GetSession(stub(), open, &info).ok());
  EXPECT_EQ(info.state(), v1::SESSION_STATE_OPEN);

  // Lift with the true profile so the answer can be checked against truth.
  v1::OpenSessionRequest req = OpenRequest(in);
  ProfileToProto(in.sequence.profile, req.mutable_profile());
  v1::OpenSessionResponse exact = MustOpen(stub(), req);
  EXPECT_EQ(exact.profile_source(), v1::PROFILE_SOURCE_EXPLICIT);
  {
    StreamClient stream(stub(), exact.session_id(), exact.resume_token());
    ASSERT_TRUE(StreamPaced(stream, in.frames, in.frames.size()));
    ASSERT_TRUE(WaitForSession(stub(), exact, [](const v1::SessionInfo& i) {
      return i.state() == v1::SESSION_STATE_TRACKING;
    }));
    stream.WritesDone();
    EXPECT_TRUE(stream.Finish().ok());
    std::vector<v1::PoseOut> replies = stream.replies();
    ASSERT_EQ(replies.size(), in.frames.size());
    double worst = 0;
    for (size_t i = 0; i < replies.size(); ++i) {
      const v1::PoseOut& r = replies[i];
      EXPECT_EQ(r.seq(), i);
      EXPECT_EQ(r.capture_time_ns(), in.frames[i].capture_time_ns());
      EXPECT_EQ(r.status().code(), 0) << r.status().message();
      EXPECT_GT(r.server_receive_time_ns(), 0);
      EXPECT_GE(r.server_send_time_ns(), r.server_receive_time_ns());
      ASSERT_EQ(r.pose().joints_size(), kNumJoints);
      EXPECT_EQ(r.pose().theta_rad_size(), 15);
      EXPECT_EQ(r.pose().gamma_rad_size(), 5);
      const v1::Quaternion& q = r.pose().hand_rotation();
      EXPECT_NEAR(q.w() * q.w() + q.x() * q.x() + q.y() * q.y() + q.z() * q.z(), 1.0, 1e-9);
      EXPECT_EQ(r.frames_dropped(), 0u);
      worst = std::max(worst, JointError(r.pose(), in.sequence.joints[i]));
    }
    // Exact 2D with the true profile: metres, camera frame, within 5 mm.
    EXPECT_LT(worst, 0.005);
  }
  // The server notices the end of the stream asynchronously.
  ASSERT_TRUE(WaitForSession(stub(), exact, [](const v1::SessionInfo& i) {
    return i.state() == v1::SESSION_STATE_DETACHED;
  }));
  ASSERT_TRUE(GetSession(stub(), exact, &info).ok());
  EXPECT_EQ(info.frames_received(), in.frames.size());
  EXPECT_EQ(info.frames_lifted(), in.frames.size());

  grpc::ClientContext ctx;
  v1::CloseSessionRequest close;
  close.set_session_id(exact.session_id());
  close.set_resume_token(exact.resume_token());
  v1::CloseSessionResponse closed;
  ASSERT_TRUE(stub()->CloseSession(&ctx, close, &closed).ok());
  EXPECT_EQ(closed.final_info().state(), v1::SESSION_STATE_CLOSED);
  EXPECT_EQ(closed.final_info().frames_lifted(), in.frames.size());
  grpc::Status s = GetSession(stub(), exact, &info);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(s.error_message(), HasSubstr("session_id"));
}

TEST_F(ServiceTest, CalibrationCompletesInStreamAndReturningUserSkipsIt) {
  Start();
  SynthInput in = MakeSynthInput(/*seed=*/21, /*frames=*/240);
  ASSERT_FALSE(in.frames.empty());
  v1::OpenSessionResponse open =
      MustOpen(stub(), OpenRequest(in, "alice", v1::CALIBRATION_MODE_AUTO, /*frames=*/60));
  EXPECT_EQ(open.profile_source(), v1::PROFILE_SOURCE_DEFAULT);
  EXPECT_EQ(open.calibration_state(), v1::CALIBRATION_STATE_CALIBRATING);
  EXPECT_EQ(open.calibration_frames(), 60u);

  StreamClient stream(stub(), open.session_id(), open.resume_token());
  // Keep streaming (the calibration runs off the hot path) until the switch.
  const bool calibrated = StreamUntilTracking(stream, in.frames,
                                              absl::Seconds(20 * HANDLIFT_TEST_TIME_SCALE));
  stream.WritesDone();
  ASSERT_TRUE(stream.Finish().ok());
  std::vector<v1::PoseOut> replies = stream.replies();
  ASSERT_TRUE(calibrated) << "calibration never finished; " << replies.size() << " replies";

  // Poses kept flowing while calibrating, with rising progress, then the
  // switch: TRACKING, CALIBRATED, generation 1, and it stays switched.
  size_t first_tracking = 0;
  while (replies[first_tracking].calibration_state() != v1::CALIBRATION_STATE_TRACKING) {
    ++first_tracking;
  }
  ASSERT_GE(first_tracking, 59u);  // at least the window was lifted first
  float last_progress = -1;
  for (size_t i = 0; i < first_tracking; ++i) {
    EXPECT_EQ(replies[i].status().code(), 0) << replies[i].status().message();
    EXPECT_EQ(replies[i].profile_source(), v1::PROFILE_SOURCE_DEFAULT);
    EXPECT_EQ(replies[i].profile_generation(), 0u);
    EXPECT_GE(replies[i].calibration_progress(), last_progress);
    EXPECT_LT(replies[i].calibration_progress(), 1.0f);
    last_progress = replies[i].calibration_progress();
  }
  EXPECT_GT(last_progress, 0.9f);
  for (size_t i = first_tracking; i < replies.size(); ++i) {
    EXPECT_EQ(replies[i].calibration_state(), v1::CALIBRATION_STATE_TRACKING);
    EXPECT_EQ(replies[i].profile_source(), v1::PROFILE_SOURCE_CALIBRATED);
    EXPECT_EQ(replies[i].profile_generation(), 1u);
    EXPECT_FLOAT_EQ(replies[i].calibration_progress(), 1.0f);
  }
  v1::SessionInfo info;
  ASSERT_TRUE(GetSession(stub(), open, &info).ok());
  EXPECT_EQ(info.profile_source(), v1::PROFILE_SOURCE_CALIBRATED);
  EXPECT_FALSE(info.calibration_message().empty());

  // Stored under the user id...
  grpc::ClientContext gctx;
  v1::GetProfileRequest greq;
  greq.set_user_id("alice");
  v1::GetProfileResponse stored;
  ASSERT_TRUE(stub()->GetProfile(&gctx, greq, &stored).ok());
  auto stored_profile = ProfileFromProto(stored.profile(), Handedness::kRight, "profile");
  ASSERT_TRUE(stored_profile.ok()) << stored_profile.status();
  auto session_profile = ProfileFromProto(info.profile(), Handedness::kRight, "profile");
  ASSERT_TRUE(session_profile.ok());
  EXPECT_EQ(*stored_profile, *session_profile);

  // ...so a returning user starts with it and does not calibrate.
  v1::OpenSessionResponse again =
      MustOpen(stub(), OpenRequest(in, "alice", v1::CALIBRATION_MODE_AUTO, 60));
  EXPECT_EQ(again.profile_source(), v1::PROFILE_SOURCE_STORED);
  EXPECT_EQ(again.calibration_state(), v1::CALIBRATION_STATE_TRACKING);
  StreamClient second(stub(), again.session_id(), again.resume_token());
  ASSERT_TRUE(second.Write(in.frames[0]));
  ASSERT_TRUE(second.WaitForCount(1));
  v1::PoseOut first = second.replies()[0];
  EXPECT_EQ(first.calibration_state(), v1::CALIBRATION_STATE_TRACKING);
  EXPECT_EQ(first.profile_source(), v1::PROFILE_SOURCE_STORED);
  EXPECT_FLOAT_EQ(first.calibration_progress(), 1.0f);
  // The left hand of the same user shares the profile (mirrored model).
  SynthInput left = MakeSynthInput(22, 10, 60, Handedness::kLeft);
  v1::OpenSessionResponse left_open =
      MustOpen(stub(), OpenRequest(left, "alice", v1::CALIBRATION_MODE_AUTO, 60));
  EXPECT_EQ(left_open.profile_source(), v1::PROFILE_SOURCE_STORED);
  EXPECT_EQ(left_open.profile().handedness(), v1::HANDEDNESS_LEFT);
}

TEST_F(ServiceTest, ResumeAfterKilledConnection) {
  Start();
  SynthInput in = MakeSynthInput(31, 40);
  v1::OpenSessionResponse open =
      MustOpen(stub(), OpenRequest(in, "", v1::CALIBRATION_MODE_AUTO, /*frames=*/1000));
  EXPECT_EQ(open.calibration_state(), v1::CALIBRATION_STATE_CALIBRATING);
  {
    StreamClient stream(stub(), open.session_id(), open.resume_token());
    ASSERT_TRUE(StreamPaced(stream, in.frames, 20));
    stream.Cancel();  // the connection dies mid-stream
    EXPECT_EQ(stream.Finish().error_code(), grpc::StatusCode::CANCELLED);
  }
  ASSERT_TRUE(WaitForSession(stub(), open, [](const v1::SessionInfo& i) {
    return i.state() == v1::SESSION_STATE_DETACHED;
  }));

  // Wrong token and unknown session are refused precisely.
  {
    StreamClient bad(stub(), open.session_id(), "not-the-token");
    grpc::Status s = bad.Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::PERMISSION_DENIED);
    EXPECT_THAT(s.error_message(), HasSubstr("resume_token"));
    StreamClient unknown(stub(), "no-such-session", open.resume_token());
    EXPECT_EQ(unknown.Finish().error_code(), grpc::StatusCode::NOT_FOUND);
    // An id no session can have is refused by its length, not quoted back
    // whole: 60 KB of it made a 60 KB trailer.
    const std::string huge(60000, 'x');
    StreamClient attached(stub(), huge, open.resume_token(), /*use_metadata=*/false);
    s = attached.Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), HasSubstr("session_id: must be at most 128 bytes, got 60000"));
    EXPECT_LT(s.error_message().size(), 200u);
    grpc::ClientContext ctx;
    v1::CloseSessionRequest close;
    close.set_session_id(huge);
    close.set_resume_token(open.resume_token());
    v1::CloseSessionResponse closed;
    s = stub()->CloseSession(&ctx, close, &closed);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_LT(s.error_message().size(), 200u);
  }

  // Resume (attaching in the first message this time): same session, same
  // calibration state, counters carry on.
  StreamClient resumed(stub(), open.session_id(), open.resume_token(), /*use_metadata=*/false);
  ASSERT_TRUE(resumed.WaitForCount(1));  // the attach acknowledgement
  v1::PoseOut ack = resumed.replies()[0];
  EXPECT_FALSE(ack.has_pose());
  EXPECT_EQ(ack.status().code(), 0);
  EXPECT_EQ(ack.calibration_state(), v1::CALIBRATION_STATE_CALIBRATING);
  const float progress_before = ack.calibration_progress();
  EXPECT_GT(progress_before, 0.0f);
  for (int i = 20; i < 40; ++i) {
    ASSERT_TRUE(resumed.Write(in.frames[i]));
    ASSERT_TRUE(resumed.WaitForCount(i - 20 + 2));
  }
  std::vector<v1::PoseOut> replies = resumed.replies();
  EXPECT_EQ(replies.back().seq(), 39u);
  EXPECT_EQ(replies.back().status().code(), 0);
  EXPECT_GT(replies.back().calibration_progress(), progress_before);
  v1::SessionInfo info;
  ASSERT_TRUE(GetSession(stub(), open, &info).ok());
  EXPECT_EQ(info.state(), v1::SESSION_STATE_CALIBRATING);
  EXPECT_EQ(info.frames_received(), 40u);
  EXPECT_EQ(info.streams_attached(), 2u);
}

TEST_F(ServiceTest, NewerStreamTakesOverTheSession) {
  Start();
  SynthInput in = MakeSynthInput(32, 4);
  v1::OpenSessionResponse open = MustOpen(stub(), OpenRequest(in));
  StreamClient first(stub(), open.session_id(), open.resume_token());
  ASSERT_TRUE(first.Write(in.frames[0]));
  ASSERT_TRUE(first.WaitForCount(1));
  StreamClient second(stub(), open.session_id(), open.resume_token());
  grpc::Status s = first.Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::ABORTED);
  EXPECT_THAT(s.error_message(), HasSubstr("superseded"));
  ASSERT_TRUE(second.Write(in.frames[1]));
  ASSERT_TRUE(second.WaitForCount(1));
  EXPECT_EQ(second.replies()[0].status().code(), 0);
}

// A client that gave up on a stream and resumed on a newer one: the old
// stream's attach may reach the server late. Numbered streams keep the
// newer one attached, by metadata and by attach message alike.
TEST_F(ServiceTest, AStaleNumberedStreamDoesNotTakeTheSessionFromItsSuccessor) {
  Start();
  SynthInput in = MakeSynthInput(32, 4);
  for (bool use_metadata : {true, false}) {
    SCOPED_TRACE(use_metadata ? "metadata" : "attach message");
    v1::OpenSessionResponse open = MustOpen(stub(), OpenRequest(in));
    StreamClient second(stub(), open.session_id(), open.resume_token(), use_metadata,
                        absl::Seconds(60), 2);
    ASSERT_TRUE(second.Write(in.frames[0]));
    ASSERT_TRUE(second.WaitUntil([](const std::vector<v1::PoseOut>& r) {
      return !r.empty() && r.back().has_pose();
    }));
    StreamClient first(stub(), open.session_id(), open.resume_token(), use_metadata,
                       absl::Seconds(60), 1);
    grpc::Status s = first.Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::ABORTED);
    EXPECT_THAT(s.error_message(), HasSubstr("stale stream"));
    // The newer stream lives on, and a still newer one takes over as usual.
    const size_t before = second.replies().size();
    ASSERT_TRUE(second.Write(in.frames[1]));
    ASSERT_TRUE(second.WaitForCount(before + 1));
    EXPECT_EQ(second.replies().back().status().code(), 0);
    EXPECT_FALSE(second.ended());
    StreamClient third(stub(), open.session_id(), open.resume_token(), use_metadata,
                       absl::Seconds(60), 3);
    ASSERT_TRUE(third.Write(in.frames[2]));
    ASSERT_TRUE(third.WaitUntil([](const std::vector<v1::PoseOut>& r) {
      return !r.empty() && r.back().has_pose();
    }));
    grpc::Status superseded = second.Finish();
    EXPECT_EQ(superseded.error_code(), grpc::StatusCode::ABORTED);
    EXPECT_THAT(superseded.error_message(), HasSubstr("superseded"));
    v1::SessionInfo info;
    ASSERT_TRUE(GetSession(stub(), open, &info).ok());
    EXPECT_EQ(info.streams_attached(), 2u);  // the stale one never attached
  }
}

TEST_F(ServiceTest, ABadStreamNumberIsRefusedByName) {
  Start();
  SynthInput in = MakeSynthInput(32, 4);
  v1::OpenSessionResponse open = MustOpen(stub(), OpenRequest(in));
  grpc::ClientContext ctx;
  ctx.set_deadline(DeadlineIn(absl::Seconds(10)));
  ctx.AddMetadata("handlift-session-id", open.session_id());
  ctx.AddMetadata("handlift-resume-token", open.resume_token());
  ctx.AddMetadata("handlift-stream-number", "two");
  auto stream = stub()->Stream(&ctx);
  v1::PoseOut out;
  while (stream->Read(&out)) {
  }
  grpc::Status s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("handlift-stream-number"));
  EXPECT_THAT(s.error_message(), HasSubstr("'two'"));
}

// An attach that names no session gets the code for "no session named"
// (FAILED_PRECONDITION, as a stream that never attaches), naming what the
// client sent: the attach message's field or the metadata key.
TEST_F(ServiceTest, AnAttachWithAnEmptySessionIdNamesTheFieldItCameIn) {
  Start();
  MustOpen(stub(), OpenRequest(MakeSynthInput(33, 1)));
  for (bool use_metadata : {false, true}) {
    SCOPED_TRACE(use_metadata ? "metadata" : "attach message");
    StreamClient stream(stub(), /*session_id=*/"", "some-token", use_metadata);
    grpc::Status s = stream.Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << s.error_message();
    EXPECT_THAT(s.error_message(),
                HasSubstr(use_metadata ? "metadata 'handlift-session-id': required"
                                       : "attach.session_id: required"));
  }
}

// The same behaviour whether an idle session's frame is lifted on the gRPC
// thread that read it (param true, the default) or on the lift pool.
class LiftModeTest : public ServiceTest, public ::testing::WithParamInterface<bool> {};
INSTANTIATE_TEST_SUITE_P(InlineOrPool, LiftModeTest, ::testing::Bool(),
                         [](const ::testing::TestParamInfo<bool>& info) {
                           return std::string(info.param ? "Inline" : "Pool");
                         });

TEST_P(LiftModeTest, NewestFrameWinsUnderAFloodingClient) {
  ServerOptions options = TestOptions();
  options.lift_inline = GetParam();
  options.test_lift_delay = absl::Milliseconds(20);  // the session lifts ~50 frames/s
  Start(options);
  SynthInput in = MakeSynthInput(41, 100);
  v1::OpenSessionResponse open = MustOpen(stub(), OpenRequest(in));
  StreamClient stream(stub(), open.session_id(), open.resume_token());
  const absl::Time t0 = absl::Now();
  for (const v1::FrameIn& f : in.frames) ASSERT_TRUE(stream.Write(f));  // as fast as possible
  const absl::Duration send_time = absl::Now() - t0;
  stream.WritesDone();
  ASSERT_TRUE(stream.Finish().ok());
  std::vector<v1::PoseOut> replies = stream.replies();
  ASSERT_FALSE(replies.empty());
  // Far fewer lifts than frames, never a backlog: about send_time / 20 ms,
  // plus the one in flight and the one waiting.
  EXPECT_LT(replies.size(), 50u) << "sent 100 frames in " << send_time;
  // The newest frame always wins its slot: the last frame is answered.
  EXPECT_EQ(replies.back().seq(), 99u);
  // Replies in increasing seq order; drops counted and reported.
  for (size_t i = 1; i < replies.size(); ++i) EXPECT_GT(replies[i].seq(), replies[i - 1].seq());
  EXPECT_EQ(replies.back().frames_dropped() + replies.size(), 100u);
  v1::SessionInfo info;
  ASSERT_TRUE(GetSession(stub(), open, &info).ok());
  EXPECT_EQ(info.frames_received(), 100u);
  EXPECT_EQ(info.frames_dropped() + info.frames_lifted(), 100u);
}

// A counter's value in the server's /metrics text (0 if absent).
double CounterValue(const Metrics& metrics, const std::string& name) {
  const std::string text = metrics.Render();
  for (size_t at = text.find(name); at != std::string::npos; at = text.find(name, at + 1)) {
    if ((at == 0 || text[at - 1] == '\n') && text.compare(at + name.size(), 1, " ") == 0) {
      return std::strtod(text.c_str() + at + name.size() + 1, nullptr);
    }
  }
  return 0;
}

TEST(DeferredSearchTest, OnlyTheDueFramesAnswerChangesAndTheSearchesRun) {
  // --defer-periodic-search: a frame due for the periodic search is answered
  // by tracking and its search runs after the reply, on the nice-19 search
  // pool. Against a server that searches inline, the same stream
  // must get the same answers but for those frames, bit for bit.
  SynthInput in = MakeSynthInput(43, 100);
  std::vector<v1::PoseOut> replies[2];
  double searches_deferred[2] = {0, 0}, run_on_pool[2] = {0, 0};
  for (int deferred = 0; deferred < 2; ++deferred) {
    ServerOptions options = TestOptions();
    options.lift_options.defer_periodic_search = deferred == 1;
    std::unique_ptr<TestServer> ts = StartTestServer(options);
    ASSERT_NE(ts, nullptr);
    v1::OpenSessionResponse open = MustOpen(ts->stub.get(), OpenRequest(in));
    // (A stream deadline for the waits below at their longest.)
    StreamClient stream(ts->stub.get(), open.session_id(), open.resume_token(),
                        /*use_metadata=*/true, absl::Seconds(600 * HANDLIFT_TEST_TIME_SCALE));
    Metrics& metrics = ts->server->metrics();
    for (size_t n = 0; n < in.frames.size(); ++n) {
      ASSERT_TRUE(stream.Write(in.frames[n]));
      ASSERT_TRUE(stream.WaitForCount(n + 1)) << "frame " << n;
      // Each deferred search runs on the pool before the next frame comes,
      // not on that frame (which would run it itself if the pool had not
      // started it). The server counts a deferral before the frame's reply,
      // so this wait sees it. The pool's threads are at nice 19: with another
      // test loading both cores (ctest -j) they wait for it, which took over
      // 10 s in a sanitizer run. A refused post (the pool's lock busy) ends
      // the wait at once and fails below.
      auto settled = [&metrics] {
        return CounterValue(metrics, "handlift_deferred_searches_run_on_pool_total") +
                   CounterValue(metrics, "handlift_deferred_searches_refused_total") >=
               CounterValue(metrics, "handlift_searches_deferred_total");
      };
      const absl::Time give_up = absl::Now() + absl::Seconds(60 * HANDLIFT_TEST_TIME_SCALE);
      while (!settled() && absl::Now() < give_up) absl::SleepFor(absl::Milliseconds(1));
      ASSERT_EQ(CounterValue(metrics, "handlift_deferred_searches_refused_total"), 0)
          << "the search pool refused frame " << n << "'s deferred search";
      ASSERT_GE(CounterValue(metrics, "handlift_deferred_searches_run_on_pool_total"),
                CounterValue(metrics, "handlift_searches_deferred_total"))
          << "the search pool did not run frame " << n << "'s deferred search within "
          << 60 * HANDLIFT_TEST_TIME_SCALE << " s";
    }
    stream.WritesDone();
    ASSERT_TRUE(stream.Finish().ok());
    replies[deferred] = stream.replies();
    ASSERT_EQ(replies[deferred].size(), in.frames.size());
    searches_deferred[deferred] = CounterValue(metrics, "handlift_searches_deferred_total");
    run_on_pool[deferred] = CounterValue(metrics, "handlift_deferred_searches_run_on_pool_total");
  }
  EXPECT_EQ(searches_deferred[0], 0);
  EXPECT_EQ(searches_deferred[1], 3);
  EXPECT_EQ(run_on_pool[1], 3);
  int due = 0;
  uint32_t carry = 0;  // a due frame's palm flip, reported on the next frame
  for (size_t n = 0; n < in.frames.size(); ++n) {
    const v1::Pose& inline_pose = replies[0][n].pose();
    const v1::Pose& deferred_pose = replies[1][n].pose();
    ASSERT_EQ(deferred_pose.joints_size(), kNumJoints) << "frame " << n;
    const bool inline_tracked = (inline_pose.flags() & v1::POSE_FLAG_TRACKED) != 0;
    const bool deferred_tracked = (deferred_pose.flags() & v1::POSE_FLAG_TRACKED) != 0;
    if (deferred_tracked && !inline_tracked) {
      ++due;  // a due frame: searched inline, tracked when deferred
      carry = inline_pose.flags() & v1::POSE_FLAG_PALM_FLIP_AMBIGUOUS;
      continue;
    }
    const uint32_t carried =
        deferred_tracked && carry != 0 ? carry | v1::POSE_FLAG_RESOLVED_FROM_PREVIOUS : 0;
    carry = 0;
    EXPECT_EQ(deferred_pose.flags(), inline_pose.flags() | carried) << "frame " << n;
    for (int j = 0; j < kNumJoints; ++j) {
      EXPECT_EQ(deferred_pose.joints(j).x(), inline_pose.joints(j).x()) << "frame " << n;
      EXPECT_EQ(deferred_pose.joints(j).y(), inline_pose.joints(j).y()) << "frame " << n;
      EXPECT_EQ(deferred_pose.joints(j).z(), inline_pose.joints(j).z()) << "frame " << n;
    }
  }
  // Frames 30, 60 and 90 (track_search_every 30: frame 0 searches, 1-29 track).
  EXPECT_EQ(due, 3);
}

TEST_F(ServiceTest, MalformedFramesGetPreciseStatusesAndTheStreamLivesOn) {
  Start();
  SynthInput in = MakeSynthInput(51, 2);
  v1::OpenSessionResponse open = MustOpen(stub(), OpenRequest(in));
  StreamClient stream(stub(), open.session_id(), open.resume_token());

  struct Case {
    std::function<void(v1::FrameIn*)> mutate;
    std::string expect;
  };
  std::vector<Case> cases = {
      {[](v1::FrameIn* f) { f->mutable_keypoints(3)->set_joint(27); }, "keypoints[3].joint"},
      {[](v1::FrameIn* f) { f->mutable_keypoints(5)->set_joint(4); }, "listed twice"},
      {[](v1::FrameIn* f) { f->mutable_keypoints(2)->set_u_px(std::nan("")); },
       "keypoints[2].u_px"},
      {[](v1::FrameIn* f) { f->mutable_keypoints(7)->set_v_px(INFINITY); }, "keypoints[7].v_px"},
      {[](v1::FrameIn* f) { f->mutable_keypoints(1)->set_confidence(1.5f); },
       "keypoints[1].confidence"},
      {[](v1::FrameIn* f) { f->mutable_keypoints()->DeleteSubrange(kThumbTip, 1); },
       "missing required joint 4 (thumb_tip)"},
      {[](v1::FrameIn* f) { f->clear_keypoints(); }, "missing required joint 0"},
  };
  uint64_t seq = 100;
  for (const Case& c : cases) {
    v1::FrameIn f = in.frames[0];
    f.set_seq(seq);
    c.mutate(&f);
    ASSERT_TRUE(stream.Write(f));
    ASSERT_TRUE(stream.WaitUntil([seq](const std::vector<v1::PoseOut>& r) {
      return !r.empty() && r.back().seq() == seq;
    })) << c.expect;
    const v1::PoseOut reply = stream.replies().back();
    EXPECT_EQ(reply.status().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT))
        << c.expect;
    EXPECT_THAT(reply.status().message(), HasSubstr(c.expect));
    EXPECT_FALSE(reply.has_pose());
    ++seq;
  }
  // The stream and the session are fine: a good frame lifts.
  v1::FrameIn good = in.frames[1];
  good.set_seq(seq);
  ASSERT_TRUE(stream.Write(good));
  ASSERT_TRUE(stream.WaitUntil(
      [seq](const std::vector<v1::PoseOut>& r) { return !r.empty() && r.back().seq() == seq; }));
  EXPECT_EQ(stream.replies().back().status().code(), 0);
  EXPECT_EQ(stream.replies().back().pose().joints_size(), kNumJoints);
  v1::SessionInfo info;
  ASSERT_TRUE(GetSession(stub(), open, &info).ok());
  EXPECT_EQ(info.frames_failed(), cases.size());
  EXPECT_EQ(info.frames_lifted(), 1u);
}

TEST_F(ServiceTest, FramesThatCannotBeLiftedAreNotCollectedForCalibration) {
  Start();
  SynthInput in = MakeSynthInput(52, 3);
  v1::OpenSessionResponse open =
      MustOpen(stub(), OpenRequest(in, "", v1::CALIBRATION_MODE_AUTO, /*frames=*/20));
  ASSERT_EQ(open.calibration_state(), v1::CALIBRATION_STATE_CALIBRATING);
  StreamClient stream(stub(), open.session_id(), open.resume_token());
  // Well-formed, but no palm fits keypoints that all lie on one pixel: the
  // lift fails, with the input named as the cause.
  for (uint64_t seq = 0; seq < 10; ++seq) {
    v1::FrameIn f = in.frames[0];
    f.set_seq(seq);
    for (v1::Keypoint& k : *f.mutable_keypoints()) {
      k.set_u_px(320);
      k.set_v_px(240);
    }
    ASSERT_TRUE(stream.Write(f));
    ASSERT_TRUE(stream.WaitForCount(seq + 1));  // one at a time: none is superseded
  }
  for (const v1::PoseOut& r : stream.replies()) {
    EXPECT_EQ(r.status().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
    EXPECT_THAT(r.status().message(), HasSubstr("palm"));
  }
  // "The first calibration.frames lifted frames" (docs/service.md): none yet.
  v1::SessionInfo info;
  ASSERT_TRUE(GetSession(stub(), open, &info).ok());
  EXPECT_EQ(info.frames_failed(), 10u);
  EXPECT_EQ(info.calibration_state(), v1::CALIBRATION_STATE_CALIBRATING);
  EXPECT_FLOAT_EQ(info.calibration_progress(), 0.0f);
  v1::FrameIn good = in.frames[1];
  good.set_seq(10);
  ASSERT_TRUE(stream.Write(good));
  ASSERT_TRUE(stream.WaitForCount(11));
  EXPECT_EQ(stream.replies().back().status().code(), 0);
  ASSERT_TRUE(GetSession(stub(), open, &info).ok());
  EXPECT_GT(info.calibration_progress(), 0.0f);
}

grpc::Status TryOpen(v1::HandLift::Stub* stub, const v1::OpenSessionRequest& req) {
  grpc::ClientContext ctx;
  ctx.set_deadline(DeadlineIn(absl::Seconds(10)));
  v1::OpenSessionResponse resp;
  return stub->OpenSession(&ctx, req, &resp);
}

TEST_F(ServiceTest, BadSessionRequestsNameTheField) {
  Start();
  SynthInput in = MakeSynthInput(61, 1);
  const v1::OpenSessionRequest good = OpenRequest(in);
  struct Case {
    std::function<void(v1::OpenSessionRequest*)> mutate;
    std::string field;
  };
  std::vector<Case> cases = {
      {[](v1::OpenSessionRequest* r) { r->clear_camera(); }, "camera: required"},
      {[](v1::OpenSessionRequest* r) { r->mutable_camera()->set_fx(0); }, "camera.fx"},
      {[](v1::OpenSessionRequest* r) { r->mutable_camera()->set_fy(-3); }, "camera.fy"},
      {[](v1::OpenSessionRequest* r) { r->mutable_camera()->set_cx(NAN); }, "camera.cx"},
      {[](v1::OpenSessionRequest* r) { r->set_handedness(v1::HANDEDNESS_UNSPECIFIED); },
       "handedness"},
      {[](v1::OpenSessionRequest* r) { r->set_layout(static_cast<v1::KeypointLayout>(7)); },
       "layout"},
      {[](v1::OpenSessionRequest* r) { r->set_user_id("bob smith"); }, "user_id"},
      {[](v1::OpenSessionRequest* r) { r->set_user_id(std::string(200, 'a')); }, "user_id"},
      {[](v1::OpenSessionRequest* r) { r->mutable_calibration()->set_known_kappa_index_m(86); },
       "calibration.known_kappa_index_m"},
      {[](v1::OpenSessionRequest* r) {
         r->mutable_calibration()->set_known_kappa_index_m(0.0001);  // would scale bones < 1 mm
       },
       "calibration.known_kappa_index_m"},
      {[](v1::OpenSessionRequest* r) {
         // Valid, but scaled to kappa_I = 0.02 m its thumb bone is 0.47 mm.
         ProfileToProto(HandProfile::DefaultAdult(), r->mutable_profile());
         r->mutable_profile()->set_bone_length_m(1, 0.002);
         r->mutable_calibration()->set_mode(v1::CALIBRATION_MODE_FORCE);
         r->mutable_calibration()->set_known_kappa_index_m(0.02);
       },
       "calibration.known_kappa_index_m: 0.02 m scales the start profile"},
      {[](v1::OpenSessionRequest* r) { r->mutable_calibration()->set_duration_s(-1); },
       "calibration.duration_s"},
      {[](v1::OpenSessionRequest* r) {
         r->mutable_calibration()->set_mode(static_cast<v1::CalibrationMode>(9));
       },
       "calibration.mode"},
      {[](v1::OpenSessionRequest* r) {
         ProfileToProto(HandProfile::DefaultAdult(), r->mutable_profile());
         r->mutable_profile()->mutable_bone_length_m()->RemoveLast();
       },
       "profile.bone_length_m"},
      {[](v1::OpenSessionRequest* r) {
         ProfileToProto(HandProfile::DefaultAdult(), r->mutable_profile());
         r->mutable_profile()->set_kappa_index_m(-0.08);
       },
       "profile"},
      {[](v1::OpenSessionRequest* r) {
         ProfileToProto(HandProfile::DefaultAdult(Handedness::kLeft), r->mutable_profile());
       },
       "profile.handedness"},
  };
  for (const Case& c : cases) {
    v1::OpenSessionRequest req = good;
    c.mutate(&req);
    grpc::Status s = TryOpen(stub(), req);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT)
        << c.field << ": " << s.error_message();
    EXPECT_THAT(s.error_message(), HasSubstr(c.field));
  }
  // None of them left a session behind; the good request still works.
  EXPECT_EQ(ts_->server->registry().size(), 0);
  EXPECT_TRUE(TryOpen(stub(), good).ok());
}

TEST_F(ServiceTest, OversizedMessageIsRefusedAndTheSessionSurvives) {
  ServerOptions options = TestOptions();
  options.max_message_bytes = 4096;
  Start(options);
  SynthInput in = MakeSynthInput(71, 3);
  v1::OpenSessionResponse open = MustOpen(stub(), OpenRequest(in));
  {
    StreamClient stream(stub(), open.session_id(), open.resume_token());
    ASSERT_TRUE(stream.Write(in.frames[0]));
    ASSERT_TRUE(stream.WaitForCount(1));
    v1::FrameIn huge = in.frames[1];
    while (huge.ByteSizeLong() <= 4096) {
      *huge.add_keypoints() = in.frames[1].keypoints(0);
    }
    stream.Write(huge);
    grpc::Status s = stream.Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  }
  // Unary calls are limited the same way.
  {
    v1::LiftRequest big;
    *big.mutable_camera() = in.camera;
    big.set_handedness(v1::HANDEDNESS_RIGHT);
    for (int i = 0; i < 20; ++i) *big.add_frames() = in.frames[0];
    grpc::ClientContext ctx;
    v1::LiftResponse resp;
    EXPECT_EQ(stub()->Lift(&ctx, big, &resp).error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  }
  ASSERT_TRUE(WaitForSession(stub(), open, [](const v1::SessionInfo& i) {
    return i.state() == v1::SESSION_STATE_DETACHED;
  }));
  StreamClient resumed(stub(), open.session_id(), open.resume_token());
  ASSERT_TRUE(resumed.Write(in.frames[2]));
  ASSERT_TRUE(resumed.WaitForCount(1));
  EXPECT_EQ(resumed.replies()[0].status().code(), 0);
  EXPECT_EQ(resumed.replies()[0].seq(), 2u);
}

TEST_F(ServiceTest, MaxSessionsAndIdleExpiry) {
  ServerOptions options = TestOptions();
  options.max_sessions = 2;
  options.idle_timeout = absl::Milliseconds(300);
  Start(options);
  SynthInput in = MakeSynthInput(81, 1);
  v1::OpenSessionResponse a = MustOpen(stub(), OpenRequest(in));
  v1::OpenSessionResponse b = MustOpen(stub(), OpenRequest(in));
  grpc::Status s = TryOpen(stub(), OpenRequest(in));
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_THAT(s.error_message(), HasSubstr("max-sessions"));
  // Idle sessions expire and free their slots.
  absl::SleepFor(absl::Milliseconds(700));  // > timeout + one reaper period
  v1::SessionInfo info;
  EXPECT_EQ(GetSession(stub(), a, &info).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(GetSession(stub(), b, &info).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_TRUE(TryOpen(stub(), OpenRequest(in)).ok());
}

TEST_F(ServiceTest, BatchLiftAndProfileRpcs) {
  Start();
  SynthInput in = MakeSynthInput(91, 12);
  // Profile CRUD.
  {
    grpc::ClientContext ctx;
    v1::GetProfileRequest req;
    req.set_user_id("carol");
    v1::GetProfileResponse resp;
    EXPECT_EQ(stub()->GetProfile(&ctx, req, &resp).error_code(), grpc::StatusCode::NOT_FOUND);
  }
  {
    grpc::ClientContext ctx;
    v1::PutProfileRequest req;
    req.set_user_id("carol");
    ProfileToProto(in.sequence.profile, req.mutable_profile());
    req.mutable_profile()->clear_rest_direction_rad();
    v1::PutProfileResponse resp;
    grpc::Status s = stub()->PutProfile(&ctx, req, &resp);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), HasSubstr("profile.rest_direction_rad"));
  }
  {
    grpc::ClientContext ctx;
    v1::PutProfileRequest req;
    req.set_user_id("carol");
    ProfileToProto(in.sequence.profile, req.mutable_profile());
    v1::PutProfileResponse resp;
    ASSERT_TRUE(stub()->PutProfile(&ctx, req, &resp).ok());
  }
  // Batch lift with the stored profile: exact 2D lifts close to the truth;
  // a broken frame gets its own status.
  v1::LiftRequest lift;
  *lift.mutable_camera() = in.camera;
  lift.set_handedness(HandednessToProto(in.sequence.profile.handedness));
  lift.set_user_id("carol");
  lift.set_sequence(true);
  for (const v1::FrameIn& f : in.frames) *lift.add_frames() = f;
  lift.mutable_frames(5)->mutable_keypoints(0)->set_u_px(NAN);
  {
    grpc::ClientContext ctx;
    v1::LiftResponse resp;
    ASSERT_TRUE(stub()->Lift(&ctx, lift, &resp).ok());
    ASSERT_EQ(resp.poses_size(), lift.frames_size());
    for (int i = 0; i < resp.poses_size(); ++i) {
      const v1::PoseOut& p = resp.poses(i);
      EXPECT_EQ(p.seq(), static_cast<uint64_t>(i));
      EXPECT_EQ(p.profile_source(), v1::PROFILE_SOURCE_STORED);
      if (i == 5) {
        EXPECT_EQ(p.status().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
        EXPECT_THAT(p.status().message(), HasSubstr("keypoints[0].u_px"));
        continue;
      }
      ASSERT_EQ(p.status().code(), 0) << p.status().message();
      EXPECT_LT(JointError(p.pose(), in.sequence.joints[i]), 0.005) << "frame " << i;
    }
  }
  {
    grpc::ClientContext ctx;
    v1::DeleteProfileRequest req;
    req.set_user_id("carol");
    v1::DeleteProfileResponse resp;
    ASSERT_TRUE(stub()->DeleteProfile(&ctx, req, &resp).ok());
    EXPECT_TRUE(resp.existed());
  }
  {
    grpc::ClientContext ctx;
    v1::LiftResponse resp;
    grpc::Status s = stub()->Lift(&ctx, lift, &resp);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  }
  {
    grpc::ClientContext ctx;
    v1::DeleteProfileRequest req;
    req.set_user_id("carol");
    v1::DeleteProfileResponse resp;
    ASSERT_TRUE(stub()->DeleteProfile(&ctx, req, &resp).ok());
    EXPECT_FALSE(resp.existed());
  }
}

grpc::Status PutProfile(v1::HandLift::Stub* stub, const std::string& user,
                        const v1::Profile& profile) {
  grpc::ClientContext ctx;
  ctx.set_deadline(DeadlineIn(absl::Seconds(10)));
  v1::PutProfileRequest req;
  req.set_user_id(user);
  *req.mutable_profile() = profile;
  v1::PutProfileResponse resp;
  return stub->PutProfile(&ctx, req, &resp);
}

grpc::Status GetProfile(v1::HandLift::Stub* stub, const std::string& user,
                        v1::GetProfileResponse* resp) {
  grpc::ClientContext ctx;
  ctx.set_deadline(DeadlineIn(absl::Seconds(10)));
  v1::GetProfileRequest req;
  req.set_user_id(user);
  return stub->GetProfile(&ctx, req, resp);
}

grpc::Status DeleteProfile(v1::HandLift::Stub* stub, const std::string& user,
                           v1::DeleteProfileResponse* resp) {
  grpc::ClientContext ctx;
  ctx.set_deadline(DeadlineIn(absl::Seconds(10)));
  v1::DeleteProfileRequest req;
  req.set_user_id(user);
  return stub->DeleteProfile(&ctx, req, resp);
}

// Profiles the lifter could not use (a bone ratio the tables quantise to 0,
// a finger length that overflows) and profiles in millimetres are refused
// by name, so that a stored profile never locks its user out.
TEST_F(ServiceTest, PutProfileRefusesProfilesTheLifterCannotUseNamingTheField) {
  Start();
  v1::Profile good;
  ProfileToProto(HandProfile::DefaultAdult(), &good);
  struct Case {
    std::function<void(v1::Profile*)> mutate;
    std::string expect;
  };
  const std::vector<Case> cases = {
      {[](v1::Profile* p) { p->set_bone_length_m(1, 1e-8); },
       "profile.bone_length_m[1] (thumb bone 1): must be at least 0.001 m"},
      {[](v1::Profile* p) {
         for (int i = 0; i < p->bone_length_m_size(); ++i) {
           if (p->bone_length_m(i) != 0) p->set_bone_length_m(i, 1e308);
         }
       },
       "profile.bone_length_m[0] (thumb bone 0): must be at most 0.5 m"},
      {[](v1::Profile* p) {
         p->set_kappa_index_m(1000 * p->kappa_index_m());  // millimetres
       },
       "profile.kappa_index_m: must be at most 0.5 m, got 86 (millimetres?"},
  };
  for (const Case& c : cases) {
    v1::Profile p = good;
    c.mutate(&p);
    grpc::Status s = PutProfile(stub(), "ivan", p);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << c.expect;
    EXPECT_THAT(s.error_message(), HasSubstr(c.expect));
  }
  v1::GetProfileResponse stored;
  EXPECT_EQ(GetProfile(stub(), "ivan", &stored).error_code(), grpc::StatusCode::NOT_FOUND);
  // What PutProfile accepts, a session can open with.
  ASSERT_TRUE(PutProfile(stub(), "ivan", good).ok());
  SynthInput in = MakeSynthInput(93, 1);
  v1::OpenSessionResponse open = MustOpen(stub(), OpenRequest(in, "ivan"));
  EXPECT_EQ(open.profile_source(), v1::PROFILE_SOURCE_STORED);
}

// A stored profile the server cannot use (stored before the plausibility
// bounds, or by another writer of the store) is treated like a failing
// store: the session opens with the default profile and calibrates, and the
// calibrated profile replaces the unusable one. Batch lifts, which name the
// user's profile explicitly, fail with DATA_LOSS naming the user and field.
TEST_F(ServiceTest, AStoredProfileTheServerCannotUseDoesNotBlockOpenSession) {
  ProfileStore* const store = StartWithMemoryStore(TestOptions());
  ASSERT_NE(ts_, nullptr);
  HandProfile speck = HandProfile::DefaultAdult();
  speck.bone_length[kThumb][1] = 1e-8;  // its finger table cannot be built
  HandProfile overflow = HandProfile::DefaultAdult();
  for (auto& f : overflow.bone_length) {
    for (double& b : f) b = b != 0 ? 1e308 : 0;
  }
  HandProfile millimetres = HandProfile::DefaultAdult();
  millimetres.kappa_thumb *= 1000;
  millimetres.kappa_index *= 1000;
  millimetres.kappa_little *= 1000;
  millimetres.thumb_cmc *= 1000;
  millimetres.middle_mcp_offset *= 1000;
  millimetres.ring_mcp_offset *= 1000;
  for (auto& f : millimetres.bone_length) {
    for (double& b : f) b *= 1000;
  }
  SynthInput in = MakeSynthInput(95, 3);
  const std::pair<const char*, HandProfile> users[] = {
      {"judy", speck}, {"karl", overflow}, {"lena", millimetres}};
  for (const auto& [user, bad] : users) {
    SCOPED_TRACE(user);
    ASSERT_TRUE(store->Put(user, bad).ok());
    for (v1::CalibrationMode mode : {v1::CALIBRATION_MODE_OFF, v1::CALIBRATION_MODE_AUTO}) {
      v1::OpenSessionRequest req = OpenRequest(in, user, mode, /*calibration_frames=*/1000);
      grpc::ClientContext ctx;
      ctx.set_deadline(DeadlineIn(absl::Seconds(10)));
      v1::OpenSessionResponse open;
      grpc::Status s = stub()->OpenSession(&ctx, req, &open);
      ASSERT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
      EXPECT_EQ(open.profile_source(), v1::PROFILE_SOURCE_DEFAULT);
      EXPECT_EQ(open.calibration_state(), mode == v1::CALIBRATION_MODE_AUTO
                                              ? v1::CALIBRATION_STATE_CALIBRATING
                                              : v1::CALIBRATION_STATE_TRACKING);
      StreamClient stream(stub(), open.session_id(), open.resume_token());
      ASSERT_TRUE(StreamPaced(stream, in.frames, in.frames.size()));
      const v1::PoseOut last = stream.replies().back();
      EXPECT_EQ(last.status().code(), 0) << last.status().message();
      ASSERT_EQ(last.pose().joints_size(), kNumJoints);
      // Lifted with the default hand, in metres: the wrist where the hand is.
      EXPECT_LT(last.pose().wrist().z(), 2.0);
      stream.WritesDone();
      EXPECT_TRUE(stream.Finish().ok());
    }
    v1::LiftRequest lift;
    *lift.mutable_camera() = in.camera;
    lift.set_handedness(v1::HANDEDNESS_RIGHT);
    lift.set_user_id(user);
    *lift.add_frames() = in.frames[0];
    grpc::ClientContext ctx;
    v1::LiftResponse resp;
    grpc::Status s = stub()->Lift(&ctx, lift, &resp);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::DATA_LOSS) << s.error_message();
    EXPECT_THAT(s.error_message(), HasSubstr(absl::StrCat("user '", user, "'")));
    EXPECT_THAT(s.error_message(), HasSubstr("profile."));
  }
}

TEST_F(ServiceTest, GracefulShutdownAnswersInFlightFrames) {
  ServerOptions options = TestOptions();
  options.test_lift_delay = absl::Milliseconds(300);
  Start(options);
  EXPECT_EQ(HealthStatus(ts_->channel, ""), kHealthServing);
  EXPECT_EQ(HealthStatus(ts_->channel, "handlift.v1.HandLift"), kHealthServing);
  SynthInput in = MakeSynthInput(101, 2);
  v1::OpenSessionResponse open = MustOpen(stub(), OpenRequest(in));
  StreamClient stream(stub(), open.session_id(), open.resume_token());
  ASSERT_TRUE(stream.Write(in.frames[0]));  // in flight (300 ms)
  ASSERT_TRUE(stream.Write(in.frames[1]));  // waiting in the slot
  absl::SleepFor(absl::Milliseconds(50));
  std::thread shutdown([&] { ts_->server->Shutdown(absl::Seconds(5)); });
  absl::SleepFor(absl::Milliseconds(100));
  // Draining: health says NOT_SERVING while the frames are still answered.
  EXPECT_EQ(HealthStatus(ts_->channel, ""), kHealthNotServing);
  grpc::Status s = stream.Finish();
  shutdown.join();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
  std::vector<v1::PoseOut> replies = stream.replies();
  ASSERT_EQ(replies.size(), 2u);
  EXPECT_EQ(replies[0].seq(), 0u);
  EXPECT_EQ(replies[0].status().code(), 0);
  EXPECT_EQ(replies[1].seq(), 1u);
  EXPECT_EQ(replies[1].status().code(), 0);
}

TEST_F(ServiceTest, MetricsHealthAndEcho) {
  ServerOptions options = TestOptions();
  options.metrics_listen = "127.0.0.1:0";
  options.echo = true;
  Start(options);
  ASSERT_GT(ts_->server->metrics_port(), 0);
  SynthInput in = MakeSynthInput(111, 5);
  v1::OpenSessionResponse open =
      MustOpen(stub(), OpenRequest(in, "dave", v1::CALIBRATION_MODE_AUTO));
  EXPECT_EQ(open.calibration_state(), v1::CALIBRATION_STATE_TRACKING);  // echo never calibrates
  StreamClient stream(stub(), open.session_id(), open.resume_token());
  for (int i = 0; i < 5; ++i) ASSERT_TRUE(stream.Write(in.frames[i]));
  ASSERT_TRUE(stream.WaitForCount(5));
  for (const v1::PoseOut& r : stream.replies()) {
    EXPECT_EQ(r.status().code(), 0);
    EXPECT_EQ(r.pose().joints_size(), kNumJoints);
    EXPECT_EQ(r.lift_time_us(), 0u);
  }
  const std::string metrics = HttpGet(ts_->server->metrics_port(), "/metrics");
  EXPECT_THAT(metrics, HasSubstr("handlift_frames_received_total 5"));
  EXPECT_THAT(metrics, HasSubstr("handlift_frames_lifted_total 5"));
  EXPECT_THAT(metrics, HasSubstr("handlift_sessions_active 1"));
  EXPECT_THAT(metrics, HasSubstr("handlift_lift_seconds_bucket"));
  EXPECT_THAT(metrics, HasSubstr("handlift_streams_active 1"));
  EXPECT_THAT(metrics, HasSubstr("handlift_calibration_promotions_total 0"));
}

}  // namespace
}  // namespace handlift::server::testing

namespace handlift::server::testing {
namespace {

TEST_F(ServiceTest, AnOpenSessionThatADrainOvertakesIsRefusedNotLeftOpen) {
  ServerOptions options = TestOptions();
  options.test_open_delay = absl::Milliseconds(1500);  // past the drain check, tables "building"
  Start(options);
  SynthInput in = MakeSynthInput(122, 1);
  grpc::Status opened;
  v1::OpenSessionResponse resp;
  std::thread open([&] {
    grpc::ClientContext ctx;
    opened = stub()->OpenSession(&ctx, OpenRequest(in), &resp);
  });
  absl::SleepFor(absl::Milliseconds(500));
  ts_->server->Shutdown(absl::Seconds(5));  // waits for the OpenSession in flight
  open.join();
  // It used to be OK: a session inserted after the drain had closed them all.
  EXPECT_EQ(opened.error_code(), grpc::StatusCode::UNAVAILABLE) << opened.error_message();
  // Refused by the check after the insert, not by the one on entry (which
  // a slow start of the open would have hit instead).
  EXPECT_THAT(opened.error_message(), HasSubstr("while this session was being opened"));
  EXPECT_TRUE(resp.session_id().empty());
}

TEST_F(ServiceTest, ShutdownDoesNotWaitForIdleClients) {
  Start();
  SynthInput in = MakeSynthInput(121, 2);
  v1::OpenSessionResponse open = MustOpen(stub(), OpenRequest(in));
  {
    StreamClient stream(stub(), open.session_id(), open.resume_token());
    ASSERT_TRUE(stream.Write(in.frames[0]));
    ASSERT_TRUE(stream.WaitForCount(1));
    stream.WritesDone();
    ASSERT_TRUE(stream.Finish().ok());
  }
  // A connected, idle channel and a detached session: nothing to wait for.
  const absl::Time t0 = absl::Now();
  ts_->server->Shutdown(absl::Seconds(5));
  EXPECT_LT(absl::Now() - t0, absl::Seconds(1));
}

}  // namespace
}  // namespace handlift::server::testing

namespace handlift::server::testing {
namespace {

// Many sessions at once, each stream flooding, cancelled, half-closed or
// taken over at random, with malformed frames mixed in and calibrations
// collecting: every session's books must balance (each frame received is
// lifted, failed or dropped), and the drain must still be quick. (The
// calibration windows are too long to close here, so the drain abandons
// them; a drain that finishes a solve is DrainFinishesACalibrationWhose-
// WindowClosed's, and a solve takes seconds under ASan.)
TEST_P(LiftModeTest, ChaosManySessionsKeepTheirBooks) {
  ServerOptions options = TestOptions();
  options.lift_inline = GetParam();
  options.test_lift_delay = absl::Microseconds(300);
  options.max_write_queue = 100000;  // no reply discards: exact books
  Start(options);
  SynthInput in = MakeSynthInput(131, 60);
  constexpr int kSessions = 8;
  std::vector<v1::OpenSessionResponse> sessions;
  for (int k = 0; k < kSessions; ++k) {
    sessions.push_back(MustOpen(stub(), OpenRequest(in, "", v1::CALIBRATION_MODE_AUTO, 10000)));
  }
  std::atomic<int> bad_status{0};
  std::vector<std::thread> threads;
  for (int k = 0; k < kSessions; ++k) {
    threads.emplace_back([&, k] {
      std::mt19937 rng(static_cast<unsigned>(k));
      const v1::OpenSessionResponse& s = sessions[static_cast<size_t>(k)];
      uint64_t seq = 0;
      auto stream = std::make_unique<StreamClient>(stub(), s.session_id(), s.resume_token());
      for (int round = 0; round < 6; ++round) {
        const int n = 10 + static_cast<int>(rng() % 40);
        for (int i = 0; i < n; ++i) {
          v1::FrameIn f = in.frames[seq % in.frames.size()];
          f.set_seq(seq++);
          if (rng() % 8 == 0) f.mutable_keypoints(0)->set_joint(99);
          if (!stream->Write(f)) break;
        }
        std::unique_ptr<StreamClient> next;
        const unsigned action = rng() % 3;
        if (action == 0) {
          // Cancelled once attached: a cancelled stream the server had not
          // yet attached would attach after its successor and supersede it
          // (the same client-side race as the take-over below).
          stream->WaitForCount(1, absl::Seconds(5));
          stream->Cancel();
        } else if (action == 1) {
          stream->WritesDone();
        } else {
          // Take over only once the old stream is surely attached (a reply
          // came back): two live streams of one session racing to attach is
          // a client bug, and which one wins is then up to gRPC's dispatch.
          stream->WaitForCount(1, absl::Seconds(5));
          next = std::make_unique<StreamClient>(stub(), s.session_id(), s.resume_token());
        }
        const grpc::StatusCode code = stream->Finish().error_code();
        const grpc::StatusCode want = action == 0   ? grpc::StatusCode::CANCELLED
                                      : action == 1 ? grpc::StatusCode::OK
                                                    : grpc::StatusCode::ABORTED;
        if (code != want) {
          ++bad_status;
          ADD_FAILURE() << "action " << action << ": got " << code << " "
                        << stream->Finish().error_message();
        }
        stream = next ? std::move(next)
                      : std::make_unique<StreamClient>(stub(), s.session_id(), s.resume_token());
      }
      stream->WritesDone();
      if (!stream->Finish().ok()) {
        ++bad_status;
        ADD_FAILURE() << "last stream: " << stream->Finish().error_message();
      }
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(bad_status.load(), 0);
  // (Frames in flight when a stream is cancelled or superseded may never be
  // read, or are refused to the old stream: they are not the session's.)
  uint64_t lifted = 0, failed = 0;
  for (const v1::OpenSessionResponse& s : sessions) {
    v1::SessionInfo info;
    const bool balanced = WaitForSession(stub(), s, [&info](const v1::SessionInfo& i) {
      info = i;
      return i.frames_received() == i.frames_lifted() + i.frames_failed() + i.frames_dropped();
    });
    EXPECT_TRUE(balanced) << info.ShortDebugString();
    EXPECT_GT(info.frames_received(), 0u);
    EXPECT_EQ(info.streams_attached(), 7u);
    lifted += info.frames_lifted();
    failed += info.frames_failed();
  }
  EXPECT_GT(lifted, 0u);
  EXPECT_GT(failed, 0u);
  const absl::Time t0 = absl::Now();
  ts_->server->Shutdown(absl::Seconds(5));
  EXPECT_LT(absl::Now() - t0, absl::Seconds(2));
}

// A calibration still collecting frames when the server drains (or its
// session is closed) can never reach its Solve(): the drain must not wait
// for its backlog to be fed to the calibrator (the calibration pool runs at
// a low priority, so on a busy machine that took seconds), and nothing
// partial may be stored.
TEST_F(ServiceTest, DrainAndCloseAbandonACalibrationStillCollecting) {
  ServerOptions options = TestOptions();
  // Each collected frame takes 200 ms to feed: 40 frames are an 8 s backlog.
  options.test_calibration_frame_delay = absl::Milliseconds(200);
  ProfileStore* const store_view = StartWithMemoryStore(options);
  ASSERT_NE(ts_, nullptr);
  SynthInput in = MakeSynthInput(141, 40);
  std::vector<v1::OpenSessionResponse> sessions;
  for (const char* user : {"erin", "frank"}) {
    v1::OpenSessionResponse s =
        MustOpen(stub(), OpenRequest(in, user, v1::CALIBRATION_MODE_AUTO, /*frames=*/1000));
    StreamClient stream(stub(), s.session_id(), s.resume_token());
    ASSERT_TRUE(StreamPaced(stream, in.frames, in.frames.size()));
    stream.WritesDone();
    ASSERT_TRUE(stream.Finish().ok());
    v1::SessionInfo info;
    ASSERT_TRUE(GetSession(stub(), s, &info).ok());
    EXPECT_EQ(info.calibration_state(), v1::CALIBRATION_STATE_CALIBRATING);
    sessions.push_back(s);
  }
  // frank's session is closed by its client, erin's is drained.
  grpc::ClientContext ctx;
  v1::CloseSessionRequest close;
  close.set_session_id(sessions[1].session_id());
  close.set_resume_token(sessions[1].resume_token());
  v1::CloseSessionResponse closed;
  ASSERT_TRUE(stub()->CloseSession(&ctx, close, &closed).ok());

  const absl::Time t0 = absl::Now();
  ts_->server->Shutdown(absl::Seconds(30));
  // Feeding the backlogs would take 10-16 s; abandoning them, one frame's
  // feed (200 ms) plus the drain's own ~0.2 s.
  EXPECT_LT(absl::Now() - t0, absl::Seconds(3));
  for (const char* user : {"erin", "frank"}) {
    EXPECT_EQ(store_view->Get(user).status().code(), absl::StatusCode::kNotFound) << user;
  }
}

// ...but a calibration whose window had closed finishes during the drain
// and stores its profile.
TEST_F(ServiceTest, DrainFinishesACalibrationWhoseWindowClosed) {
  ServerOptions options = TestOptions();
  options.test_calibration_frame_delay = absl::Milliseconds(20);  // 60 frames: 1.2 s
  ProfileStore* const store_view = StartWithMemoryStore(options);
  ASSERT_NE(ts_, nullptr);
  SynthInput in = MakeSynthInput(21, 60);
  v1::OpenSessionResponse s =
      MustOpen(stub(), OpenRequest(in, "gina", v1::CALIBRATION_MODE_AUTO, /*frames=*/60));
  StreamClient stream(stub(), s.session_id(), s.resume_token());
  ASSERT_TRUE(StreamPaced(stream, in.frames, in.frames.size()));
  stream.WritesDone();
  ASSERT_TRUE(stream.Finish().ok());
  v1::SessionInfo info;
  ASSERT_TRUE(GetSession(stub(), s, &info).ok());
  ASSERT_EQ(info.calibration_state(), v1::CALIBRATION_STATE_CALIBRATING)
      << "calibrated before the drain; the test needs a longer feed";
  ts_->server->Shutdown(absl::Seconds(60 * HANDLIFT_TEST_TIME_SCALE));
  absl::StatusOr<StoredProfile> stored = store_view->Get("gina");
  EXPECT_TRUE(stored.ok()) << stored.status();
}

}  // namespace
}  // namespace handlift::server::testing

namespace handlift::server::testing {
namespace {

grpc::Status Close(v1::HandLift::Stub* stub, const v1::OpenSessionResponse& session,
                   v1::CloseSessionResponse* resp, absl::Duration deadline = absl::Seconds(30)) {
  grpc::ClientContext ctx;
  ctx.set_deadline(DeadlineIn(deadline));
  v1::CloseSessionRequest req;
  req.set_session_id(session.session_id());
  req.set_resume_token(session.resume_token());
  return stub->CloseSession(&ctx, req, resp);
}

// Streams the `frames` calibration window of a user's session in lock step,
// so that it closes, and returns the session, still solving: each collected
// frame takes the calibration task the server's test_calibration_frame_delay to feed.
v1::OpenSessionResponse CloseACalibrationWindow(v1::HandLift::Stub* stub, const SynthInput& in,
                                                const std::string& user) {
  v1::OpenSessionResponse s = MustOpen(stub, OpenRequest(in, user, v1::CALIBRATION_MODE_AUTO,
                                                         static_cast<uint32_t>(in.frames.size())));
  StreamClient stream(stub, s.session_id(), s.resume_token());
  EXPECT_TRUE(StreamPaced(stream, in.frames, in.frames.size()));
  stream.WritesDone();
  EXPECT_TRUE(stream.Finish().ok());
  v1::SessionInfo info;
  EXPECT_TRUE(GetSession(stub, s, &info).ok());
  EXPECT_EQ(info.calibration_state(), v1::CALIBRATION_STATE_CALIBRATING)
      << "calibrated before the close; the test needs a longer feed";
  return s;
}

v1::OpenSessionResponse ServiceTest::StartAndCloseAWindow(absl::Duration frame_delay,
                                                          absl::Duration close_wait,
                                                          const std::string& user,
                                                          int control_workers) {
  ServerOptions options = TestOptions();
  options.control_workers = control_workers;
  options.test_calibration_frame_delay = frame_delay;
  options.close_calibration_wait = close_wait;
  ts_ = StartTestServer(options);
  EXPECT_NE(ts_, nullptr);
  if (ts_ == nullptr) return {};
  return CloseACalibrationWindow(stub(), MakeSynthInput(21, 60), user);
}

// The proto's promise: when CloseSession returns, the calibrated profile of a
// window that had closed has been stored, and final_info shows the result.
TEST_F(ServiceTest, CloseSessionStoresTheCalibratedProfileOfAClosedWindowFirst) {
  // 60 frames at 20 ms: 1.2 s of feed.
  v1::OpenSessionResponse s = StartAndCloseAWindow(
      absl::Milliseconds(20), absl::Seconds(60 * HANDLIFT_TEST_TIME_SCALE), "nina");
  ASSERT_NE(ts_, nullptr);
  v1::CloseSessionResponse closed;
  grpc::Status status = Close(stub(), s, &closed, absl::Seconds(120 * HANDLIFT_TEST_TIME_SCALE));
  ASSERT_TRUE(status.ok()) << status.error_message();
  const v1::SessionInfo& info = closed.final_info();
  EXPECT_EQ(info.state(), v1::SESSION_STATE_CLOSED);
  EXPECT_EQ(info.calibration_state(), v1::CALIBRATION_STATE_TRACKING) << info.calibration_message();
  EXPECT_EQ(info.profile_source(), v1::PROFILE_SOURCE_CALIBRATED) << info.calibration_message();
  EXPECT_EQ(info.profile_generation(), 1u);
  EXPECT_FLOAT_EQ(info.calibration_progress(), 1.0f);
  // Immediately readable, and the profile the session ended with.
  v1::GetProfileResponse stored;
  status = GetProfile(stub(), "nina", &stored);
  ASSERT_TRUE(status.ok()) << status.error_code() << " " << status.error_message();
  auto stored_profile = ProfileFromProto(stored.profile(), Handedness::kRight, "profile");
  auto final_profile = ProfileFromProto(info.profile(), Handedness::kRight, "profile");
  ASSERT_TRUE(stored_profile.ok() && final_profile.ok());
  EXPECT_EQ(*stored_profile, *final_profile);
}

// The wait is bounded: past it, CloseSession returns and says the
// calibration is still solving; it then finishes and stores in the
// background (nothing is lost).
TEST_F(ServiceTest, CloseSessionPastItsWaitLeavesTheSolveToFinishAndStore) {
  v1::OpenSessionResponse s =
      StartAndCloseAWindow(absl::Milliseconds(20), absl::Milliseconds(50), "omar");
  ASSERT_NE(ts_, nullptr);
  v1::CloseSessionResponse closed;
  const absl::Time t0 = absl::Now();
  ASSERT_TRUE(Close(stub(), s, &closed).ok());
  EXPECT_LT(absl::Now() - t0, absl::Seconds(1));
  EXPECT_EQ(closed.final_info().state(), v1::SESSION_STATE_CLOSED);
  EXPECT_EQ(closed.final_info().calibration_state(), v1::CALIBRATION_STATE_CALIBRATING);
  EXPECT_THAT(closed.final_info().calibration_message(), HasSubstr("still solving"));
  EXPECT_THAT(closed.final_info().calibration_message(),
              HasSubstr("stores its profile for user 'omar'"));
  const absl::Time give_up = absl::Now() + absl::Seconds(30 * HANDLIFT_TEST_TIME_SCALE);
  v1::GetProfileResponse stored;
  while (!GetProfile(stub(), "omar", &stored).ok() && absl::Now() < give_up) {
    absl::SleepFor(absl::Milliseconds(20));
  }
  EXPECT_TRUE(GetProfile(stub(), "omar", &stored).ok());
}

// Starts CloseSession on `s` in a thread of its own and returns once the
// server has removed the session (GetSession says NOT_FOUND): the close is
// then waiting for the solve.
std::thread CloseInTheBackground(v1::HandLift::Stub* stub, const v1::OpenSessionResponse& s,
                                 grpc::Status* status, v1::CloseSessionResponse* closed,
                                 std::atomic<bool>* done) {
  std::thread closer([=] {
    *status = Close(stub, s, closed, absl::Seconds(120 * HANDLIFT_TEST_TIME_SCALE));
    *done = true;
  });
  const absl::Time give_up = absl::Now() + absl::Seconds(30 * HANDLIFT_TEST_TIME_SCALE);
  v1::SessionInfo info;
  while (GetSession(stub, s, &info).error_code() != grpc::StatusCode::NOT_FOUND &&
         absl::Now() < give_up) {
    absl::SleepFor(absl::Milliseconds(5));
  }
  return closer;
}

// The wait holds no thread: with a single control thread, a unary RPC sent
// while a CloseSession waits for its solve is answered first, and the close
// still reports the calibrated profile.
TEST_F(ServiceTest, CloseSessionWaitingForASolveDoesNotHoldUpOtherRpcs) {
  // 60 frames at 30 ms: 1.8 s of feed. One control thread.
  v1::OpenSessionResponse s = StartAndCloseAWindow(
      absl::Milliseconds(30), absl::Seconds(60 * HANDLIFT_TEST_TIME_SCALE), "olga", 1);
  ASSERT_NE(ts_, nullptr);
  grpc::Status close_status;
  v1::CloseSessionResponse closed;
  std::atomic<bool> close_done{false};
  std::thread closer = CloseInTheBackground(stub(), s, &close_status, &closed, &close_done);
  v1::GetProfileResponse got;
  const grpc::Status other = GetProfile(stub(), "olga", &got);
  const bool close_was_done = close_done;
  closer.join();
  EXPECT_FALSE(close_was_done) << "GetProfile was answered only after the close's solve";
  EXPECT_EQ(other.error_code(), grpc::StatusCode::NOT_FOUND) << "stored before the close returned";
  ASSERT_TRUE(close_status.ok()) << close_status.error_message();
  EXPECT_EQ(closed.final_info().state(), v1::SESSION_STATE_CLOSED);
  EXPECT_EQ(closed.final_info().profile_source(), v1::PROFILE_SOURCE_CALIBRATED)
      << closed.final_info().calibration_message();
  EXPECT_TRUE(GetProfile(stub(), "olga", &got).ok());
}

// A close still waiting when the server drains is answered by the drain (as
// at its deadline), rather than holding gRPC's shutdown for its full wait.
TEST_F(ServiceTest, ADrainAnswersACloseSessionStillWaitingForASolve) {
  v1::OpenSessionResponse s =
      StartAndCloseAWindow(absl::Milliseconds(30), absl::Seconds(600), "pavel");
  ASSERT_NE(ts_, nullptr);
  grpc::Status close_status;
  v1::CloseSessionResponse closed;
  std::atomic<bool> close_done{false};
  std::thread closer = CloseInTheBackground(stub(), s, &close_status, &closed, &close_done);
  const absl::Time t0 = absl::Now();
  ts_->server->Shutdown(absl::Milliseconds(100));
  closer.join();
  EXPECT_LT(absl::Now() - t0, absl::Seconds(60 * HANDLIFT_TEST_TIME_SCALE));
  ASSERT_TRUE(close_status.ok()) << close_status.error_code() << " "
                                 << close_status.error_message();
  EXPECT_EQ(closed.final_info().state(), v1::SESSION_STATE_CLOSED);
}

// DeleteProfile while the user's calibration is being solved: the profile
// must not come back once the solve is done.
TEST_F(ServiceTest, ADeletedProfileIsNotStoredAgainByARunningCalibration) {
  ServerOptions options = TestOptions();
  options.test_calibration_frame_delay = absl::Milliseconds(20);  // 60 frames: 1.2 s
  ProfileStore* const store_view = StartWithMemoryStore(options);
  ASSERT_NE(ts_, nullptr);
  SynthInput in = MakeSynthInput(21, 60);
  v1::OpenSessionResponse s = CloseACalibrationWindow(stub(), in, "hana");
  v1::DeleteProfileResponse deleted;
  ASSERT_TRUE(DeleteProfile(stub(), "hana", &deleted).ok());
  EXPECT_FALSE(deleted.existed());
  // The calibration still completes: the session lifts with it.
  ASSERT_TRUE(WaitForSession(
      stub(), s,
      [](const v1::SessionInfo& i) {
        return i.calibration_state() != v1::CALIBRATION_STATE_CALIBRATING;
      },
      absl::Seconds(30)));
  v1::SessionInfo info;
  ASSERT_TRUE(GetSession(stub(), s, &info).ok());
  EXPECT_EQ(info.profile_source(), v1::PROFILE_SOURCE_CALIBRATED);
  ts_->server->Shutdown(absl::Seconds(30));
  EXPECT_EQ(store_view->Get("hana").status().code(), absl::StatusCode::kNotFound);
}

// The same when the session is closed (and out of the registry) before the
// delete, its solve still running.
TEST_F(ServiceTest, ADeletedProfileIsNotStoredAgainByAClosedSessionsCalibration) {
  ServerOptions options = TestOptions();
  options.test_calibration_frame_delay = absl::Milliseconds(20);  // 60 frames: 1.2 s
  options.close_calibration_wait = absl::ZeroDuration();  // CloseSession does not wait for it
  ProfileStore* const store_view = StartWithMemoryStore(options);
  ASSERT_NE(ts_, nullptr);
  SynthInput in = MakeSynthInput(21, 60);
  v1::OpenSessionResponse s = CloseACalibrationWindow(stub(), in, "ines");
  v1::CloseSessionResponse closed;
  ASSERT_TRUE(Close(stub(), s, &closed).ok());
  ASSERT_EQ(closed.final_info().calibration_state(), v1::CALIBRATION_STATE_CALIBRATING)
      << "calibrated before the delete; the test needs a longer feed";
  v1::DeleteProfileResponse deleted;
  ASSERT_TRUE(DeleteProfile(stub(), "ines", &deleted).ok());
  ts_->server->Shutdown(absl::Seconds(30));  // the solve finishes in the drain
  EXPECT_EQ(store_view->Get("ines").status().code(), absl::StatusCode::kNotFound);
}

// A session closed while its window is still open abandons the calibration,
// and its final_info says so rather than CALIBRATING.
TEST_F(ServiceTest, CloseSessionWithTheWindowOpenReportsTheCalibrationAbandoned) {
  ProfileStore* const store = StartWithMemoryStore(TestOptions());
  ASSERT_NE(ts_, nullptr);
  SynthInput in = MakeSynthInput(21, 10);
  v1::OpenSessionResponse s =
      MustOpen(stub(), OpenRequest(in, "pia", v1::CALIBRATION_MODE_AUTO, /*frames=*/1000));
  StreamClient stream(stub(), s.session_id(), s.resume_token());
  ASSERT_TRUE(StreamPaced(stream, in.frames, in.frames.size()));
  v1::CloseSessionResponse closed;
  ASSERT_TRUE(Close(stub(), s, &closed).ok());
  EXPECT_TRUE(stream.Finish().ok());
  EXPECT_EQ(closed.final_info().calibration_state(), v1::CALIBRATION_STATE_TRACKING);
  EXPECT_EQ(closed.final_info().profile_source(), v1::PROFILE_SOURCE_DEFAULT);
  EXPECT_THAT(closed.final_info().calibration_message(), HasSubstr("abandoned (session closed)"));
  EXPECT_EQ(store->Get("pia").status().code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace handlift::server::testing

namespace handlift::server::testing {
namespace {

v1::OpenSessionRequest DurationRequest(const SynthInput& in, double duration_s, uint32_t frames) {
  v1::OpenSessionRequest req = OpenRequest(in, "", v1::CALIBRATION_MODE_AUTO, frames);
  req.mutable_calibration()->set_duration_s(duration_s);
  return req;
}

// A duration window over capture times that do not advance (unset, or a
// clock running backwards) used to stay open for ever, the session
// CALIBRATING at progress 0 and queueing every frame for the calibrator. It
// now closes by frame count after `calibration.frames` such frames in a row,
// calibrates, and says why.
TEST_F(ServiceTest, ADurationWindowWhoseCaptureTimesDoNotAdvanceStillCloses) {
  Start();
  SynthInput in = MakeSynthInput(21, 240);
  for (bool decreasing : {false, true}) {
    SCOPED_TRACE(decreasing ? "decreasing capture times" : "capture times all 0");
    std::vector<v1::FrameIn> frames = in.frames;
    for (size_t i = 0; i < frames.size(); ++i) {
      frames[i].set_capture_time_ns(
          decreasing ? 1'000'000'000 - static_cast<int64_t>(i) * 16'000'000 : 0);
    }
    v1::OpenSessionResponse open = MustOpen(stub(), DurationRequest(in, 1.0, /*frames=*/60));
    EXPECT_EQ(open.calibration_state(), v1::CALIBRATION_STATE_CALIBRATING);
    StreamClient stream(stub(), open.session_id(), open.resume_token());
    const bool done =
        StreamUntilTracking(stream, frames, absl::Seconds(20 * HANDLIFT_TEST_TIME_SCALE));
    stream.WritesDone();
    ASSERT_TRUE(stream.Finish().ok());
    const std::vector<v1::PoseOut> replies = stream.replies();
    ASSERT_TRUE(done) << "the window never closed; " << replies.size() << " replies, progress "
                      << replies.back().calibration_progress();
    // Progress rose with the frames while the window was open.
    ASSERT_GE(replies.size(), 60u);
    EXPECT_GT(replies[29].calibration_progress(), 0.4f);
    EXPECT_LT(replies[29].calibration_progress(), 0.6f);
    v1::SessionInfo info;
    ASSERT_TRUE(GetSession(stub(), open, &info).ok());
    EXPECT_EQ(info.calibration_state(), v1::CALIBRATION_STATE_TRACKING);
    EXPECT_EQ(info.profile_source(), v1::PROFILE_SOURCE_CALIBRATED) << info.calibration_message();
    EXPECT_THAT(info.calibration_message(),
                HasSubstr("window closed by frame count: capture_time_ns did not advance for 60 "
                          "frames in a row"));
  }
}

// Capture times are the caller's, any epoch: their difference must not
// overflow (it was signed int64 arithmetic, undefined behaviour, in practice
// a negative span that never closed the window).
TEST_F(ServiceTest, ADurationWindowSpansExtremeCaptureTimesWithoutOverflow) {
  Start();
  SynthInput in = MakeSynthInput(21, 2);
  v1::OpenSessionResponse open = MustOpen(stub(), DurationRequest(in, 1.0, /*frames=*/60));
  std::vector<v1::FrameIn> frames = in.frames;
  frames[0].set_capture_time_ns(std::numeric_limits<int64_t>::min());
  frames[1].set_capture_time_ns(std::numeric_limits<int64_t>::max());
  StreamClient stream(stub(), open.session_id(), open.resume_token());
  ASSERT_TRUE(StreamPaced(stream, frames, frames.size()));
  // 292 years of capture time: the window closed at the second frame (the
  // solve of two frames may well fail; either way calibration is over).
  EXPECT_TRUE(WaitForSession(
      stub(), open,
      [](const v1::SessionInfo& i) {
        return i.calibration_state() == v1::CALIBRATION_STATE_TRACKING;
      },
      absl::Seconds(20 * HANDLIFT_TEST_TIME_SCALE)));
  v1::SessionInfo info;
  ASSERT_TRUE(GetSession(stub(), open, &info).ok());
  EXPECT_THAT(info.calibration_message(), ::testing::Not(HasSubstr("frame count")));
}

}  // namespace
}  // namespace handlift::server::testing
