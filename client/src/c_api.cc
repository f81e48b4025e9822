// The C ABI over the C++ client. Every entry point catches everything: no
// C++ exception may cross into C, Java, Swift or C#.
#include <algorithm>
#include <cstddef>
#include <cstring>
#include <exception>
#include <memory>
#include <new>
#include <string>

#include "handlift/client/client.h"
#include "handlift/client/handlift_client_c.h"

// P/Invoke and NDK callers declare these layouts themselves: keep them fixed.
static_assert(sizeof(hl_keypoint) == 32, "hl_keypoint layout changed");
static_assert(sizeof(hl_frame) == 16 + 21 * 32, "hl_frame layout changed");
static_assert(sizeof(hl_pose) == 1088, "hl_pose layout changed");
static_assert(offsetof(hl_pose, joints_m) == 48, "hl_pose layout changed");
static_assert(offsetof(hl_pose, status_message) == 832, "hl_pose layout changed");
static_assert(sizeof(hl_client_options) == 64, "hl_client_options layout changed");
static_assert(sizeof(hl_session_config) == 128, "hl_session_config layout changed");

struct hl_client {
  std::shared_ptr<handlift::client::Client> client;
};

struct hl_session {
  std::unique_ptr<handlift::client::Session> session;
};

namespace {

using handlift::client::Client;
using handlift::client::Pose;

// hl_last_error()'s text: `last_error`, or, when set by an exception
// handler, `fixed_error` (a buffer in thread storage: reporting an exception,
// out of memory in particular, must not allocate, or a second exception
// would escape into C).
thread_local std::string last_error;
thread_local char fixed_error[512];
thread_local bool error_is_fixed = false;

hl_status Fail(hl_status code, std::string message) {
  last_error = std::move(message);  // a move: cannot throw
  error_is_fixed = false;
  return code;
}

void ClearError() noexcept {
  last_error.clear();  // keeps the capacity: never allocates
  error_is_fixed = false;
}

// "<fn>: <what>" into fixed_error, truncated to fit; allocates nothing.
hl_status FailFixed(hl_status code, const char* fn, const char* what) noexcept {
  size_t n = 0;
  for (const char* part : {fn, ": ", what}) {
    for (const char* c = part; c != nullptr && *c != '\0' && n + 1 < sizeof(fixed_error); ++c) {
      fixed_error[n++] = *c;
    }
  }
  fixed_error[n] = '\0';
  last_error.clear();
  error_is_fixed = true;
  return code;
}

hl_status FromGrpc(const grpc::Status& s) {
  if (s.ok()) {
    ClearError();
    return HL_OK;
  }
  return Fail(static_cast<hl_status>(s.error_code()), s.error_message());
}

// Runs `body`, turning any escaping exception into HL_RESOURCE_EXHAUSTED
// (out of memory) or HL_INTERNAL, without allocating.
template <typename F>
hl_status Guard(const char* fn, F&& body) noexcept {
  try {
    return body();
  } catch (const std::bad_alloc&) {
    return FailFixed(HL_RESOURCE_EXHAUSTED, fn, "out of memory");
  } catch (const std::exception& e) {
    return FailFixed(HL_INTERNAL, fn, e.what());
  } catch (...) {
    return FailFixed(HL_INTERNAL, fn, "unknown exception");
  }
}

void PoseToC(const Pose& in, hl_pose* out) {
  std::memset(out, 0, sizeof(*out));
  out->seq = in.seq;
  out->capture_time_ns = in.capture_time_ns;
  out->server_receive_time_ns = in.server_receive_time_ns;
  out->server_send_time_ns = in.server_send_time_ns;
  out->rtt_ns = in.rtt.count();
  out->status_code = in.status_code;
  out->flags = in.flags;
  for (int j = 0; j < HL_NUM_JOINTS; ++j) {
    out->joints_m[j][0] = in.joints_m[j].x;
    out->joints_m[j][1] = in.joints_m[j].y;
    out->joints_m[j][2] = in.joints_m[j].z;
  }
  const auto quat = [](const handlift::client::Quaternion& q, double* o) {
    o[0] = q.w;
    o[1] = q.x;
    o[2] = q.y;
    o[3] = q.z;
  };
  quat(in.hand_rotation, out->hand_rotation_wxyz);
  quat(in.relative_rotation, out->relative_rotation_wxyz);
  std::copy(in.theta_rad.begin(), in.theta_rad.end(), out->theta_rad);
  std::copy(in.gamma_rad.begin(), in.gamma_rad.end(), out->gamma_rad);
  out->thumb_tau_rad = in.thumb_tau_rad;
  out->thumb_spread_rad = in.thumb_spread_rad;
  out->residual_px = in.residual_px;
  out->iterations = in.iterations;
  out->calibration_state = static_cast<int32_t>(in.calibration_state);
  out->calibration_progress = in.calibration_progress;
  out->profile_source = static_cast<int32_t>(in.profile_source);
  out->profile_generation = in.profile_generation;
  out->lift_time_us = in.lift_time_us;
  out->server_frames_dropped = in.server_frames_dropped;
  const size_t n = std::min(in.status_message.size(), sizeof(out->status_message) - 1);
  std::memcpy(out->status_message, in.status_message.data(), n);
  out->status_message[n] = '\0';
}

std::chrono::milliseconds Ms(int32_t v) { return std::chrono::milliseconds(v); }

}  // namespace

extern "C" {

uint32_t hl_abi_version(void) { return HL_ABI_VERSION; }

const char* hl_last_error(void) { return error_is_fixed ? fixed_error : last_error.c_str(); }

const char* hl_status_name(hl_status status) {
  static const char* const kNames[] = {"OK",
                                       "CANCELLED",
                                       "UNKNOWN",
                                       "INVALID_ARGUMENT",
                                       "DEADLINE_EXCEEDED",
                                       "NOT_FOUND",
                                       "ALREADY_EXISTS",
                                       "PERMISSION_DENIED",
                                       "RESOURCE_EXHAUSTED",
                                       "FAILED_PRECONDITION",
                                       "ABORTED",
                                       "OUT_OF_RANGE",
                                       "UNIMPLEMENTED",
                                       "INTERNAL",
                                       "UNAVAILABLE",
                                       "DATA_LOSS",
                                       "UNAUTHENTICATED"};
  if (status < 0 || status > HL_UNAUTHENTICATED) return "UNKNOWN_STATUS";
  return kNames[status];
}

void hl_client_options_init(hl_client_options* o) {
  if (o == nullptr) return;
  const handlift::client::ClientOptions d;
  std::memset(o, 0, sizeof(*o));
  o->struct_size = sizeof(*o);
  o->target = nullptr;
  o->rpc_timeout_ms = static_cast<int32_t>(d.rpc_timeout.count());
  o->connect_timeout_ms = static_cast<int32_t>(d.connect_timeout.count());
  o->reconnect_initial_ms = static_cast<int32_t>(d.reconnect.initial.count());
  o->reconnect_max_ms = static_cast<int32_t>(d.reconnect.max.count());
  o->reconnect_multiplier = d.reconnect.multiplier;
  o->reconnect_jitter = d.reconnect.jitter;
  o->reconnect_max_attempts = d.reconnect.max_attempts;
  o->keepalive_ms = static_cast<int32_t>(d.keepalive.count());
}

hl_status hl_client_connect(const hl_client_options* o, hl_client** out) {
  return Guard("hl_client_connect", [&]() -> hl_status {
    if (out == nullptr) return Fail(HL_INVALID_ARGUMENT, "hl_client_connect: out is NULL");
    *out = nullptr;
    if (o == nullptr) return Fail(HL_INVALID_ARGUMENT, "hl_client_connect: options is NULL");
    if (o->struct_size != sizeof(hl_client_options)) {
      return Fail(HL_INVALID_ARGUMENT, "hl_client_connect: options.struct_size is " +
                                           std::to_string(o->struct_size) + ", expected " +
                                           std::to_string(sizeof(hl_client_options)) +
                                           " (call hl_client_options_init)");
    }
    if (o->target == nullptr || o->target[0] == '\0') {
      return Fail(HL_INVALID_ARGUMENT, "hl_client_connect: options.target is required (host:port)");
    }
    handlift::client::ClientOptions opts;
    opts.target = o->target;
    opts.use_tls = o->use_tls != 0;
    if (o->tls_root_certs_pem != nullptr) opts.tls_root_certs_pem = o->tls_root_certs_pem;
    opts.rpc_timeout = Ms(o->rpc_timeout_ms);
    opts.connect_timeout = Ms(o->connect_timeout_ms);
    opts.reconnect.initial = Ms(o->reconnect_initial_ms);
    opts.reconnect.max = Ms(o->reconnect_max_ms);
    opts.reconnect.multiplier = o->reconnect_multiplier;
    opts.reconnect.jitter = o->reconnect_jitter;
    opts.reconnect.max_attempts = o->reconnect_max_attempts;
    opts.keepalive = Ms(o->keepalive_ms);
    std::unique_ptr<Client> client;
    const hl_status s = FromGrpc(Client::Connect(opts, &client));
    if (s != HL_OK) return s;
    *out = new hl_client{std::shared_ptr<Client>(std::move(client))};
    return HL_OK;
  });
}

void hl_client_destroy(hl_client* client) {
  try {
    delete client;
  } catch (...) {
  }
}

hl_status hl_client_check_health(hl_client* client, int32_t* serving) {
  return Guard("hl_client_check_health", [&]() -> hl_status {
    if (client == nullptr || serving == nullptr) {
      return Fail(HL_INVALID_ARGUMENT,
                  "hl_client_check_health: client and serving must not be NULL");
    }
    bool ok = false;
    const hl_status s = FromGrpc(client->client->CheckHealth(&ok));
    *serving = ok ? 1 : 0;
    return s;
  });
}

void hl_session_config_init(hl_session_config* c) {
  if (c == nullptr) return;
  const handlift::client::SessionOptions d;
  std::memset(c, 0, sizeof(*c));
  c->struct_size = sizeof(*c);
  c->hand = HL_HAND_RIGHT;
  c->calibration_mode = HL_CALIBRATION_AUTO;
  c->poll_queue_capacity = static_cast<uint32_t>(d.poll_queue_capacity);
  c->rtt_window = static_cast<uint32_t>(d.rtt_window);
  c->close_timeout_ms = static_cast<int32_t>(d.close_timeout.count());
}

hl_status hl_session_open(hl_client* client, const hl_session_config* c, hl_session** out) {
  return Guard("hl_session_open", [&]() -> hl_status {
    if (out == nullptr) return Fail(HL_INVALID_ARGUMENT, "hl_session_open: out is NULL");
    *out = nullptr;
    if (client == nullptr) return Fail(HL_INVALID_ARGUMENT, "hl_session_open: client is NULL");
    if (c == nullptr) return Fail(HL_INVALID_ARGUMENT, "hl_session_open: config is NULL");
    if (c->struct_size != sizeof(hl_session_config)) {
      return Fail(HL_INVALID_ARGUMENT, "hl_session_open: config.struct_size is " +
                                           std::to_string(c->struct_size) + ", expected " +
                                           std::to_string(sizeof(hl_session_config)) +
                                           " (call hl_session_config_init)");
    }
    if (c->hand != HL_HAND_RIGHT && c->hand != HL_HAND_LEFT) {
      return Fail(HL_INVALID_ARGUMENT,
                  "hl_session_open: config.hand must be HL_HAND_RIGHT or "
                  "HL_HAND_LEFT, got " +
                      std::to_string(c->hand));
    }
    if (c->calibration_mode < HL_CALIBRATION_AUTO || c->calibration_mode > HL_CALIBRATION_FORCE) {
      return Fail(HL_INVALID_ARGUMENT,
                  "hl_session_open: config.calibration_mode must be "
                  "HL_CALIBRATION_AUTO, _OFF or _FORCE, got " +
                      std::to_string(c->calibration_mode));
    }
    if (c->profile_pb_size > 0 && c->profile_pb == nullptr) {
      return Fail(HL_INVALID_ARGUMENT,
                  "hl_session_open: config.profile_pb is NULL but "
                  "profile_pb_size is not 0");
    }
    handlift::client::SessionOptions opts;
    opts.hand =
        c->hand == HL_HAND_LEFT ? handlift::client::Hand::kLeft : handlift::client::Hand::kRight;
    opts.camera = {c->fx, c->fy, c->cx, c->cy, c->width, c->height};
    if (c->user_id != nullptr) opts.user_id = c->user_id;
    if (c->profile_pb_size > 0) {
      opts.profile_pb.assign(static_cast<const char*>(c->profile_pb), c->profile_pb_size);
    }
    opts.calibration.mode = static_cast<handlift::client::CalibrationMode>(c->calibration_mode);
    opts.calibration.frames = c->calibration_frames;
    opts.calibration.duration_s = c->calibration_duration_s;
    opts.calibration.known_kappa_index_m = c->known_kappa_index_m;
    opts.poll_queue_capacity = c->poll_queue_capacity;
    opts.rtt_window = c->rtt_window;
    opts.close_timeout = Ms(c->close_timeout_ms);
    opts.reopen_lost_session = c->reopen_lost_session != 0;
    auto handle = std::make_unique<hl_session>();
    if (c->on_pose != nullptr) {
      const hl_pose_callback cb = c->on_pose;
      void* const user_data = c->user_data;
      opts.on_pose = [cb, user_data](const Pose& pose) {
        // 1 KiB on the callback thread's stack; a pose per call, no allocation.
        hl_pose out;
        PoseToC(pose, &out);
        cb(user_data, &out);
      };
    }
    const hl_status s = FromGrpc(client->client->OpenSession(opts, &handle->session));
    if (s != HL_OK) return s;
    *out = handle.release();
    return HL_OK;
  });
}

hl_status hl_session_send(hl_session* session, const hl_frame* frame, uint64_t* seq_out) {
  return Guard("hl_session_send", [&]() -> hl_status {
    if (seq_out != nullptr) *seq_out = 0;
    if (session == nullptr || frame == nullptr) {
      return Fail(HL_INVALID_ARGUMENT, "hl_session_send: session and frame must not be NULL");
    }
    if (frame->num_keypoints > HL_NUM_JOINTS) {
      return Fail(HL_INVALID_ARGUMENT, "hl_session_send: frame.num_keypoints is " +
                                           std::to_string(frame->num_keypoints) + ", at most " +
                                           std::to_string(HL_NUM_JOINTS));
    }
    handlift::client::Frame f;
    f.capture_time_ns = frame->capture_time_ns;
    f.keypoints.resize(frame->num_keypoints);
    for (uint32_t i = 0; i < frame->num_keypoints; ++i) {
      const hl_keypoint& k = frame->keypoints[i];
      f.keypoints[i].joint = k.joint;
      f.keypoints[i].u_px = k.u_px;
      f.keypoints[i].v_px = k.v_px;
      if (k.has_confidence != 0) f.keypoints[i].confidence = k.confidence;
    }
    const uint64_t seq = session->session->Send(f);
    if (seq == 0) {
      return Fail(HL_FAILED_PRECONDITION, "hl_session_send: the session is closed or failed: " +
                                              session->session->last_error().error_message());
    }
    if (seq_out != nullptr) *seq_out = seq;
    ClearError();
    return HL_OK;
  });
}

hl_status hl_session_poll(hl_session* session, hl_pose* pose, int32_t* got) {
  return Guard("hl_session_poll", [&]() -> hl_status {
    if (got != nullptr) *got = 0;
    if (session == nullptr || pose == nullptr || got == nullptr) {
      return Fail(HL_INVALID_ARGUMENT, "hl_session_poll: session, pose and got must not be NULL");
    }
    Pose p;
    if (session->session->Poll(&p)) {
      PoseToC(p, pose);
      *got = 1;
    }
    ClearError();
    return HL_OK;
  });
}

hl_status hl_session_wait(hl_session* session, hl_pose* pose, int32_t timeout_ms, int32_t* got) {
  return Guard("hl_session_wait", [&]() -> hl_status {
    if (got != nullptr) *got = 0;
    if (session == nullptr || pose == nullptr || got == nullptr) {
      return Fail(HL_INVALID_ARGUMENT, "hl_session_wait: session, pose and got must not be NULL");
    }
    if (timeout_ms < 0) {
      return Fail(HL_INVALID_ARGUMENT,
                  "hl_session_wait: timeout_ms must be >= 0, got " + std::to_string(timeout_ms));
    }
    Pose p;
    if (session->session->WaitForPose(&p, std::chrono::system_clock::now() + Ms(timeout_ms))) {
      PoseToC(p, pose);
      *got = 1;
    }
    ClearError();
    return HL_OK;
  });
}

hl_status hl_session_get_rtt_stats(hl_session* session, hl_rtt_stats* out) {
  return Guard("hl_session_get_rtt_stats", [&]() -> hl_status {
    if (session == nullptr || out == nullptr) {
      return Fail(HL_INVALID_ARGUMENT,
                  "hl_session_get_rtt_stats: session and out must not be NULL");
    }
    const handlift::client::RttStats s = session->session->GetRttStats();
    *out = {s.samples, s.p50_us, s.p90_us, s.p99_us, s.max_us, s.mean_us, s.mean_server_us};
    ClearError();
    return HL_OK;
  });
}

hl_status hl_session_get_stats(hl_session* session, hl_session_stats* out) {
  return Guard("hl_session_get_stats", [&]() -> hl_status {
    if (session == nullptr || out == nullptr) {
      return Fail(HL_INVALID_ARGUMENT, "hl_session_get_stats: session and out must not be NULL");
    }
    const handlift::client::SessionStats s = session->session->GetStats();
    std::memset(out, 0, sizeof(*out));
    out->frames_sent = s.frames_sent;
    out->frames_written = s.frames_written;
    out->frames_dropped_local = s.frames_dropped_local;
    out->poses_received = s.poses_received;
    out->poses_failed = s.poses_failed;
    out->server_frames_dropped = s.server_frames_dropped;
    out->poll_overflow = s.poll_overflow;
    out->reconnects = s.reconnects;
    out->sessions_reopened = s.sessions_reopened;
    out->state = static_cast<int32_t>(session->session->state());
    ClearError();
    return HL_OK;
  });
}

hl_status hl_session_id(hl_session* session, char* buf, size_t buf_size) {
  return Guard("hl_session_id", [&]() -> hl_status {
    if (session == nullptr || buf == nullptr) {
      return Fail(HL_INVALID_ARGUMENT, "hl_session_id: session and buf must not be NULL");
    }
    const std::string id = session->session->id();
    if (id.size() + 1 > buf_size) {
      if (buf_size > 0) buf[0] = '\0';
      return Fail(HL_OUT_OF_RANGE, "hl_session_id: buffer of " + std::to_string(buf_size) +
                                       " bytes is too small for " + std::to_string(id.size() + 1));
    }
    std::memcpy(buf, id.c_str(), id.size() + 1);
    ClearError();
    return HL_OK;
  });
}

hl_status hl_session_close(hl_session* session) {
  return Guard("hl_session_close", [&]() -> hl_status {
    if (session == nullptr) return Fail(HL_INVALID_ARGUMENT, "hl_session_close: session is NULL");
    return FromGrpc(session->session->Close());
  });
}

void hl_session_destroy(hl_session* session) {
  try {
    delete session;
  } catch (...) {
  }
}

}  // extern "C"
