// handlift client: streams 2D hand keypoints to a handlift-server and gets
// skeleton-compliant 3D hand poses back, for thin devices (phones, headsets).
// Depends on gRPC and protobuf only. C callers: handlift_client_c.h.
//
//   std::unique_ptr<handlift::client::Client> client;
//   grpc::Status s = handlift::client::Client::Connect(options, &client);
//   std::unique_ptr<handlift::client::Session> session;
//   s = client->OpenSession(session_options, &session);
//   session->Send(frame);                 // per camera frame; never blocks
//   handlift::client::Pose pose;
//   while (session->Poll(&pose)) { ... }  // or SessionOptions::on_pose
//   s = session->Close();
//
// Units and frames are the wire's (proto/handlift/v1/handlift.proto): pixels
// for keypoints, METRES and radians for poses, camera frame with OpenCV axes
// (x right, y down, z forward), joints in MediaPipe order. Errors are
// grpc::Status values (codes as the .proto documents); nothing throws.
#ifndef HANDLIFT_CLIENT_CLIENT_H_
#define HANDLIFT_CLIENT_CLIENT_H_

#include <array>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <grpcpp/support/status.h>

namespace handlift::client {

inline constexpr int kNumJoints = 21;

enum class Hand { kRight = 1, kLeft = 2 };  // values of handlift.v1.Handedness

// Pinhole intrinsics of the camera whose (undistorted) image the keypoints
// are in; pixels.
struct CameraIntrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  uint32_t width = 0, height = 0;  // 0 = unknown
};

enum class CalibrationMode { kAuto = 1, kOff = 2, kForce = 3 };

// See handlift.v1.CalibrationSettings.
struct CalibrationSettings {
  CalibrationMode mode = CalibrationMode::kAuto;
  uint32_t frames = 0;             // 0 = the server's default window
  double duration_s = 0;           // > 0: window by capture time instead
  double known_kappa_index_m = 0;  // wrist -> index MCP, METRES; 0 = unknown
};

// Reconnect schedule after a broken stream: attempt n (0-based) waits
// min(max, initial * multiplier^n), scaled by a uniform factor in
// [1 - jitter, 1 + jitter]. A stream that attached successfully resets n.
struct BackoffPolicy {
  std::chrono::milliseconds initial{50};
  double multiplier = 2.0;
  std::chrono::milliseconds max{2000};  // at most 24 h
  double jitter = 0.2;   // in [0, 1)
  int max_attempts = 0;  // consecutive failed attempts before giving up; 0 = until Close()
};

struct ClientOptions {
  std::string target = "127.0.0.1:50051";  // gRPC target, e.g. "host:port"
  bool use_tls = false;                    // plaintext by default (edge box on the LAN)
  std::string tls_root_certs_pem;          // TLS only; empty = gRPC's default roots
  // Deadline of every unary call (OpenSession, CloseSession, health).
  std::chrono::milliseconds rpc_timeout{5000};
  // Connect() waits this long for the channel to become ready.
  std::chrono::milliseconds connect_timeout{5000};
  BackoffPolicy reconnect;
  // HTTP/2 keepalive ping interval to notice dead connections; 0 = off. The
  // server must permit pings this often.
  std::chrono::milliseconds keepalive{0};
};

struct Vec3 {
  double x = 0, y = 0, z = 0;
};
struct Quaternion {  // Hamilton, w the scalar part
  double w = 1, x = 0, y = 0, z = 0;
};

enum class CalibrationState { kUnspecified = 0, kCalibrating = 1, kTracking = 2 };
enum class ProfileSource {
  kUnspecified = 0,
  kDefault = 1,
  kStored = 2,
  kExplicit = 3,
  kCalibrated = 4
};

// One 2D keypoint, pixels of the image the intrinsics describe.
struct Keypoint {
  uint32_t joint = 0;  // MediaPipe index 0..20
  double u_px = 0, v_px = 0;
  std::optional<float> confidence;  // (0, 1]; unset = 1; 0 = not seen
};

// One camera frame's keypoints: any subset of the 21 joints that holds the
// paper's 11 (wrist, thumb MCP, the four finger MCPs, the five tips).
struct Frame {
  int64_t capture_time_ns = 0;  // caller's clock, any epoch; echoed in Pose
  std::vector<Keypoint> keypoints;
};

// The server's answer to one frame (handlift.v1.PoseOut), plus the RTT.
struct Pose {
  uint64_t seq = 0;                    // as returned by Session::Send()
  int64_t capture_time_ns = 0;         // Frame::capture_time_ns, unchanged
  int64_t server_receive_time_ns = 0;  // server clock, Unix epoch
  int64_t server_send_time_ns = 0;
  // google.rpc.Code numbering; non-zero: the frame was not lifted and only
  // the fields above and below `residual_px` are meaningful.
  int status_code = 0;
  std::string status_message;
  bool ok() const { return status_code == 0; }

  std::array<Vec3, kNumJoints> joints_m{};  // camera frame, metres
  Quaternion hand_rotation;                 // R_hand
  Quaternion relative_rotation;             // R_rel
  std::array<double, 15> theta_rad{};       // 3 * finger + joint
  std::array<double, 5> gamma_rad{};
  double thumb_tau_rad = 0, thumb_spread_rad = 0;
  uint32_t flags = 0;  // handlift.v1.PoseFlag bits
  int iterations = 0;
  double residual_px = 0;

  CalibrationState calibration_state = CalibrationState::kUnspecified;
  float calibration_progress = 0;  // 0..1
  ProfileSource profile_source = ProfileSource::kUnspecified;
  uint32_t profile_generation = 0;
  uint64_t server_frames_dropped = 0;  // session total at the server
  uint32_t lift_time_us = 0;           // server-side lift time
  // Send() to arrival of this pose, steady clock: what the app waits.
  std::chrono::nanoseconds rtt{0};
};

// The largest SessionOptions buffers and wait OpenSession() accepts (a larger
// value is INVALID_ARGUMENT naming the field, before any RPC): the poll queue
// holds whole poses (about 1 KiB each), the RTT window 16 bytes per pose.
inline constexpr size_t kMaxPollQueueCapacity = size_t{1} << 16;         // poses
inline constexpr size_t kMaxRttWindow = size_t{1} << 20;                 // poses, 16 MiB
inline constexpr std::chrono::milliseconds kMaxCloseTimeout{3'600'000};  // 1 h

struct SessionOptions {
  CameraIntrinsics camera;  // required: fx, fy > 0
  Hand hand = Hand::kRight;
  // Optional: start with the profile stored under this id and store the
  // calibrated one there. 1-128 bytes of [A-Za-z0-9._:@-].
  std::string user_id;
  // Optional explicit profile: a serialized handlift.v1.Profile (so that the
  // header needs no generated code). Empty = none.
  std::string profile_pb;
  CalibrationSettings calibration;
  // Optional. Called for every pose, in seq order and never twice at once,
  // on one of gRPC's callback threads; while set, poses do not go to the poll
  // queue. It must return quickly (it holds up the session's next read and a
  // thread gRPC shares among calls) and must not call Session::Close()
  // (refused) or destroy the session (the process aborts, saying so).
  // Send() is fine.
  std::function<void(const Pose&)> on_pose;
  // Poll queue bound; when full the oldest pose is discarded (counted).
  // At most kMaxPollQueueCapacity; 0 is taken as 1.
  size_t poll_queue_capacity = 256;
  // RTT statistics cover the last `rtt_window` poses. At most kMaxRttWindow;
  // 0 is taken as 1.
  size_t rtt_window = 1024;
  // Close() waits this long for the server to answer frames already sent.
  // In [0, kMaxCloseTimeout].
  std::chrono::milliseconds close_timeout{2000};
  // When the server no longer knows the session (NOT_FOUND on resume, e.g.
  // after a server restart), open a new one with these options instead of
  // failing. The session id changes; SessionStats::sessions_reopened counts.
  bool reopen_lost_session = false;
};

// What OpenSession returned.
struct SessionInfo {
  std::string session_id;
  ProfileSource profile_source = ProfileSource::kUnspecified;
  CalibrationState calibration_state = CalibrationState::kUnspecified;
  uint32_t calibration_frames = 0;
  int64_t idle_timeout_ms = 0;
  std::string profile_pb;  // serialized handlift.v1.Profile the session starts with
};

// Percentiles are nearest-rank over the window; microseconds.
struct RttStats {
  uint64_t samples = 0;  // in the window
  double p50_us = 0, p90_us = 0, p99_us = 0, max_us = 0, mean_us = 0;
  // Mean server-side time (server_send - server_receive) over the window.
  double mean_server_us = 0;
};

struct SessionStats {
  uint64_t frames_sent = 0;            // accepted by Send()
  uint64_t frames_written = 0;         // written to the stream (counted by the time its pose is)
  // Never written: replaced in the send slot by a newer frame, or still in it
  // when the session failed or Close() ended it (e.g. during a reconnect).
  uint64_t frames_dropped_local = 0;
  uint64_t poses_received = 0;         // every PoseOut for a frame, failed ones too
  uint64_t poses_failed = 0;           // with a non-OK per-frame status
  uint64_t server_frames_dropped = 0;  // last figure the server reported
  uint64_t poll_overflow = 0;          // poses discarded from a full poll queue
  uint64_t reconnects = 0;             // streams attached after the first
  uint64_t sessions_reopened = 0;
};

enum class SessionState {
  kConnecting,    // first stream being set up
  kStreaming,     // a stream is attached
  kReconnecting,  // stream lost; retrying with backoff (Send() still works)
  kClosed,        // Close() done on a session that had not failed
  kFailed,        // gave up; last_error() says why. Final: Close() keeps it
};

// A session: one tracked hand of one camera. Thread-safe: Send(), Poll(),
// WaitForPose() and the getters may be called from any thread concurrently.
class Session {
 public:
  virtual ~Session() = default;  // Close()s if not done yet

  // Queues `frame` for the stream and returns at once with its sequence
  // number (1, 2, ...). Newest frame wins: a frame still waiting to be
  // written is replaced (SessionStats::frames_dropped_local). Returns 0
  // (and queues nothing) after Close() or once the session has failed.
  virtual uint64_t Send(const Frame& frame) = 0;

  // Takes the oldest queued pose into *pose; false if none. Never blocks.
  virtual bool Poll(Pose* pose) = 0;
  // Like Poll(), but waits until `deadline` for a pose. False on timeout or
  // when the session is closed or failed and nothing is queued.
  virtual bool WaitForPose(Pose* pose, std::chrono::system_clock::time_point deadline) = 0;

  virtual RttStats GetRttStats() const = 0;
  virtual SessionStats GetStats() const = 0;
  virtual SessionState state() const = 0;
  // The error that made the session fail (or the last reconnect cause); OK if none.
  virtual grpc::Status last_error() const = 0;
  // The current session id (changes only with reopen_lost_session).
  virtual std::string id() const = 0;
  // What the first OpenSession returned (not updated by a reopen).
  virtual const SessionInfo& open_info() const = 0;

  // Ends the session: writes a frame still waiting, half-closes the stream,
  // waits up to close_timeout for the answers (delivered as usual), then
  // closes the session on the server. Blocks; idempotent (later calls return
  // the first result). Poses already queued stay pollable afterwards.
  // Afterwards state() is kClosed, or kFailed if the session had failed
  // (a failed session stays failed; last_error() is kept). The returned
  // status is Close()'s own (OK when the server no longer has the session).
  // FAILED_PRECONDITION if called from the on_pose callback.
  virtual grpc::Status Close() = 0;
};

// A connection to one server. Thread-safe. Sessions keep the connection
// alive: a Session may outlive its Client.
class Client {
 public:
  virtual ~Client() = default;

  // Creates the channel and waits up to options.connect_timeout for it to be
  // ready. On success *client owns the connection. Errors: INVALID_ARGUMENT
  // (empty target, bad options), UNAVAILABLE (not reachable in time).
  static grpc::Status Connect(const ClientOptions& options, std::unique_ptr<Client>* client);

  // Opens a session and starts streaming (the stream attaches in the
  // background). Errors are the server's (INVALID_ARGUMENT naming the field,
  // RESOURCE_EXHAUSTED, UNAVAILABLE, ...), or DEADLINE_EXCEEDED; options the
  // client itself cannot use (see the SessionOptions limits) are
  // INVALID_ARGUMENT naming the field, before any RPC. If the session cannot
  // be started once the server opened it (out of memory: RESOURCE_EXHAUSTED;
  // no thread: INTERNAL), it is closed at the server again. Nothing throws.
  virtual grpc::Status OpenSession(const SessionOptions& options,
                                   std::unique_ptr<Session>* session) = 0;

  // grpc.health.v1 Check of `service` ("" = the whole server): *serving is
  // true iff the server answers SERVING.
  virtual grpc::Status CheckHealth(bool* serving, const std::string& service = "") = 0;

  virtual const ClientOptions& options() const = 0;
};

}  // namespace handlift::client

#endif  // HANDLIFT_CLIENT_CLIENT_H_
