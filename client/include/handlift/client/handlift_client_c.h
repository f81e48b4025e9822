/* handlift client, C ABI: for Android NDK, iOS, Unity (P/Invoke) and any
 * other caller that cannot take C++ types. A thin layer over client.h.
 *
 * Conventions:
 *  - Opaque handles (hl_client, hl_session), created by *_connect / *_open
 *    and released by *_destroy. A session keeps its connection alive: the
 *    two may be destroyed in either order.
 *  - Every function that can fail returns an hl_status: 0 (HL_OK) or a gRPC
 *    status code (the server's, or the client's own: HL_INVALID_ARGUMENT for
 *    a bad argument here). hl_last_error() then describes the failure.
 *  - Structs are plain data with fixed-size fields (blittable for P/Invoke).
 *    Option structs start with `struct_size`: fill them with the *_init
 *    function, which sets it; a struct from a different header version is
 *    refused with HL_INVALID_ARGUMENT instead of being misread.
 *  - Units as on the wire: pixels in, METRES and radians out, camera frame
 *    with OpenCV axes (x right, y down, z forward), MediaPipe joint order.
 *  - Thread-safety: all functions are thread-safe; hl_last_error() is per
 *    thread. No function throws or lets a C++ exception escape: running out
 *    of memory is HL_RESOURCE_EXHAUSTED ("<function>: out of memory"), any
 *    other C++ exception HL_INTERNAL; reporting either allocates nothing.
 *  - Strings passed in are copied; strings returned stay valid as stated.
 */
#ifndef HANDLIFT_CLIENT_HANDLIFT_CLIENT_C_H_
#define HANDLIFT_CLIENT_HANDLIFT_CLIENT_C_H_

#include <stddef.h>
#include <stdint.h>

#if defined(_WIN32)
#define HL_API __declspec(dllexport)
#else
#define HL_API __attribute__((visibility("default")))
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* Bumped when a struct or function changes incompatibly. */
#define HL_ABI_VERSION 1
#define HL_NUM_JOINTS 21
#define HL_STATUS_MESSAGE_SIZE 256

typedef int32_t hl_status;
enum {
  HL_OK = 0,
  HL_CANCELLED = 1,
  HL_UNKNOWN = 2,
  HL_INVALID_ARGUMENT = 3,
  HL_DEADLINE_EXCEEDED = 4,
  HL_NOT_FOUND = 5,
  HL_ALREADY_EXISTS = 6,
  HL_PERMISSION_DENIED = 7,
  HL_RESOURCE_EXHAUSTED = 8,
  HL_FAILED_PRECONDITION = 9,
  HL_ABORTED = 10,
  HL_OUT_OF_RANGE = 11,
  HL_UNIMPLEMENTED = 12,
  HL_INTERNAL = 13,
  HL_UNAVAILABLE = 14,
  HL_DATA_LOSS = 15,
  HL_UNAUTHENTICATED = 16
};

enum { HL_HAND_RIGHT = 1, HL_HAND_LEFT = 2 };
enum { HL_CALIBRATION_AUTO = 1, HL_CALIBRATION_OFF = 2, HL_CALIBRATION_FORCE = 3 };
enum { HL_CALIBRATING = 1, HL_TRACKING = 2 }; /* hl_pose.calibration_state */
enum {
  HL_STATE_CONNECTING = 0,
  HL_STATE_STREAMING = 1,
  HL_STATE_RECONNECTING = 2,
  HL_STATE_CLOSED = 3,
  HL_STATE_FAILED = 4
};

typedef struct hl_client hl_client;
typedef struct hl_session hl_session;

typedef struct hl_client_options {
  uint32_t struct_size;           /* sizeof(hl_client_options), set by _init */
  int32_t use_tls;                /* 0 plaintext (default), 1 TLS */
  const char* target;             /* "host:port"; required */
  const char* tls_root_certs_pem; /* TLS only; NULL = gRPC's default roots */
  int32_t rpc_timeout_ms;         /* unary call deadline; default 5000 */
  int32_t connect_timeout_ms;     /* hl_client_connect waits this long; default 5000 */
  int32_t reconnect_initial_ms;   /* backoff: default 50 */
  int32_t reconnect_max_ms;       /* default 2000 */
  double reconnect_multiplier;    /* default 2 */
  double reconnect_jitter;        /* [0, 1); default 0.2 */
  int32_t reconnect_max_attempts; /* 0 = until closed (default) */
  int32_t keepalive_ms;           /* 0 = off (default) */
} hl_client_options;

/* Called on one of gRPC's callback threads for every pose, in seq order and
 * never twice at once. Must return quickly and must not call
 * hl_session_close (refused) or hl_session_destroy (the process aborts,
 * saying so) on its session. `pose` is valid only during the
 * call. Unity/IL2CPP: prefer polling. */
typedef void (*hl_pose_callback)(void* user_data, const struct hl_pose* pose);

typedef struct hl_session_config {
  uint32_t struct_size;   /* sizeof(hl_session_config), set by _init */
  int32_t hand;           /* HL_HAND_RIGHT or HL_HAND_LEFT; default right */
  double fx, fy, cx, cy;  /* intrinsics, pixels; fx, fy > 0 required */
  uint32_t width, height; /* image size, pixels; 0 = unknown */
  const char* user_id;    /* optional, NULL or "" = anonymous */
  /* Optional explicit profile: a serialized handlift.v1.Profile. */
  const void* profile_pb;
  size_t profile_pb_size;
  int32_t calibration_mode;      /* HL_CALIBRATION_*; default AUTO */
  uint32_t calibration_frames;   /* 0 = the server's default */
  double calibration_duration_s; /* > 0: window by capture time */
  double known_kappa_index_m;    /* wrist -> index MCP, metres; 0 = unknown */
  hl_pose_callback on_pose;      /* optional; when set, poses bypass the poll queue */
  void* user_data;               /* passed to on_pose */
  uint32_t poll_queue_capacity;  /* default 256; at most 65536 */
  uint32_t rtt_window;           /* default 1024; at most 1048576 */
  int32_t close_timeout_ms;      /* default 2000; 0..3600000 */
  int32_t reopen_lost_session;   /* 1: open a new session if the server lost it */
} hl_session_config;

typedef struct hl_keypoint {
  double u_px, v_px;      /* pixels */
  uint32_t joint;         /* MediaPipe 0..20 */
  float confidence;       /* (0, 1]; used only if has_confidence */
  int32_t has_confidence; /* 0: confidence not given (counts as 1) */
  int32_t reserved;       /* set to 0 */
} hl_keypoint;

typedef struct hl_frame {
  int64_t capture_time_ns; /* caller's clock, echoed */
  uint32_t num_keypoints;  /* 0..HL_NUM_JOINTS */
  uint32_t reserved;       /* set to 0 */
  hl_keypoint keypoints[HL_NUM_JOINTS];
} hl_frame;

typedef struct hl_pose {
  uint64_t seq;
  int64_t capture_time_ns;
  int64_t server_receive_time_ns; /* server clock, Unix epoch ns */
  int64_t server_send_time_ns;
  int64_t rtt_ns;                    /* send to arrival, this device's steady clock */
  int32_t status_code;               /* 0: lifted; else the frame's gRPC-style code */
  uint32_t flags;                    /* handlift.v1.PoseFlag bits */
  double joints_m[HL_NUM_JOINTS][3]; /* camera frame, metres */
  double hand_rotation_wxyz[4];
  double relative_rotation_wxyz[4];
  double theta_rad[15]; /* 3 * finger + joint */
  double gamma_rad[5];
  double thumb_tau_rad;
  double thumb_spread_rad;
  double residual_px;
  int32_t iterations;
  int32_t calibration_state;  /* HL_CALIBRATING / HL_TRACKING */
  float calibration_progress; /* 0..1 */
  int32_t profile_source;     /* handlift.v1.ProfileSource */
  uint32_t profile_generation;
  uint32_t lift_time_us;
  uint64_t server_frames_dropped;
  char status_message[HL_STATUS_MESSAGE_SIZE]; /* NUL-terminated, truncated */
} hl_pose;

typedef struct hl_rtt_stats {
  uint64_t samples;
  double p50_us, p90_us, p99_us, max_us, mean_us, mean_server_us;
} hl_rtt_stats;

typedef struct hl_session_stats {
  uint64_t frames_sent, frames_written, frames_dropped_local;
  uint64_t poses_received, poses_failed, server_frames_dropped;
  uint64_t poll_overflow, reconnects, sessions_reopened;
  int32_t state; /* HL_STATE_* */
  int32_t reserved;
} hl_session_stats;

HL_API uint32_t hl_abi_version(void);
/* The calling thread's last error message ("" if none); valid until the next
 * hl_* call on this thread. */
HL_API const char* hl_last_error(void);
/* "OK", "INVALID_ARGUMENT", ...; static storage. */
HL_API const char* hl_status_name(hl_status status);

HL_API void hl_client_options_init(hl_client_options* options);
/* *out receives a new client (NULL on error). */
HL_API hl_status hl_client_connect(const hl_client_options* options, hl_client** out);
/* NULL is fine. Sessions stay usable. */
HL_API void hl_client_destroy(hl_client* client);
/* grpc.health.v1 Check of the whole server: *serving = 1 iff SERVING. */
HL_API hl_status hl_client_check_health(hl_client* client, int32_t* serving);

HL_API void hl_session_config_init(hl_session_config* config);
HL_API hl_status hl_session_open(hl_client* client, const hl_session_config* config,
                                 hl_session** out);
/* Never blocks. *seq_out (may be NULL) receives the frame's sequence number.
 * HL_FAILED_PRECONDITION once the session is closed or failed. */
HL_API hl_status hl_session_send(hl_session* session, const hl_frame* frame, uint64_t* seq_out);
/* *got = 1 and *pose filled if a pose was queued, else *got = 0. */
HL_API hl_status hl_session_poll(hl_session* session, hl_pose* pose, int32_t* got);
/* Like poll, waiting up to timeout_ms (>= 0). */
HL_API hl_status hl_session_wait(hl_session* session, hl_pose* pose, int32_t timeout_ms,
                                 int32_t* got);
HL_API hl_status hl_session_get_rtt_stats(hl_session* session, hl_rtt_stats* out);
HL_API hl_status hl_session_get_stats(hl_session* session, hl_session_stats* out);
/* Writes the session id (NUL-terminated) into buf; HL_OUT_OF_RANGE if it
 * does not fit (ids are 24 characters). */
HL_API hl_status hl_session_id(hl_session* session, char* buf, size_t buf_size);
/* Clean close (see Session::Close); idempotent. The handle stays valid
 * (polling still works) until hl_session_destroy. A session that had failed
 * stays HL_STATE_FAILED afterwards; any other is HL_STATE_CLOSED. */
HL_API hl_status hl_session_close(hl_session* session);
/* Closes if needed and frees. NULL is fine. */
HL_API void hl_session_destroy(hl_session* session);

#ifdef __cplusplus
}
#endif

#endif /* HANDLIFT_CLIENT_HANDLIFT_CLIENT_C_H_ */
