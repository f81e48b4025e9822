/* The same through the C ABI (what an Android NDK, iOS or Unity P/Invoke
 * binding calls): connect, open, send 30 frames, wait for each pose, close.
 * Usage: stream_example_c [HOST:PORT]   (default 127.0.0.1:50051) */
#include <stdio.h>
#include <string.h>

#include "hand_frame.h"
#include "handlift/client/handlift_client_c.h"

int main(int argc, char** argv) {
  hl_client_options options;
  hl_client_options_init(&options);
  options.target = argc > 1 ? argv[1] : "127.0.0.1:50051";
  hl_client* client = NULL;
  if (hl_client_connect(&options, &client) != HL_OK) {
    fprintf(stderr, "connect: %s\n", hl_last_error());
    return 1;
  }
  hl_session_config config;
  hl_session_config_init(&config);
  config.fx = config.fy = 600;
  config.cx = 320;
  config.cy = 240;
  config.width = 640;
  config.height = 480;
  config.hand = HL_HAND_RIGHT;
  config.calibration_mode = HL_CALIBRATION_OFF;
  hl_session* session = NULL;
  if (hl_session_open(client, &config, &session) != HL_OK) {
    fprintf(stderr, "open: %s\n", hl_last_error());
    hl_client_destroy(client);
    return 1;
  }

  hl_frame frame;
  memset(&frame, 0, sizeof(frame));
  frame.num_keypoints = 21;
  for (uint32_t j = 0; j < 21; ++j) {
    frame.keypoints[j].joint = j;
    frame.keypoints[j].u_px = kExampleKeypoints[j][0];
    frame.keypoints[j].v_px = kExampleKeypoints[j][1];
  }
  int lifted = 0;
  for (int i = 0; i < 30; ++i) {
    uint64_t seq = 0;
    frame.capture_time_ns = (int64_t)i * 16666667;
    if (hl_session_send(session, &frame, &seq) != HL_OK) {
      fprintf(stderr, "send: %s\n", hl_last_error());
      break;
    }
    hl_pose pose;
    int32_t got = 0;
    do {
      hl_session_wait(session, &pose, 5000, &got);
    } while (got && pose.seq != seq);
    if (got && pose.status_code == HL_OK) ++lifted;
  }
  hl_rtt_stats rtt;
  hl_session_get_rtt_stats(session, &rtt);
  const hl_status closed = hl_session_close(session);
  printf("C ABI: lifted %d of 30 frames; RTT p50 %.2f ms, p99 %.2f ms; close: %s\n", lifted,
         rtt.p50_us / 1000, rtt.p99_us / 1000, hl_status_name(closed));
  hl_session_destroy(session);
  hl_client_destroy(client);
  return lifted == 30 && closed == HL_OK ? 0 : 1;
}
