#include "server_test_util.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "server/convert.h"

namespace handlift::server::testing {

std::chrono::system_clock::time_point DeadlineIn(absl::Duration d) {
  return std::chrono::system_clock::now() + std::chrono::microseconds(absl::ToInt64Microseconds(d));
}

ServerOptions TestOptions() {
  ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.metrics_listen = "";
  o.store = "memory";
  o.workers = 2;
  o.control_workers = 2;
  o.drain_timeout = absl::Seconds(5);
  o.log_level = LogLevel::kWarn;
  return o;
}

std::shared_ptr<grpc::Channel> NewChannel(const std::string& address) {
  grpc::ChannelArguments args;
  // A connection of its own per channel, so one test's cancels cannot
  // affect another channel's calls.
  args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  return grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
}

std::unique_ptr<TestServer> StartTestServer(const ServerOptions& options,
                                            std::unique_ptr<ProfileStore> store) {
  auto server = HandliftServer::Start(options, std::move(store));
  if (!server.ok()) {
    ADD_FAILURE() << "server did not start: " << server.status();
    return nullptr;
  }
  auto ts = std::make_unique<TestServer>();
  ts->server = *std::move(server);
  ts->channel = NewChannel(ts->server->address());
  ts->stub = v1::HandLift::NewStub(ts->channel);
  return ts;
}

v1::FrameIn FrameFromJoints(const Joints3& joints, const CameraIntrinsics& camera, uint64_t seq,
                            int64_t capture_time_ns) {
  v1::FrameIn f;
  f.set_seq(seq);
  f.set_capture_time_ns(capture_time_ns);
  for (int j = 0; j < kNumJoints; ++j) {
    const Eigen::Vector2d px = camera.Project(joints[j]);
    v1::Keypoint* k = f.add_keypoints();
    k->set_joint(static_cast<uint32_t>(j));
    k->set_u_px(px.x());
    k->set_v_px(px.y());
  }
  return f;
}

SynthInput MakeSynthInput(uint64_t seed, int frames, double fps, Handedness hand) {
  SynthOptions opts;
  opts.seed = seed;
  opts.frames = frames;
  opts.fps = fps;
  opts.handedness = hand;
  auto seq = MakeSequence(opts);
  SynthInput in;
  if (!seq.ok()) {
    ADD_FAILURE() << "MakeSequence: " << seq.status();
    return in;
  }
  in.sequence = *std::move(seq);
  CameraToProto(in.sequence.camera, &in.camera);
  for (size_t i = 0; i < in.sequence.joints.size(); ++i) {
    const double t = i < in.sequence.timestamps_s.size() ? in.sequence.timestamps_s[i] : i / fps;
    in.frames.push_back(FrameFromJoints(in.sequence.joints[i], in.sequence.camera, i,
                                        static_cast<int64_t>(t * 1e9)));
  }
  return in;
}

v1::OpenSessionRequest OpenRequest(const SynthInput& input, const std::string& user_id,
                                   v1::CalibrationMode mode, uint32_t calibration_frames) {
  v1::OpenSessionRequest req;
  *req.mutable_camera() = input.camera;
  req.set_handedness(HandednessToProto(input.sequence.profile.handedness));
  req.set_layout(v1::KEYPOINT_LAYOUT_MEDIAPIPE_21);
  req.set_user_id(user_id);
  req.mutable_calibration()->set_mode(mode);
  req.mutable_calibration()->set_frames(calibration_frames);
  return req;
}

v1::OpenSessionResponse MustOpen(v1::HandLift::Stub* stub, const v1::OpenSessionRequest& req) {
  grpc::ClientContext ctx;
  ctx.set_deadline(DeadlineIn(absl::Seconds(10)));
  v1::OpenSessionResponse resp;
  grpc::Status s = stub->OpenSession(&ctx, req, &resp);
  EXPECT_TRUE(s.ok()) << "OpenSession: " << s.error_code() << " " << s.error_message();
  return resp;
}

grpc::Status GetSession(v1::HandLift::Stub* stub, const v1::OpenSessionResponse& session,
                        v1::SessionInfo* info) {
  grpc::ClientContext ctx;
  ctx.set_deadline(DeadlineIn(absl::Seconds(10)));
  v1::GetSessionRequest req;
  req.set_session_id(session.session_id());
  req.set_resume_token(session.resume_token());
  return stub->GetSession(&ctx, req, info);
}

bool WaitForSession(v1::HandLift::Stub* stub, const v1::OpenSessionResponse& session,
                    const std::function<bool(const v1::SessionInfo&)>& pred,
                    absl::Duration timeout) {
  const absl::Time end = absl::Now() + timeout;
  while (absl::Now() < end) {
    v1::SessionInfo info;
    if (GetSession(stub, session, &info).ok() && pred(info)) return true;
    absl::SleepFor(absl::Milliseconds(5));
  }
  return false;
}

StreamClient::StreamClient(v1::HandLift::Stub* stub, const std::string& session_id,
                           const std::string& token, bool use_metadata, absl::Duration deadline,
                           uint64_t stream_number) {
  ctx_.set_deadline(DeadlineIn(deadline));
  if (use_metadata) {
    ctx_.AddMetadata("handlift-session-id", session_id);
    ctx_.AddMetadata("handlift-resume-token", token);
    if (stream_number != 0) ctx_.AddMetadata("handlift-stream-number", std::to_string(stream_number));
  }
  stream_ = stub->Stream(&ctx_);
  if (!use_metadata) {
    v1::FrameIn attach;
    attach.mutable_attach()->set_session_id(session_id);
    attach.mutable_attach()->set_resume_token(token);
    attach.mutable_attach()->set_stream_number(stream_number);
    stream_->Write(attach);
  }
  reader_ = std::thread([this] { ReadLoop(); });
}

StreamClient::~StreamClient() {
  if (!finished_) {
    ctx_.TryCancel();
    Finish();
  }
}

void StreamClient::ReadLoop() {
  v1::PoseOut out;
  while (stream_->Read(&out)) {
    absl::MutexLock lock(&mu_);
    replies_.push_back(out);
  }
  absl::MutexLock lock(&mu_);
  ended_ = true;
}

bool StreamClient::Write(const v1::FrameIn& frame) { return stream_->Write(frame); }
void StreamClient::WritesDone() { stream_->WritesDone(); }
void StreamClient::Cancel() { ctx_.TryCancel(); }

bool StreamClient::WaitUntil(const std::function<bool(const std::vector<v1::PoseOut>&)>& pred,
                             absl::Duration timeout) {
  absl::MutexLock lock(&mu_);
  auto cond = [&]() ABSL_SHARED_LOCKS_REQUIRED(mu_) { return ended_ || pred(replies_); };
  mu_.AwaitWithTimeout(absl::Condition(&cond), timeout);
  return pred(replies_);
}

bool StreamClient::WaitForCount(size_t n, absl::Duration timeout) {
  return WaitUntil([n](const std::vector<v1::PoseOut>& r) { return r.size() >= n; }, timeout);
}

::testing::AssertionResult StreamPaced(StreamClient& stream, const std::vector<v1::FrameIn>& frames,
                                       size_t count) {
  for (size_t i = 0; i < count; ++i) {
    if (!stream.Write(frames[i])) return ::testing::AssertionFailure() << "write of frame " << i;
    if (!stream.WaitForCount(i + 1))
      return ::testing::AssertionFailure() << "no reply to frame " << i;
  }
  return ::testing::AssertionSuccess();
}

bool StreamUntilTracking(StreamClient& stream, const std::vector<v1::FrameIn>& frames,
                         absl::Duration timeout) {
  auto tracking = [](const std::vector<v1::PoseOut>& r) {
    return !r.empty() && r.back().calibration_state() == v1::CALIBRATION_STATE_TRACKING;
  };
  const absl::Time end = absl::Now() + timeout;
  for (size_t sent = 0; !tracking(stream.replies()); ++sent) {
    if (absl::Now() >= end || !stream.Write(frames[sent % frames.size()])) return false;
    stream.WaitForCount(sent + 1, absl::Milliseconds(50));
  }
  return true;
}

std::vector<v1::PoseOut> StreamClient::replies() const {
  absl::MutexLock lock(&mu_);
  return replies_;
}

bool StreamClient::ended() const {
  absl::MutexLock lock(&mu_);
  return ended_;
}

grpc::Status StreamClient::Finish() {
  if (finished_) return status_;
  if (reader_.joinable()) reader_.join();
  status_ = stream_->Finish();
  finished_ = true;
  return status_;
}

std::string HttpGet(int port, const std::string& path) {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return "";
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  timeval tv{5, 0};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    ::close(fd);
    return "";
  }
  const std::string req = absl::StrCat("GET ", path, " HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n");
  if (::write(fd, req.data(), req.size()) != static_cast<ssize_t>(req.size())) {
    ::close(fd);
    return "";
  }
  std::string response;
  char buf[4096];
  for (int i = 0; i < 10000; ++i) {
    const ssize_t n = ::read(fd, buf, sizeof(buf));
    if (n <= 0) break;
    response.append(buf, static_cast<size_t>(n));
  }
  ::close(fd);
  const size_t body = response.find("\r\n\r\n");
  return body == std::string::npos ? "" : response.substr(body + 4);
}

int HealthStatus(const std::shared_ptr<grpc::Channel>& channel, const std::string& service,
                 grpc::Status* status) {
  auto stub = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(DeadlineIn(absl::Seconds(5)));
  grpc::health::v1::HealthCheckRequest req;
  req.set_service(service);
  grpc::health::v1::HealthCheckResponse resp;
  grpc::Status s = stub->Check(&ctx, req, &resp);
  if (status) *status = s;
  return s.ok() ? static_cast<int>(resp.status()) : -1;
}

}  // namespace handlift::server::testing
