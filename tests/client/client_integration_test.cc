// The client against a real handlift-server binary (spawned on 127.0.0.1,
// ephemeral port; skipped when the server is not built): lifecycle, poll and
// callback delivery, server-side errors, newest-frame-wins under a flood,
// resume after a cut connection, session loss after a server restart,
// giving up, clean close, and the C ABI end to end.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <mutex>
#include <thread>

#include "client_test_util.h"
#include "handlift/client/client.h"
#include "handlift/client/handlift_client_c.h"

namespace handlift::client {
namespace {

using ::testing::HasSubstr;
using namespace std::chrono_literals;
using testing::Fixture;
using testing::LoadFixture;
using testing::Proxy;
using testing::SpawnedServer;

std::chrono::system_clock::time_point In(std::chrono::milliseconds d) {
  return std::chrono::system_clock::now() + d;
}

#define SPAWN_OR_SKIP(var, ...)                                                           \
  std::string var##_error;                                                                \
  std::unique_ptr<SpawnedServer> var = SpawnedServer::Start({__VA_ARGS__}, &var##_error); \
  if (!testing::Executable(testing::ServerBinary())) {                                    \
    GTEST_SKIP() << "handlift-server binary not built: " << var##_error;                  \
  }                                                                                       \
  ASSERT_NE(var, nullptr) << var##_error

class ClientIntegrationTest : public ::testing::Test {
 protected:
  void SetUp() override { fixture_ = LoadFixture(); }

  std::unique_ptr<Client> Connect(const std::string& target, BackoffPolicy backoff = {}) {
    ClientOptions o;
    o.target = target;
    o.connect_timeout = 10s;
    o.reconnect = backoff;
    std::unique_ptr<Client> client;
    grpc::Status s = Client::Connect(o, &client);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return client;
  }

  // The fixture's user with its true profile: no calibration, so poses are
  // deterministic.
  SessionOptions TrackingOptions() const {
    SessionOptions o;
    o.camera = fixture_.camera;
    o.hand = Hand::kRight;
    o.profile_pb = fixture_.profile_pb;
    o.calibration.mode = CalibrationMode::kOff;
    return o;
  }

  // Sends frame i and waits for its pose.
  bool SendAndWait(Session* session, size_t i, Pose* pose) {
    const uint64_t seq = session->Send(fixture_.frames[i % fixture_.frames.size()]);
    if (seq == 0) return false;
    while (session->WaitForPose(pose, In(10s))) {
      if (pose->seq == seq) return true;
    }
    return false;
  }

  Fixture fixture_;
};

TEST_F(ClientIntegrationTest, LifecycleWithPolling) {
  SPAWN_OR_SKIP(server);
  std::unique_ptr<Client> client = Connect(server->target());
  ASSERT_NE(client, nullptr);
  bool serving = false;
  ASSERT_TRUE(client->CheckHealth(&serving).ok());
  EXPECT_TRUE(serving);

  std::unique_ptr<Session> session;
  ASSERT_TRUE(client->OpenSession(TrackingOptions(), &session).ok());
  EXPECT_EQ(session->open_info().profile_source, ProfileSource::kExplicit);
  EXPECT_EQ(session->open_info().calibration_state, CalibrationState::kTracking);
  EXPECT_FALSE(session->id().empty());

  const size_t n = fixture_.frames.size();
  uint64_t previous = 0;
  for (size_t i = 0; i < n; ++i) {
    Pose pose;
    ASSERT_TRUE(SendAndWait(session.get(), i, &pose)) << "frame " << i;
    EXPECT_TRUE(pose.ok()) << pose.status_message;
    EXPECT_GT(pose.seq, previous);
    previous = pose.seq;
    EXPECT_EQ(pose.capture_time_ns, fixture_.frames[i].capture_time_ns);
    EXPECT_GT(pose.rtt.count(), 0);
    EXPECT_GE(pose.server_send_time_ns, pose.server_receive_time_ns);
    for (const Vec3& j : pose.joints_m) {
      EXPECT_TRUE(std::isfinite(j.x) && std::isfinite(j.y));
      EXPECT_GT(j.z, 0.05);  // in front of the camera, metres
      EXPECT_LT(j.z, 3.0);
    }
  }
  EXPECT_EQ(session->state(), SessionState::kStreaming);
  const SessionStats stats = session->GetStats();
  EXPECT_EQ(stats.frames_sent, n);
  EXPECT_EQ(stats.frames_written, n);
  EXPECT_EQ(stats.poses_received, n);
  EXPECT_EQ(stats.poses_failed, 0u);
  EXPECT_EQ(stats.frames_dropped_local, 0u);
  EXPECT_EQ(stats.reconnects, 0u);
  const RttStats rtt = session->GetRttStats();
  EXPECT_EQ(rtt.samples, n);
  EXPECT_GT(rtt.p50_us, 0);
  EXPECT_LE(rtt.p50_us, rtt.p90_us);
  EXPECT_LE(rtt.p90_us, rtt.p99_us);
  EXPECT_LE(rtt.p99_us, rtt.max_us);
  EXPECT_LT(rtt.mean_server_us, rtt.mean_us);

  EXPECT_TRUE(session->Close().ok());
  EXPECT_EQ(session->state(), SessionState::kClosed);
  EXPECT_TRUE(session->Close().ok());  // idempotent
  EXPECT_EQ(session->Send(fixture_.frames[0]), 0u);
}

// The read for a frame's answer is armed with the frame's write, not kept
// pending between frames (so that gRPC's flow-control update rides with the
// frame); an answer must still be read as it comes, after an idle stretch
// too, not when the session's idle read (after 100 ms) would pick it up.
TEST_F(ClientIntegrationTest, AnswersAreReadAsTheyComeThoughReadsWaitForWrites) {
  SPAWN_OR_SKIP(server);
  std::unique_ptr<Client> client = Connect(server->target());
  ASSERT_NE(client, nullptr);
  std::unique_ptr<Session> session;
  ASSERT_TRUE(client->OpenSession(TrackingOptions(), &session).ok());
  std::vector<double> rtt_ms;
  for (size_t i = 0; i < 40; ++i) {
    // Pauses longer than the idle read's delay, and none.
    if (i % 10 == 5) std::this_thread::sleep_for(250ms);
    Pose pose;
    ASSERT_TRUE(SendAndWait(session.get(), i, &pose)) << "frame " << i;
    rtt_ms.push_back(std::chrono::duration<double, std::milli>(pose.rtt).count());
  }
  // An answer read as it comes takes well under 10 ms. One left for the idle read
  // waits 100-200 ms, and without reads armed with writes every other one
  // would (the idle read stays pending and serves the next frame).
  const auto slow = std::count_if(rtt_ms.begin(), rtt_ms.end(), [](double ms) { return ms > 50; });
  EXPECT_LE(slow, 4) << "of 40 answers took over 50 ms";
  EXPECT_EQ(session->GetStats().poses_received, 40u);
  EXPECT_TRUE(session->Close().ok());
}

TEST_F(ClientIntegrationTest, CallbackGetsEveryPoseInOrder) {
  SPAWN_OR_SKIP(server);
  std::unique_ptr<Client> client = Connect(server->target());
  std::mutex mu;
  std::vector<uint64_t> seqs;
  SessionOptions o = TrackingOptions();
  o.on_pose = [&](const Pose& p) {
    std::lock_guard<std::mutex> lock(mu);
    seqs.push_back(p.seq);
  };
  std::unique_ptr<Session> session;
  ASSERT_TRUE(client->OpenSession(o, &session).ok());
  for (const Frame& f : fixture_.frames) {
    session->Send(f);
    std::this_thread::sleep_for(5ms);
  }
  ASSERT_TRUE(session->Close().ok());  // waits for the answers
  Pose unused;
  EXPECT_FALSE(session->Poll(&unused));  // the callback took them all
  const SessionStats stats = session->GetStats();
  std::lock_guard<std::mutex> lock(mu);
  EXPECT_EQ(seqs.size(), stats.poses_received);
  EXPECT_EQ(seqs.size() + stats.frames_dropped_local + stats.server_frames_dropped,
            fixture_.frames.size());
  EXPECT_TRUE(std::is_sorted(seqs.begin(), seqs.end()));
  EXPECT_EQ(seqs.back(), fixture_.frames.size());  // the newest frame always gets through
}

// The callback runs on gRPC's threads, several of which serve the stream;
// the next read starts only once a pose was delivered, so calls never
// overlap and come in seq order, even when answers queue up behind a slow
// callback. Send() from inside the callback works.
TEST_F(ClientIntegrationTest, CallbacksNeverOverlapEvenWhenSlow) {
  SPAWN_OR_SKIP(server);
  std::unique_ptr<Client> client = Connect(server->target());
  std::atomic<int> active{0}, overlaps{0}, calls{0}, sent_inside{0};
  std::atomic<uint64_t> last_seq{0};
  std::atomic<bool> out_of_order{false};
  std::unique_ptr<Session> session;
  SessionOptions o = TrackingOptions();
  o.on_pose = [&](const Pose& p) {
    if (active.fetch_add(1) != 0) overlaps.fetch_add(1);
    if (p.seq <= last_seq.exchange(p.seq)) out_of_order = true;
    std::this_thread::sleep_for(2ms);  // answers queue up meanwhile
    if (calls.fetch_add(1) % 10 == 0 && session->Send(fixture_.frames[0]) != 0) {
      sent_inside.fetch_add(1);
    }
    active.fetch_sub(1);
  };
  ASSERT_TRUE(client->OpenSession(o, &session).ok());
  for (int i = 0; i < 200; ++i) {
    session->Send(fixture_.frames[i % fixture_.frames.size()]);
    std::this_thread::sleep_for(500us);
  }
  ASSERT_TRUE(session->Close().ok());
  EXPECT_GT(calls.load(), 20);
  EXPECT_GT(sent_inside.load(), 0);
  EXPECT_EQ(overlaps.load(), 0) << "of " << calls.load() << " calls";
  EXPECT_FALSE(out_of_order.load());
}

TEST_F(ClientIntegrationTest, ServerErrorsArePreciseAndTheSessionSurvives) {
  SPAWN_OR_SKIP(server);
  std::unique_ptr<Client> client = Connect(server->target());
  std::unique_ptr<Session> session;

  SessionOptions bad = TrackingOptions();
  bad.camera.fx = 0;
  grpc::Status s = client->OpenSession(bad, &session);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("camera.fx"));

  bad = TrackingOptions();
  bad.user_id = "no spaces allowed";
  s = client->OpenSession(bad, &session);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("user_id"));

  bad = TrackingOptions();
  bad.profile_pb = "\xff\xff\xff garbage";
  s = client->OpenSession(bad, &session);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("profile_pb"));

  ASSERT_TRUE(client->OpenSession(TrackingOptions(), &session).ok());
  Frame broken = fixture_.frames[0];
  broken.keypoints.erase(broken.keypoints.begin() + 8);  // index tip
  const uint64_t seq = session->Send(broken);
  Pose pose;
  ASSERT_TRUE(session->WaitForPose(&pose, In(10s)));
  EXPECT_EQ(pose.seq, seq);
  EXPECT_EQ(pose.status_code, static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_THAT(pose.status_message, HasSubstr("missing required joint 8"));
  ASSERT_TRUE(SendAndWait(session.get(), 1, &pose));
  EXPECT_TRUE(pose.ok()) << pose.status_message;
  EXPECT_EQ(session->GetStats().poses_failed, 1u);
  EXPECT_TRUE(session->Close().ok());
}

// Options the client cannot honour (absurd buffer sizes) are refused before
// any RPC, naming the field; nothing throws, and no session is left open at
// the server (with --max-sessions 1 a normal open still succeeds after).
TEST_F(ClientIntegrationTest, UnusableSessionOptionsAreRefusedBeforeTheServerOpensASession) {
  SPAWN_OR_SKIP(server, "--max-sessions=1");
  std::unique_ptr<Client> client = Connect(server->target());
  struct Case {
    const char* field;
    void (*edit)(SessionOptions*);
  } cases[] = {
      {"rtt_window", [](SessionOptions* o) { o->rtt_window = SIZE_MAX; }},
      {"rtt_window", [](SessionOptions* o) { o->rtt_window = 0xFFFFFFFFu; }},
      {"poll_queue_capacity", [](SessionOptions* o) { o->poll_queue_capacity = SIZE_MAX; }},
      {"close_timeout", [](SessionOptions* o) { o->close_timeout = std::chrono::hours(10); }},
      {"rtt_window", [](SessionOptions* o) { o->rtt_window = kMaxRttWindow + 1; }},
      {"poll_queue_capacity",
       [](SessionOptions* o) { o->poll_queue_capacity = kMaxPollQueueCapacity + 1; }},
      {"close_timeout", [](SessionOptions* o) { o->close_timeout = kMaxCloseTimeout + 1ms; }},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.field);
    SessionOptions o = TrackingOptions();
    c.edit(&o);
    std::unique_ptr<Session> session;
    grpc::Status s;
    EXPECT_NO_THROW(s = client->OpenSession(o, &session));
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
    EXPECT_THAT(s.error_message(), HasSubstr(c.field));
    EXPECT_EQ(session, nullptr);
  }

  // The C ABI's uint32 fields, as an app would fill them.
  hl_client_options co;
  hl_client_options_init(&co);
  const std::string target = server->target();
  co.target = target.c_str();
  hl_client* c_client = nullptr;
  ASSERT_EQ(hl_client_connect(&co, &c_client), HL_OK) << hl_last_error();
  hl_session_config sc;
  hl_session_config_init(&sc);
  sc.fx = fixture_.camera.fx;
  sc.fy = fixture_.camera.fy;
  sc.cx = fixture_.camera.cx;
  sc.cy = fixture_.camera.cy;
  sc.rtt_window = 0xFFFFFFFFu;
  hl_session* c_session = nullptr;
  EXPECT_EQ(hl_session_open(c_client, &sc, &c_session), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("rtt_window"));
  EXPECT_EQ(c_session, nullptr);
  hl_client_destroy(c_client);

  // No session was leaked at the server: its only slot is free.
  std::unique_ptr<Session> session;
  grpc::Status s = client->OpenSession(TrackingOptions(), &session);
  ASSERT_TRUE(s.ok()) << s.error_message();
  Pose pose;
  EXPECT_TRUE(SendAndWait(session.get(), 0, &pose));
  EXPECT_TRUE(session->Close().ok());
  // The limits themselves are accepted.
  SessionOptions largest = TrackingOptions();
  largest.rtt_window = kMaxRttWindow;
  largest.poll_queue_capacity = kMaxPollQueueCapacity;
  largest.close_timeout = kMaxCloseTimeout;
  s = client->OpenSession(largest, &session);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_TRUE(SendAndWait(session.get(), 1, &pose));
  EXPECT_TRUE(session->Close().ok());
}

TEST_F(ClientIntegrationTest, FloodingNeverBlocksTheCallerAndTheNewestFrameWins) {
  // Every lift takes >= 20 ms: a client that waited for the server would
  // need 300 * 20 ms = 6 s for the sends below.
  SPAWN_OR_SKIP(server, "--test-lift-delay=20ms", "--workers=1");
  std::unique_ptr<Client> client = Connect(server->target());
  std::unique_ptr<Session> session;
  ASSERT_TRUE(client->OpenSession(TrackingOptions(), &session).ok());
  constexpr int kFrames = 300;
  const auto t0 = std::chrono::steady_clock::now();
  uint64_t last = 0;
  for (int i = 0; i < kFrames; ++i) last = session->Send(fixture_.frames[i % 90]);
  const auto send_time = std::chrono::steady_clock::now() - t0;
  EXPECT_LT(send_time, 1s) << "Send() waited for the network";
  EXPECT_EQ(last, static_cast<uint64_t>(kFrames));

  std::vector<uint64_t> seqs;
  Pose pose;
  while (session->WaitForPose(&pose, In(3s))) {
    seqs.push_back(pose.seq);
    EXPECT_TRUE(pose.ok()) << pose.status_message;
    if (pose.seq == last) break;
  }
  ASSERT_FALSE(seqs.empty());
  EXPECT_EQ(seqs.back(), last);  // the newest frame is never the one dropped
  EXPECT_TRUE(std::is_sorted(seqs.begin(), seqs.end()));
  EXPECT_LT(seqs.size(), static_cast<size_t>(kFrames) / 2);
  const SessionStats stats = session->GetStats();
  EXPECT_EQ(stats.frames_sent, static_cast<uint64_t>(kFrames));
  EXPECT_GT(stats.frames_dropped_local + stats.server_frames_dropped, 0u);
  // Every frame is accounted for: answered, or dropped on one side.
  EXPECT_EQ(stats.poses_received + stats.frames_dropped_local + stats.server_frames_dropped,
            static_cast<uint64_t>(kFrames));
  EXPECT_TRUE(session->Close().ok());
}

TEST_F(ClientIntegrationTest, ResumesTheSameSessionAfterACutConnection) {
  SPAWN_OR_SKIP(server, "--calibration-frames=60");
  Proxy proxy(server->port());
  BackoffPolicy fast;
  fast.initial = 20ms;
  fast.max = 200ms;
  std::unique_ptr<Client> client = Connect("127.0.0.1:" + std::to_string(proxy.port()), fast);
  ASSERT_NE(client, nullptr);
  // Default profile, AUTO calibration: calibration state must survive.
  SessionOptions o = TrackingOptions();
  o.profile_pb.clear();
  o.calibration.mode = CalibrationMode::kAuto;
  std::unique_ptr<Session> session;
  ASSERT_TRUE(client->OpenSession(o, &session).ok());
  ASSERT_EQ(session->open_info().calibration_state, CalibrationState::kCalibrating);
  const std::string id = session->id();

  Pose pose;
  for (size_t i = 0; i < 20; ++i) ASSERT_TRUE(SendAndWait(session.get(), i, &pose));
  const float progress_before = pose.calibration_progress;
  EXPECT_GT(progress_before, 0.0f);
  EXPECT_EQ(pose.calibration_state, CalibrationState::kCalibrating);

  proxy.KillConnections();
  const auto cut = std::chrono::steady_clock::now();
  // Keep streaming as an app would; frames sent while the link is down are
  // replaced in the slot, not queued.
  size_t i = 20;
  bool resumed = false;
  const auto deadline = std::chrono::steady_clock::now() + 15s;
  while (!resumed && std::chrono::steady_clock::now() < deadline) {
    session->Send(fixture_.frames[i++ % 90]);
    while (session->WaitForPose(&pose, In(10ms))) {
      if (session->GetStats().reconnects > 0) resumed = true;
    }
  }
  ASSERT_TRUE(resumed) << "state " << static_cast<int>(session->state()) << ": "
                       << session->last_error().error_message();
  std::printf(
      "resumed %.0f ms after the cut\n",
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - cut).count());
  EXPECT_EQ(session->id(), id);  // the same session, not a new one
  EXPECT_GE(proxy.connections_accepted(), 2);
  EXPECT_EQ(session->GetStats().sessions_reopened, 0u);
  ASSERT_TRUE(SendAndWait(session.get(), i, &pose));
  EXPECT_TRUE(pose.ok());
  // Calibration went on where it was (a new session would restart at 0).
  EXPECT_GE(pose.calibration_progress, progress_before);
  EXPECT_EQ(session->state(), SessionState::kStreaming);
  EXPECT_TRUE(session->Close().ok());
}

TEST_F(ClientIntegrationTest, ASessionTheRestartedServerDoesNotKnowFailsOrIsReopened) {
  for (bool reopen : {false, true}) {
    SCOPED_TRACE(reopen ? "reopen_lost_session" : "fail");
    SPAWN_OR_SKIP(first);
    BackoffPolicy fast;
    fast.initial = 20ms;
    fast.max = 200ms;
    std::unique_ptr<Client> client = Connect(first->target(), fast);
    SessionOptions o = TrackingOptions();
    o.reopen_lost_session = reopen;
    std::unique_ptr<Session> session;
    ASSERT_TRUE(client->OpenSession(o, &session).ok());
    const std::string id = session->id();
    Pose pose;
    ASSERT_TRUE(SendAndWait(session.get(), 0, &pose));

    // A crash and a restart on the same port: the new server has no sessions.
    const int port = first->port();
    first->Stop(/*graceful=*/false);
    std::string error;
    std::unique_ptr<SpawnedServer> second =
        SpawnedServer::Start({"--listen=127.0.0.1:" + std::to_string(port)}, &error);
    ASSERT_NE(second, nullptr) << error;
    ASSERT_EQ(second->port(), port);

    const auto t0 = std::chrono::steady_clock::now();
    const auto deadline = t0 + 15s;
    size_t i = 1;
    bool done = false;
    while (!done && std::chrono::steady_clock::now() < deadline) {
      session->Send(fixture_.frames[i++ % 90]);
      while (session->WaitForPose(&pose, In(10ms))) {
      }
      done = reopen ? session->GetStats().sessions_reopened > 0 &&
                          session->state() == SessionState::kStreaming
                    : session->state() == SessionState::kFailed;
    }
    ASSERT_TRUE(done) << "state " << static_cast<int>(session->state()) << ": "
                      << session->last_error().error_message();
    std::printf(
        "%s after the restart in %.0f ms\n", reopen ? "reopened" : "failed",
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    if (reopen) {
      EXPECT_NE(session->id(), id);
      ASSERT_TRUE(SendAndWait(session.get(), i, &pose));
      EXPECT_TRUE(pose.ok());
      EXPECT_TRUE(session->Close().ok());
    } else {
      EXPECT_EQ(session->last_error().error_code(), grpc::StatusCode::NOT_FOUND);
      EXPECT_EQ(session->Send(fixture_.frames[0]), 0u);
      EXPECT_FALSE(session->WaitForPose(&pose, In(100ms)));  // returns at once
      EXPECT_TRUE(session->Close().ok());                    // nothing to close at the server
      // A failed session stays failed, with its error, after Close().
      EXPECT_EQ(session->state(), SessionState::kFailed);
      EXPECT_EQ(session->last_error().error_code(), grpc::StatusCode::NOT_FOUND);
    }
  }
}

// A session that is lost and whose reopen fails fatally (the new server is
// full: RESOURCE_EXHAUSTED) fails, and an app blocked in WaitForPose() is
// woken by that, not left waiting out its deadline. Deterministic: the proxy
// moves the client to a second server whose one session slot is taken.
TEST_F(ClientIntegrationTest, AFatalReopenFailureWakesAWaiter) {
  SPAWN_OR_SKIP(first);
  std::string error;
  std::unique_ptr<SpawnedServer> full = SpawnedServer::Start({"--max-sessions=1"}, &error);
  ASSERT_NE(full, nullptr) << error;
  std::unique_ptr<Client> other = Connect(full->target());
  std::unique_ptr<Session> occupant;
  ASSERT_TRUE(other->OpenSession(TrackingOptions(), &occupant).ok());

  Proxy proxy(first->port());
  BackoffPolicy slow;  // the waiter below is waiting before the session fails
  slow.initial = slow.max = 300ms;
  slow.jitter = 0;
  std::unique_ptr<Client> client = Connect("127.0.0.1:" + std::to_string(proxy.port()), slow);
  SessionOptions o = TrackingOptions();
  o.reopen_lost_session = true;
  std::unique_ptr<Session> session;
  ASSERT_TRUE(client->OpenSession(o, &session).ok());
  Pose pose;
  ASSERT_TRUE(SendAndWait(session.get(), 0, &pose));

  proxy.SetBackend(full->port());  // a server that does not know the session
  proxy.KillConnections();
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(session->WaitForPose(&pose, In(20s)));
  const double waited_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(waited_s, 10.0) << "WaitForPose was not woken by the failure";
  EXPECT_EQ(session->state(), SessionState::kFailed);
  EXPECT_EQ(session->last_error().error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED)
      << session->last_error().error_message();
  EXPECT_EQ(session->Send(fixture_.frames[1]), 0u);
  EXPECT_TRUE(occupant->Close().ok());
}

// The server expires the session while a frame is being lifted (it ends
// the stream with ABORTED): the session fails, and Close() leaves it failed
// (an app or tool that checks state() after Close() must see the failure).
TEST_F(ClientIntegrationTest, AFailedSessionStaysFailedAfterClose) {
  SPAWN_OR_SKIP(server, "--idle-timeout=300ms", "--test-lift-delay=5s");
  std::unique_ptr<Client> client = Connect(server->target());
  std::unique_ptr<Session> session;
  ASSERT_TRUE(client->OpenSession(TrackingOptions(), &session).ok());
  ASSERT_NE(session->Send(fixture_.frames[0]), 0u);
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (session->state() != SessionState::kFailed && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(10ms);
  }
  ASSERT_EQ(session->state(), SessionState::kFailed);
  EXPECT_EQ(session->last_error().error_code(), grpc::StatusCode::ABORTED);
  EXPECT_THAT(session->last_error().error_message(), HasSubstr("expired"));
  EXPECT_TRUE(session->Close().ok());  // already gone at the server
  EXPECT_EQ(session->state(), SessionState::kFailed);
  EXPECT_EQ(session->last_error().error_code(), grpc::StatusCode::ABORTED);
  EXPECT_TRUE(session->Close().ok());  // idempotent
  EXPECT_EQ(session->state(), SessionState::kFailed);
}

TEST_F(ClientIntegrationTest, GivesUpAfterMaxAttempts) {
  SPAWN_OR_SKIP(server);
  Proxy proxy(server->port());
  BackoffPolicy p;
  p.initial = 20ms;
  p.max = 40ms;
  p.max_attempts = 3;
  std::unique_ptr<Client> client = Connect("127.0.0.1:" + std::to_string(proxy.port()), p);
  std::unique_ptr<Session> session;
  ASSERT_TRUE(client->OpenSession(TrackingOptions(), &session).ok());
  Pose pose;
  ASSERT_TRUE(SendAndWait(session.get(), 0, &pose));
  proxy.SetBackend(0);  // the server is unreachable from now on
  proxy.KillConnections();
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (session->state() != SessionState::kFailed && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(10ms);
  }
  ASSERT_EQ(session->state(), SessionState::kFailed);
  EXPECT_THAT(session->last_error().error_message(), HasSubstr("gave up reconnecting after 3"));
  EXPECT_EQ(session->Send(fixture_.frames[0]), 0u);
  session->Close();  // the server is unreachable: its status does not matter
  EXPECT_EQ(session->state(), SessionState::kFailed);
  EXPECT_THAT(session->last_error().error_message(), HasSubstr("gave up reconnecting after 3"));
}

// A frame that no stream took (the session reconnecting, then failed or
// closed) will never be written, and the stats say so: every frame Send()
// accepted is written or dropped.
TEST_F(ClientIntegrationTest, AFrameLeftInTheSlotWhenTheSessionEndsCountsAsDropped) {
  for (bool close_first : {true, false}) {
    SCOPED_TRACE(close_first ? "closed while reconnecting" : "failed while reconnecting");
    SPAWN_OR_SKIP(server);
    Proxy proxy(server->port());
    BackoffPolicy p;
    p.initial = 200ms;
    p.max = 200ms;
    p.max_attempts = close_first ? 0 : 3;
    std::unique_ptr<Client> client = Connect("127.0.0.1:" + std::to_string(proxy.port()), p);
    std::unique_ptr<Session> session;
    ASSERT_TRUE(client->OpenSession(TrackingOptions(), &session).ok());
    Pose pose;
    ASSERT_TRUE(SendAndWait(session.get(), 0, &pose));
    proxy.SetBackend(0);  // unreachable from now on
    proxy.KillConnections();
    const auto deadline = std::chrono::steady_clock::now() + 10s;
    while (session->state() != SessionState::kReconnecting &&
           std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(1ms);
    }
    ASSERT_EQ(session->state(), SessionState::kReconnecting);
    ASSERT_NE(session->Send(fixture_.frames[1]), 0u);
    if (close_first) {
      session->Close();  // the server is unreachable: its status does not matter
    } else {
      while (session->state() != SessionState::kFailed &&
             std::chrono::steady_clock::now() < deadline) {
        std::this_thread::sleep_for(10ms);
      }
      ASSERT_EQ(session->state(), SessionState::kFailed);
    }
    const SessionStats stats = session->GetStats();
    EXPECT_EQ(stats.frames_sent, 2u);
    EXPECT_EQ(stats.frames_written, 1u);
    EXPECT_EQ(stats.frames_dropped_local, 1u);
  }
}

TEST_F(ClientIntegrationTest, CloseWaitsForTheAnswersOfFramesInFlight) {
  SPAWN_OR_SKIP(server, "--test-lift-delay=150ms");
  std::unique_ptr<Client> client = Connect(server->target());
  std::unique_ptr<Session> session;
  ASSERT_TRUE(client->OpenSession(TrackingOptions(), &session).ok());
  // Wait until the stream is attached, so that the frame reaches the server.
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (session->state() != SessionState::kStreaming &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(5ms);
  }
  const uint64_t seq = session->Send(fixture_.frames[3]);
  ASSERT_TRUE(session->Close().ok());
  Pose pose;
  ASSERT_TRUE(session->Poll(&pose)) << "Close() did not wait for the in-flight frame";
  EXPECT_EQ(pose.seq, seq);
  EXPECT_TRUE(pose.ok());
}

TEST_F(ClientIntegrationTest, CloseFromTheCallbackIsRefused) {
  SPAWN_OR_SKIP(server);
  std::unique_ptr<Client> client = Connect(server->target());
  std::unique_ptr<Session> session;
  std::atomic<int> code{-1};
  SessionOptions o = TrackingOptions();
  o.on_pose = [&](const Pose&) { code = static_cast<int>(session->Close().error_code()); };
  ASSERT_TRUE(client->OpenSession(o, &session).ok());
  session->Send(fixture_.frames[0]);
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (code.load() < 0 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(5ms);
  }
  EXPECT_EQ(code.load(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION));
  EXPECT_TRUE(session->Close().ok());
}

// Destroying the session from its callback cannot be made safe (the callback
// is one of the session's own reactions): the process ends, saying why,
// rather than in std::terminate() or a use after free.
TEST_F(ClientIntegrationTest, DestroyingTheSessionFromTheCallbackAbortsSayingWhy) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  SPAWN_OR_SKIP(server);
  EXPECT_DEATH(
      {
        std::unique_ptr<Client> client = Connect(server->target());
        std::atomic<Session*> target{nullptr};
        SessionOptions o = TrackingOptions();
        o.on_pose = [&](const Pose&) {
          server->Stop(/*graceful=*/false);  // the abort would orphan it
          delete target.exchange(nullptr);
        };
        std::unique_ptr<Session> session;
        if (client->OpenSession(o, &session).ok()) {
          Session* raw = session.release();
          target = raw;
          raw->Send(fixture_.frames[0]);
          std::this_thread::sleep_for(10s);
        }
      },
      "destroyed from its own on_pose callback");
}

// --- the C ABI against the server ---------------------------------------

void FillFrame(const Frame& f, hl_frame* out) {
  *out = {};
  out->capture_time_ns = f.capture_time_ns;
  out->num_keypoints = static_cast<uint32_t>(f.keypoints.size());
  for (size_t i = 0; i < f.keypoints.size(); ++i) {
    out->keypoints[i].joint = f.keypoints[i].joint;
    out->keypoints[i].u_px = f.keypoints[i].u_px;
    out->keypoints[i].v_px = f.keypoints[i].v_px;
  }
}

TEST_F(ClientIntegrationTest, CAbiEndToEnd) {
  SPAWN_OR_SKIP(server);
  const std::string target = server->target();
  hl_client_options co;
  hl_client_options_init(&co);
  co.target = target.c_str();
  hl_client* client = nullptr;
  ASSERT_EQ(hl_client_connect(&co, &client), HL_OK) << hl_last_error();
  int32_t serving = 0;
  ASSERT_EQ(hl_client_check_health(client, &serving), HL_OK);
  EXPECT_EQ(serving, 1);

  hl_session_config sc;
  hl_session_config_init(&sc);
  sc.fx = fixture_.camera.fx;
  sc.fy = fixture_.camera.fy;
  sc.cx = fixture_.camera.cx;
  sc.cy = fixture_.camera.cy;
  sc.width = fixture_.camera.width;
  sc.height = fixture_.camera.height;
  sc.profile_pb = fixture_.profile_pb.data();
  sc.profile_pb_size = fixture_.profile_pb.size();
  sc.calibration_mode = HL_CALIBRATION_OFF;
  hl_session* session = nullptr;

  // Bad configs: named, nothing opened.
  hl_session_config bad = sc;
  bad.hand = 7;
  EXPECT_EQ(hl_session_open(client, &bad, &session), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("config.hand"));
  bad = sc;
  bad.struct_size = 12;
  EXPECT_EQ(hl_session_open(client, &bad, &session), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("struct_size"));
  bad = sc;
  bad.calibration_mode = 0;
  EXPECT_EQ(hl_session_open(client, &bad, &session), HL_INVALID_ARGUMENT);
  bad = sc;
  bad.profile_pb = nullptr;
  EXPECT_EQ(hl_session_open(client, &bad, &session), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("profile_pb"));
  bad = sc;
  bad.fx = -1;  // the server's own check, passed through
  EXPECT_EQ(hl_session_open(client, &bad, &session), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("camera.fx"));
  EXPECT_EQ(session, nullptr);

  ASSERT_EQ(hl_session_open(client, &sc, &session), HL_OK) << hl_last_error();
  hl_client_destroy(client);  // the session keeps the connection

  char id[8];
  EXPECT_EQ(hl_session_id(session, id, sizeof(id)), HL_OUT_OF_RANGE);
  char full_id[64];
  ASSERT_EQ(hl_session_id(session, full_id, sizeof(full_id)), HL_OK);
  EXPECT_GT(std::strlen(full_id), 8u);

  hl_frame frame;
  FillFrame(fixture_.frames[0], &frame);
  frame.num_keypoints = 22;
  uint64_t seq = 0;
  EXPECT_EQ(hl_session_send(session, &frame, &seq), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("num_keypoints"));
  hl_pose pose;
  int32_t got = 0;
  EXPECT_EQ(hl_session_wait(session, &pose, -1, &got), HL_INVALID_ARGUMENT);

  for (size_t i = 0; i < 10; ++i) {
    FillFrame(fixture_.frames[i], &frame);
    ASSERT_EQ(hl_session_send(session, &frame, &seq), HL_OK);
    EXPECT_EQ(seq, i + 1);
    do {
      ASSERT_EQ(hl_session_wait(session, &pose, 10000, &got), HL_OK);
      ASSERT_EQ(got, 1);
    } while (pose.seq != seq);
    EXPECT_EQ(pose.status_code, 0) << pose.status_message;
    EXPECT_EQ(pose.capture_time_ns, fixture_.frames[i].capture_time_ns);
    EXPECT_GT(pose.rtt_ns, 0);
    EXPECT_GT(pose.joints_m[0][2], 0.05);
    EXPECT_EQ(pose.calibration_state, HL_TRACKING);
    EXPECT_STREQ(pose.status_message, "");
  }
  // A frame the server rejects: its status and message arrive in the pose.
  FillFrame(fixture_.frames[0], &frame);
  frame.keypoints[3].u_px = std::nan("");
  ASSERT_EQ(hl_session_send(session, &frame, &seq), HL_OK);
  ASSERT_EQ(hl_session_wait(session, &pose, 10000, &got), HL_OK);
  ASSERT_EQ(got, 1);
  EXPECT_EQ(pose.status_code, HL_INVALID_ARGUMENT);
  EXPECT_THAT(pose.status_message, HasSubstr("u_px"));
  EXPECT_EQ(hl_session_poll(session, &pose, &got), HL_OK);
  EXPECT_EQ(got, 0);

  hl_session_stats stats;
  ASSERT_EQ(hl_session_get_stats(session, &stats), HL_OK);
  EXPECT_EQ(stats.frames_sent, 11u);
  EXPECT_EQ(stats.poses_received, 11u);
  EXPECT_EQ(stats.poses_failed, 1u);
  EXPECT_EQ(stats.state, HL_STATE_STREAMING);
  hl_rtt_stats rtt;
  ASSERT_EQ(hl_session_get_rtt_stats(session, &rtt), HL_OK);
  EXPECT_EQ(rtt.samples, 11u);
  EXPECT_GT(rtt.p50_us, 0);

  EXPECT_EQ(hl_session_close(session), HL_OK) << hl_last_error();
  EXPECT_EQ(hl_session_close(session), HL_OK);
  EXPECT_EQ(hl_session_send(session, &frame, &seq), HL_FAILED_PRECONDITION);
  ASSERT_EQ(hl_session_get_stats(session, &stats), HL_OK);
  EXPECT_EQ(stats.state, HL_STATE_CLOSED);
  hl_session_destroy(session);
}

struct CallbackLog {
  std::mutex mu;
  std::vector<uint64_t> seqs;
  std::vector<double> wrist_z;
};

void OnPose(void* user_data, const hl_pose* pose) {
  auto* log = static_cast<CallbackLog*>(user_data);
  std::lock_guard<std::mutex> lock(log->mu);
  log->seqs.push_back(pose->seq);
  log->wrist_z.push_back(pose->joints_m[0][2]);
}

TEST_F(ClientIntegrationTest, CAbiCallback) {
  SPAWN_OR_SKIP(server);
  const std::string target = server->target();
  hl_client_options co;
  hl_client_options_init(&co);
  co.target = target.c_str();
  hl_client* client = nullptr;
  ASSERT_EQ(hl_client_connect(&co, &client), HL_OK) << hl_last_error();
  hl_session_config sc;
  hl_session_config_init(&sc);
  sc.fx = fixture_.camera.fx;
  sc.fy = fixture_.camera.fy;
  sc.cx = fixture_.camera.cx;
  sc.cy = fixture_.camera.cy;
  sc.calibration_mode = HL_CALIBRATION_OFF;
  CallbackLog log;
  sc.on_pose = &OnPose;
  sc.user_data = &log;
  hl_session* session = nullptr;
  ASSERT_EQ(hl_session_open(client, &sc, &session), HL_OK) << hl_last_error();
  hl_frame frame;
  for (size_t i = 0; i < 30; ++i) {
    FillFrame(fixture_.frames[i], &frame);
    ASSERT_EQ(hl_session_send(session, &frame, nullptr), HL_OK);
    std::this_thread::sleep_for(5ms);
  }
  ASSERT_EQ(hl_session_close(session), HL_OK) << hl_last_error();
  {
    std::lock_guard<std::mutex> lock(log.mu);
    ASSERT_FALSE(log.seqs.empty());
    EXPECT_EQ(log.seqs.back(), 30u);
    EXPECT_TRUE(std::is_sorted(log.seqs.begin(), log.seqs.end()));
    for (double z : log.wrist_z) EXPECT_GT(z, 0.05);
  }
  hl_session_destroy(session);
  hl_client_destroy(client);
}

}  // namespace
}  // namespace handlift::client
