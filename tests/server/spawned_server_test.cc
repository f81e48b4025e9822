// The handlift-server binary as a process: flags, health, reflection,
// /metrics, SIGTERM drain, and profiles that survive a restart (SQLite).
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <sstream>

#include <gmock/gmock.h>
#include <grpcpp/generic/generic_stub.h>
#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "scoped_temp_dir.h"
#include "server/convert.h"
#include "server_test_util.h"
#include "spawn_process.h"

namespace handlift::server::testing {
namespace {

using ::testing::HasSubstr;

// A spawned handlift-server. stdout is read for the bound port; stderr
// (the JSON log) goes to a file.
class ServerProcess {
 public:
  explicit ServerProcess(std::vector<std::string> args, const std::string& log_path)
      : log_path_(log_path) {
    int out[2];
    if (::pipe2(out, O_CLOEXEC) != 0) return;
    const int log = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (log >= 0) {
      args.insert(args.begin(), HANDLIFT_SERVER_BINARY);
      pid_ = SpawnProcess(std::move(args), out[1], log);
      ::close(log);
    }
    ::close(out[1]);
    stdout_ = ::fdopen(out[0], "r");
  }
  ~ServerProcess() {
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGKILL);
      int st;
      ::waitpid(pid_, &st, 0);
    }
    if (stdout_) std::fclose(stdout_);
  }

  // Reads the "listening on 127.0.0.1:PORT metrics M" line; 0 if the
  // process ended first.
  int ReadPort(int* metrics_port = nullptr) {
    if (!stdout_) return 0;
    char line[256];
    if (!std::fgets(line, sizeof(line), stdout_)) return 0;
    int port = 0, mport = 0;
    if (std::sscanf(line, "listening on 127.0.0.1:%d metrics %d", &port, &mport) < 1) return 0;
    if (metrics_port) *metrics_port = mport;
    return port;
  }

  // Waits up to `timeout` for exit; the exit code, or -1 on timeout/signal.
  int WaitExit(absl::Duration timeout) {
    const absl::Time end = absl::Now() + timeout;
    while (absl::Now() < end) {
      int st = 0;
      pid_t r = ::waitpid(pid_, &st, WNOHANG);
      if (r == pid_) {
        exited_ = true;
        return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
      }
      absl::SleepFor(absl::Milliseconds(10));
    }
    return -1;
  }
  void Signal(int sig) { ::kill(pid_, sig); }
  std::string Log() const {
    std::ifstream f(log_path_);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
  }
  bool started() const { return pid_ > 0; }

 private:
  std::string log_path_;
  pid_t pid_ = -1;
  FILE* stdout_ = nullptr;
  bool exited_ = false;
};

// grpc.reflection.v1alpha ServerReflectionInfo with list_services, over a
// generic stub (Debian ships no reflection client stubs). The raw response.
std::string ReflectionListServices(const std::shared_ptr<grpc::Channel>& channel) {
  grpc::GenericStub generic(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(DeadlineIn(absl::Seconds(5)));
  grpc::CompletionQueue cq;
  auto wait = [&cq](intptr_t want) {
    void* tag;
    bool ok = false;
    if (!cq.Next(&tag, &ok)) return false;
    return ok && reinterpret_cast<intptr_t>(tag) == want;
  };
  auto call = generic.PrepareCall(
      &ctx, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", &cq);
  call->StartCall(reinterpret_cast<void*>(1));
  if (!wait(1)) return "";
  // ServerReflectionRequest{list_services: ""}: field 7, length 0.
  const std::string request("\x3a\x00", 2);
  grpc::Slice slice(request);
  grpc::ByteBuffer req(&slice, 1);
  call->Write(req, reinterpret_cast<void*>(2));
  if (!wait(2)) return "";
  grpc::ByteBuffer resp;
  call->Read(&resp, reinterpret_cast<void*>(3));
  if (!wait(3)) return "";
  call->WritesDone(reinterpret_cast<void*>(4));
  wait(4);
  grpc::Status status;
  call->Finish(&status, reinterpret_cast<void*>(5));
  wait(5);
  std::vector<grpc::Slice> slices;
  if (!resp.Dump(&slices).ok()) return "";
  std::string out;
  for (const grpc::Slice& s : slices)
    out.append(reinterpret_cast<const char*>(s.begin()), s.size());
  return out;
}

TEST(SpawnedServerTest, BadFlagExitsWithAMessage) {
  const ScopedTempDir tmp("handlift_spawn_test");
  ServerProcess p({"--max-sessions=many"}, tmp.File("badflag.log"));
  ASSERT_TRUE(p.started());
  EXPECT_EQ(p.WaitExit(absl::Seconds(10)), 2);
  EXPECT_THAT(p.Log(), HasSubstr("--max-sessions: 'many' is not an integer"));
}

TEST(SpawnedServerTest, ServesDrainsOnSigtermAndProfilesSurviveARestart) {
  const ScopedTempDir tmp("handlift_spawn_test");
  const std::string db = tmp.File("profiles.sqlite");
  const std::vector<std::string> args = {"--listen=127.0.0.1:0", "--metrics-listen=127.0.0.1:0",
                                         "--store=sqlite:" + db, "--workers=1",
                                         "--drain-timeout=5s",   "--log-level=debug"};
  SynthInput in = MakeSynthInput(/*seed=*/7, /*frames=*/200);
  ASSERT_FALSE(in.frames.empty());
  {
    ServerProcess p(args, tmp.File("run1.log"));
    ASSERT_TRUE(p.started());
    int metrics_port = 0;
    const int port = p.ReadPort(&metrics_port);
    ASSERT_GT(port, 0) << p.Log();
    auto channel = NewChannel(absl::StrCat("127.0.0.1:", port));
    auto stub = v1::HandLift::NewStub(channel);
    EXPECT_EQ(HealthStatus(channel, ""), 1);
    EXPECT_THAT(ReflectionListServices(channel), HasSubstr("handlift.v1.HandLift"));

    // One user stored explicitly, one by calibrating in-stream.
    {
      grpc::ClientContext ctx;
      v1::PutProfileRequest req;
      req.set_user_id("frank");
      ProfileToProto(in.sequence.profile, req.mutable_profile());
      v1::PutProfileResponse resp;
      ASSERT_TRUE(stub->PutProfile(&ctx, req, &resp).ok());
    }
    v1::OpenSessionResponse open =
        MustOpen(stub.get(), OpenRequest(in, "erin", v1::CALIBRATION_MODE_AUTO, /*frames=*/40));
    StreamClient stream(stub.get(), open.session_id(), open.resume_token());
    ASSERT_TRUE(
        StreamUntilTracking(stream, in.frames, absl::Seconds(20 * HANDLIFT_TEST_TIME_SCALE)));
    EXPECT_EQ(stream.replies().back().profile_source(), v1::PROFILE_SOURCE_CALIBRATED);
    const std::string metrics = HttpGet(metrics_port, "/metrics");
    EXPECT_THAT(metrics, HasSubstr("handlift_calibrations_total{result=\"ok\"} 1"));

    // SIGTERM: the stream is finished with UNAVAILABLE, the process exits 0
    // within the drain deadline and says so in its log.
    p.Signal(SIGTERM);
    grpc::Status s = stream.Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
    EXPECT_EQ(p.WaitExit(absl::Seconds(10)), 0);
    const std::string log = p.Log();
    EXPECT_THAT(log, HasSubstr("\"event\":\"calibration_done\""));
    EXPECT_THAT(log, HasSubstr("\"event\":\"drain_done\""));
    EXPECT_THAT(log, HasSubstr("\"store_flush\":\"OK\""));
  }
  {
    ServerProcess p(args, tmp.File("run2.log"));
    ASSERT_TRUE(p.started());
    const int port = p.ReadPort();
    ASSERT_GT(port, 0) << p.Log();
    auto stub = v1::HandLift::NewStub(NewChannel(absl::StrCat("127.0.0.1:", port)));
    for (const char* user : {"frank", "erin"}) {
      grpc::ClientContext ctx;
      v1::GetProfileRequest req;
      req.set_user_id(user);
      v1::GetProfileResponse resp;
      EXPECT_TRUE(stub->GetProfile(&ctx, req, &resp).ok()) << user;
    }
    v1::OpenSessionResponse open =
        MustOpen(stub.get(), OpenRequest(in, "erin", v1::CALIBRATION_MODE_AUTO, 40));
    EXPECT_EQ(open.profile_source(), v1::PROFILE_SOURCE_STORED);
    EXPECT_EQ(open.calibration_state(), v1::CALIBRATION_STATE_TRACKING);
    p.Signal(SIGTERM);
    EXPECT_EQ(p.WaitExit(absl::Seconds(10)), 0);
  }
}

}  // namespace
}  // namespace handlift::server::testing
