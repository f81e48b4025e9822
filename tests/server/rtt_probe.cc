// server_rtt_probe: streams one synthetic hand through a running
// handlift-server at a fixed rate (open loop: every frame on its schedule)
// and prints round-trip latency percentiles; with --server-pid, also the
// server's CPU time per frame (from /proc). A measuring tool for the docs,
// not a test; the load generator of issue 5 does this at scale.
//
//   server_rtt_probe --target 127.0.0.1:50051 --rate 60 --seconds 20
//       [--server-pid PID] [--calibrate] [--warmup 60]
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "absl/strings/numbers.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "server_test_util.h"

namespace {

using handlift::server::testing::DeadlineIn;
using handlift::server::testing::MakeSynthInput;
using handlift::server::testing::NewChannel;
using handlift::server::testing::OpenRequest;
namespace v1 = handlift::v1;

// utime + stime of a process, seconds.
double CpuSeconds(int pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/stat");
  std::string s((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  const size_t close = s.rfind(')');
  if (close == std::string::npos) return -1;
  std::vector<std::string> fields;
  size_t pos = close + 2;
  while (pos < s.size()) {
    size_t next = s.find(' ', pos);
    if (next == std::string::npos) next = s.size();
    fields.push_back(s.substr(pos, next - pos));
    pos = next + 1;
  }
  // Fields after the command: state is index 0; utime 11, stime 12.
  if (fields.size() < 13) return -1;
  return (std::atof(fields[11].c_str()) + std::atof(fields[12].c_str())) /
         static_cast<double>(sysconf(_SC_CLK_TCK));
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t i =
      std::min(v.size() - 1, static_cast<size_t>(p / 100.0 * static_cast<double>(v.size())));
  return v[i];
}

}  // namespace

int main(int argc, char** argv) {
  std::string target = "127.0.0.1:50051";
  double rate = 60, seconds = 20;
  int server_pid = 0, warmup = 60;
  bool calibrate = false;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (a == "--target")
      target = next();
    else if (a == "--rate")
      rate = std::atof(next().c_str());
    else if (a == "--seconds")
      seconds = std::atof(next().c_str());
    else if (a == "--server-pid")
      server_pid = std::atoi(next().c_str());
    else if (a == "--warmup")
      warmup = std::atoi(next().c_str());
    else if (a == "--calibrate")
      calibrate = true;
    else {
      std::fprintf(stderr, "unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  const int frames = static_cast<int>(rate * seconds);
  auto input = MakeSynthInput(/*seed=*/5, std::min(frames + warmup, 3000), rate);
  if (input.frames.empty()) return 1;
  auto stub = v1::HandLift::NewStub(NewChannel(target));
  v1::OpenSessionResponse open;
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(DeadlineIn(absl::Seconds(10)));
    auto req = OpenRequest(input, calibrate ? "probe-user" : "",
                           calibrate ? v1::CALIBRATION_MODE_FORCE : v1::CALIBRATION_MODE_OFF);
    grpc::Status s = stub->OpenSession(&ctx, req, &open);
    if (!s.ok()) {
      std::fprintf(stderr, "OpenSession: %s\n", s.error_message().c_str());
      return 1;
    }
  }
  grpc::ClientContext ctx;
  ctx.AddMetadata("handlift-session-id", open.session_id());
  ctx.AddMetadata("handlift-resume-token", open.resume_token());
  auto stream = stub->Stream(&ctx);

  absl::Mutex mu;
  std::map<uint64_t, std::chrono::steady_clock::time_point> sent;
  std::vector<double> rtt_us, server_us, lift_us;
  int errors = 0;
  uint64_t dropped = 0;
  std::thread reader([&] {
    v1::PoseOut out;
    while (stream->Read(&out)) {
      const auto now = std::chrono::steady_clock::now();
      absl::MutexLock lock(&mu);
      auto it = sent.find(out.seq());
      if (it == sent.end()) continue;
      if (static_cast<int>(out.seq()) >= warmup) {
        rtt_us.push_back(std::chrono::duration<double, std::micro>(now - it->second).count());
        server_us.push_back(
            1e-3 * static_cast<double>(out.server_send_time_ns() - out.server_receive_time_ns()));
        lift_us.push_back(out.lift_time_us());
        if (out.status().code() != 0) ++errors;
      }
      dropped = out.frames_dropped();
      sent.erase(it);
    }
  });

  const auto period = std::chrono::duration<double>(1.0 / rate);
  const auto start = std::chrono::steady_clock::now();
  double cpu0 = 0;
  const int total = warmup + frames;
  for (int i = 0; i < total; ++i) {
    const auto when =
        start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(period * i);
    std::this_thread::sleep_until(when);
    if (i == warmup && server_pid > 0) cpu0 = CpuSeconds(server_pid);
    v1::FrameIn f = input.frames[static_cast<size_t>(i) % input.frames.size()];
    f.set_seq(static_cast<uint64_t>(i));
    {
      absl::MutexLock lock(&mu);
      // Latency is measured from the scheduled send time (open loop).
      sent[f.seq()] = when;
    }
    if (!stream->Write(f)) break;
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const double cpu1 = server_pid > 0 ? CpuSeconds(server_pid) : 0;
  stream->WritesDone();
  reader.join();
  grpc::Status s = stream->Finish();
  absl::MutexLock lock(&mu);
  std::printf(
      "target %s  rate %.0f Hz  frames %d (after %d warm-up)  answered %zu  errors %d  dropped "
      "%llu  stream %s\n",
      target.c_str(), rate, frames, warmup, rtt_us.size(), errors,
      static_cast<unsigned long long>(dropped), s.ok() ? "OK" : s.error_message().c_str());
  std::printf("RTT us: p50 %.0f  p90 %.0f  p99 %.0f  max %.0f\n", Percentile(rtt_us, 50),
              Percentile(rtt_us, 90), Percentile(rtt_us, 99), Percentile(rtt_us, 100));
  std::printf("server receive->send us: p50 %.0f  p99 %.0f   core lift us: p50 %.0f  p99 %.0f\n",
              Percentile(server_us, 50), Percentile(server_us, 99), Percentile(lift_us, 50),
              Percentile(lift_us, 99));
  if (server_pid > 0 && !rtt_us.empty()) {
    std::printf(
        "server CPU: %.3f s for %zu frames = %.1f us/frame (includes the server's idle threads)\n",
        cpu1 - cpu0, rtt_us.size(), 1e6 * (cpu1 - cpu0) / static_cast<double>(rtt_us.size()));
  }
  return errors == 0 ? 0 : 1;
}
