// Shared helpers for the service tests: an in-process server on an
// ephemeral 127.0.0.1 port, synthetic hands as FrameIn messages, and a
// streaming client on gRPC's sync API with a reader thread.
#ifndef HANDLIFT_TESTS_SERVER_SERVER_TEST_UTIL_H_
#define HANDLIFT_TESTS_SERVER_SERVER_TEST_UTIL_H_

#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "handlift/core/synth.h"
#include "handlift/v1/handlift.grpc.pb.h"
#include "server/server.h"

namespace handlift::server::testing {

namespace v1 = ::handlift::v1;

// Client deadlines are system_clock time points.
std::chrono::system_clock::time_point DeadlineIn(absl::Duration d);

// Fast defaults for tests: 127.0.0.1:0, no /metrics, memory store, 2 lift
// workers, quiet logs.
ServerOptions TestOptions();

struct TestServer {
  std::unique_ptr<HandliftServer> server;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::HandLift::Stub> stub;
};
// Fails the test (ADD_FAILURE) and returns null if the server cannot start.
std::unique_ptr<TestServer> StartTestServer(const ServerOptions& options,
                                            std::unique_ptr<ProfileStore> store = nullptr);
std::shared_ptr<grpc::Channel> NewChannel(const std::string& address);

// A synthetic user's sequence as wire messages (all 21 joints, exact 2D).
struct SynthInput {
  SynthSequence sequence;
  v1::CameraIntrinsics camera;
  std::vector<v1::FrameIn> frames;  // seq = index, capture time from the sequence
};
SynthInput MakeSynthInput(uint64_t seed, int frames, double fps = 60,
                          Handedness hand = Handedness::kRight);
v1::FrameIn FrameFromJoints(const Joints3& joints, const CameraIntrinsics& camera, uint64_t seq,
                            int64_t capture_time_ns);

v1::OpenSessionRequest OpenRequest(const SynthInput& input, const std::string& user_id = "",
                                   v1::CalibrationMode mode = v1::CALIBRATION_MODE_OFF,
                                   uint32_t calibration_frames = 0);

// Opens a session; fails the test on error.
v1::OpenSessionResponse MustOpen(v1::HandLift::Stub* stub, const v1::OpenSessionRequest& req);
grpc::Status GetSession(v1::HandLift::Stub* stub, const v1::OpenSessionResponse& session,
                        v1::SessionInfo* info);
// Polls GetSession until `pred` holds or `timeout`; true if it held.
bool WaitForSession(v1::HandLift::Stub* stub, const v1::OpenSessionResponse& session,
                    const std::function<bool(const v1::SessionInfo&)>& pred,
                    absl::Duration timeout = absl::Seconds(10));

// One Stream RPC. Attaches by metadata unless `attach_in_first_message`.
class StreamClient {
 public:
  // `stream_number` 0: the stream is not numbered (SessionAttach).
  StreamClient(v1::HandLift::Stub* stub, const std::string& session_id, const std::string& token,
               bool use_metadata = true, absl::Duration deadline = absl::Seconds(60),
               uint64_t stream_number = 0);
  ~StreamClient();

  bool Write(const v1::FrameIn& frame);
  void WritesDone();
  void Cancel();  // as if the connection died

  // Waits until `pred(replies)` holds, the stream ends, or `timeout`.
  bool WaitUntil(const std::function<bool(const std::vector<v1::PoseOut>&)>& pred,
                 absl::Duration timeout = absl::Seconds(10));
  bool WaitForCount(size_t n, absl::Duration timeout = absl::Seconds(10));
  std::vector<v1::PoseOut> replies() const;
  bool ended() const;
  // Waits for the server to end the stream and returns its status.
  grpc::Status Finish();

 private:
  void ReadLoop();

  grpc::ClientContext ctx_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::FrameIn, v1::PoseOut>> stream_;
  std::thread reader_;
  mutable absl::Mutex mu_;
  std::vector<v1::PoseOut> replies_ ABSL_GUARDED_BY(mu_);
  bool ended_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ = false;
  grpc::Status status_;
};

// Writes the first `count` of `frames` in order, each once the previous one
// was answered (paced like a camera, so newest-frame-wins drops nothing).
// Fails naming the frame whose write or reply did not come.
::testing::AssertionResult StreamPaced(StreamClient& stream, const std::vector<v1::FrameIn>& frames,
                                       size_t count);

// Writes `frames` round and round, one at a time (each reply waited for up
// to 50 ms, as a live client would pace), until the newest reply is
// TRACKING — the session has finished calibrating — or `timeout`. False if a
// write failed or the time ran out.
bool StreamUntilTracking(StreamClient& stream, const std::vector<v1::FrameIn>& frames,
                         absl::Duration timeout);

// GET http://127.0.0.1:port/path; the body, or "" on failure.
std::string HttpGet(int port, const std::string& path);

// grpc.health.v1 Check for `service` ("" = server).
int HealthStatus(const std::shared_ptr<grpc::Channel>& channel, const std::string& service,
                 grpc::Status* status = nullptr);

}  // namespace handlift::server::testing

#endif  // HANDLIFT_TESTS_SERVER_SERVER_TEST_UTIL_H_
