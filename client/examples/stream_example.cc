// A minimal app on the C++ client: connect, open a session, stream a hand at
// 60 Hz for one second, print the poses' wrist and the round-trip times.
// Usage: stream_example [HOST:PORT]   (default 127.0.0.1:50051)
#include <chrono>
#include <cstdio>
#include <thread>

#include "hand_frame.h"
#include "handlift/client/client.h"

int main(int argc, char** argv) {
  namespace hc = handlift::client;
  hc::ClientOptions options;
  if (argc > 1) options.target = argv[1];
  std::unique_ptr<hc::Client> client;
  grpc::Status s = hc::Client::Connect(options, &client);
  if (!s.ok()) {
    std::fprintf(stderr, "connect %s: %s\n", options.target.c_str(), s.error_message().c_str());
    return 1;
  }

  hc::SessionOptions session_options;
  session_options.camera = {600, 600, 320, 240, 640, 480};
  session_options.hand = hc::Hand::kRight;
  // One repeated frame cannot calibrate a hand: track with the default one.
  session_options.calibration.mode = hc::CalibrationMode::kOff;
  std::unique_ptr<hc::Session> session;
  s = client->OpenSession(session_options, &session);
  if (!s.ok()) {
    std::fprintf(stderr, "open session: %s\n", s.error_message().c_str());
    return 1;
  }

  hc::Frame frame;
  for (uint32_t j = 0; j < 21; ++j) {
    frame.keypoints.push_back({j, kExampleKeypoints[j][0], kExampleKeypoints[j][1], {}});
  }
  int lifted = 0;
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < 60; ++i) {
    frame.capture_time_ns = i * 16'666'667LL;
    session->Send(frame);  // never blocks
    std::this_thread::sleep_until(start + std::chrono::microseconds(16'667 * (i + 1)));
    hc::Pose pose;
    while (session->Poll(&pose)) {
      if (!pose.ok()) {
        std::fprintf(stderr, "frame %llu: %s\n", static_cast<unsigned long long>(pose.seq),
                     pose.status_message.c_str());
        continue;
      }
      ++lifted;
      if (pose.seq % 20 == 1) {
        std::printf("pose %llu: wrist (%.1f, %.1f, %.1f) mm, rtt %.2f ms\n",
                    static_cast<unsigned long long>(pose.seq), 1000 * pose.joints_m[0].x,
                    1000 * pose.joints_m[0].y, 1000 * pose.joints_m[0].z,
                    std::chrono::duration<double, std::milli>(pose.rtt).count());
      }
    }
  }
  s = session->Close();
  hc::Pose pose;
  while (session->Poll(&pose)) lifted += pose.ok() ? 1 : 0;
  const hc::RttStats rtt = session->GetRttStats();
  std::printf("lifted %d of 60 frames; RTT p50 %.2f ms, p99 %.2f ms; close: %s\n", lifted,
              rtt.p50_us / 1000, rtt.p99_us / 1000, s.ok() ? "OK" : s.error_message().c_str());
  return lifted > 0 && s.ok() ? 0 : 1;
}
