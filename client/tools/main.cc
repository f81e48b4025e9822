// handlift-client: streams a 2D keypoint CSV through a handlift-server at a
// given rate, writes the returned poses as a 3D CSV, prints live RTT (and,
// with --truth, accuracy). Also the container's health probe (--health).
// docs/client.md has the details.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "accuracy.h"
#include "handlift/client/client.h"
#include "handlift/client/handlift_client_c.h"
#include "tool_files.h"

namespace handlift::client::tool {
namespace {

constexpr int kExitOk = 0, kExitError = 1, kExitUsage = 2;
constexpr int kMaxReported = 100;

constexpr char kUsage[] =
    R"(usage: handlift-client --camera CAM.json --input IN.csv --output OUT.csv --hand right|left
                       [--target HOST:PORT] [--rate HZ] [--profile P.json] [--user ID]
                       [--calibration auto|off|force] [--calibration-frames N] [--scale-mm K]
                       [--truth JOINTS3D.csv] [--tls] [--timeout-ms MS] [--quiet] [--strict]
       handlift-client --health [--target HOST:PORT] [--tls] [--timeout-ms MS]

Streams 2D hand keypoints (pixels) through a handlift-server and writes the 3D
poses it returns (mm, camera frame), like `handlift lift --sequence` but remote.
  --target HOST:PORT   the server (default $HANDLIFT_TARGET or 127.0.0.1:50051)
  --camera CAM.json    intrinsics {"fx","fy","cx","cy","width","height"}
  --input IN.csv       2D keypoints frame,joint,u_px,v_px[,confidence]; every frame
                       needs wrist, thumb MCP, the four finger MCPs and the five tips
  --output OUT.csv     3D joints frame,joint,x_mm,y_mm,z_mm for every lifted frame
  --hand right|left    which hand the keypoints show
  --rate HZ            frames per second, on a fixed schedule (default 60); 0 =
                       lock step: each frame is sent when the previous pose arrived
                       (no frame can be dropped)
  --profile P.json     an explicit hand profile (the session then does not calibrate)
  --user ID            user id: reuse the profile stored under it, store the calibrated one
  --calibration MODE   auto (default: calibrate unless a profile is known), off, force
  --calibration-frames N   frames for the calibration window (0 = server default)
  --scale-mm K         known wrist -> index MCP length, mm (fixes the calibrated size)
  --truth J3D.csv      ground truth 3D joints: prints AUC (20-50 mm) and mean error
  --tls                use TLS (gRPC default roots)
  --timeout-ms MS      connect and per-call deadline (default 5000)
  --quiet              no live lines, only the summary
  --strict             exit 1 (no output) if any frame was not lifted
  --health             grpc.health.v1 check: exit 0 iff the server is SERVING
Exit codes: 0 ok, 1 error (bad input, server unreachable, session failed), 2 usage.
)";

struct Flags {
  std::map<std::string, std::string> values;
  std::set<std::string> bools;
  bool Has(const std::string& name) const { return values.count(name) || bools.count(name); }
  std::string Get(const std::string& name, const std::string& fallback = "") const {
    auto it = values.find(name);
    return it == values.end() ? fallback : it->second;
  }
};

int Usage(const std::string& message) {
  std::fprintf(stderr, "handlift-client: %s\n\n%s", message.c_str(), kUsage);
  return kExitUsage;
}

int Error(const std::string& message) {
  std::fprintf(stderr, "handlift-client: error: %s\n", message.c_str());
  return kExitError;
}

std::string StatusText(const grpc::Status& s) {
  // The C ABI's names are gRPC's code names (its codes are gRPC's).
  const int c = static_cast<int>(s.error_code());
  const std::string name = c >= HL_OK && c <= HL_UNAUTHENTICATED
                               ? hl_status_name(static_cast<hl_status>(c))
                               : std::to_string(c);
  return name + ": " + s.error_message();
}

std::optional<Flags> ParseFlags(int argc, char** argv, std::string* error) {
  static const std::set<std::string> kValued = {
      "target",   "camera",  "input",     "output",      "hand",
      "rate",     "profile", "user",      "calibration", "calibration-frames",
      "scale-mm", "truth",   "timeout-ms"};
  static const std::set<std::string> kBool = {"tls", "quiet", "strict", "health", "help"};
  Flags flags;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "-h") arg = "--help";
    if (arg.rfind("--", 0) != 0) {
      *error = "unexpected argument '" + arg + "'";
      return std::nullopt;
    }
    std::string name = arg.substr(2), value;
    bool has_value = false;
    if (size_t eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
      has_value = true;
    }
    if (flags.Has(name)) {
      *error = "--" + name + " given twice";
      return std::nullopt;
    }
    if (kBool.count(name)) {
      if (has_value) {
        *error = "--" + name + " takes no value";
        return std::nullopt;
      }
      flags.bools.insert(name);
    } else if (kValued.count(name)) {
      if (!has_value) {
        if (i + 1 >= argc) {
          *error = "--" + name + " needs a value";
          return std::nullopt;
        }
        value = argv[++i];
      }
      flags.values[name] = value;
    } else {
      *error = "unknown flag --" + name;
      return std::nullopt;
    }
  }
  return flags;
}

bool ParseNumber(const std::string& s, double lo, double hi, double* out) {
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || end != s.c_str() + s.size() || !std::isfinite(v) || v < lo || v > hi)
    return false;
  *out = v;
  return true;
}

const char* CalibrationName(CalibrationState s) {
  switch (s) {
    case CalibrationState::kCalibrating:
      return "CALIBRATING";
    case CalibrationState::kTracking:
      return "TRACKING";
    default:
      return "-";
  }
}

const char* SourceName(ProfileSource s) {
  switch (s) {
    case ProfileSource::kDefault:
      return "default";
    case ProfileSource::kStored:
      return "stored";
    case ProfileSource::kExplicit:
      return "explicit";
    case ProfileSource::kCalibrated:
      return "calibrated";
    default:
      return "-";
  }
}

std::string RttLine(const RttStats& r) {
  char buf[160];
  std::snprintf(buf, sizeof(buf), "RTT p50 %.3f p90 %.3f p99 %.3f max %.3f ms (server %.3f ms)",
                r.p50_us / 1e3, r.p90_us / 1e3, r.p99_us / 1e3, r.max_us / 1e3,
                r.mean_server_us / 1e3);
  return buf;
}

int RunHealth(const ClientOptions& options) {
  std::unique_ptr<Client> client;
  if (grpc::Status s = Client::Connect(options, &client); !s.ok()) {
    return Error("health: " + StatusText(s));
  }
  bool serving = false;
  if (grpc::Status s = client->CheckHealth(&serving); !s.ok()) {
    return Error("health: " + StatusText(s));
  }
  std::printf("%s\n", serving ? "SERVING" : "NOT_SERVING");
  return serving ? kExitOk : kExitError;
}

int Run(int argc, char** argv) {
  std::string flag_error;
  const std::optional<Flags> flags = ParseFlags(argc, argv, &flag_error);
  if (!flags) return Usage(flag_error);
  if (flags->Has("help")) {
    std::fputs(kUsage, stdout);
    return kExitOk;
  }

  ClientOptions copts;
  const char* env_target = std::getenv("HANDLIFT_TARGET");
  copts.target =
      flags->Get("target", env_target != nullptr && *env_target ? env_target : "127.0.0.1:50051");
  copts.use_tls = flags->Has("tls");
  double timeout_ms = 5000;
  if (flags->Has("timeout-ms") && !ParseNumber(flags->Get("timeout-ms"), 1, 3600e3, &timeout_ms)) {
    return Usage("--timeout-ms must be a number of milliseconds in [1, 3600000]");
  }
  copts.rpc_timeout = copts.connect_timeout =
      std::chrono::milliseconds(static_cast<int64_t>(timeout_ms));

  if (flags->Has("health")) {
    for (const char* f : {"camera", "input", "output", "hand", "rate", "profile", "user",
                          "calibration", "calibration-frames", "scale-mm", "truth", "strict"}) {
      if (flags->Has(f)) return Usage(std::string("--health takes no --") + f);
    }
    return RunHealth(copts);
  }

  for (const char* f : {"camera", "input", "output", "hand"}) {
    if (!flags->Has(f)) return Usage(std::string("--") + f + " is required");
  }
  SessionOptions sopts;
  const std::string hand = flags->Get("hand");
  if (hand == "right") {
    sopts.hand = Hand::kRight;
  } else if (hand == "left") {
    sopts.hand = Hand::kLeft;
  } else {
    return Usage("--hand must be right or left, got '" + hand + "'");
  }
  double rate = 60;
  if (flags->Has("rate") && !ParseNumber(flags->Get("rate"), 0, 100000, &rate)) {
    return Usage("--rate must be a number of frames per second in [0, 100000] (0 = lock step)");
  }
  const std::string calibration = flags->Get("calibration", "auto");
  if (calibration == "auto") {
    sopts.calibration.mode = CalibrationMode::kAuto;
  } else if (calibration == "off") {
    sopts.calibration.mode = CalibrationMode::kOff;
  } else if (calibration == "force") {
    sopts.calibration.mode = CalibrationMode::kForce;
  } else {
    return Usage("--calibration must be auto, off or force, got '" + calibration + "'");
  }
  if (flags->Has("calibration-frames")) {
    double n = 0;
    if (!ParseNumber(flags->Get("calibration-frames"), 0, 100000, &n) || n != std::floor(n)) {
      return Usage("--calibration-frames must be an integer in [0, 100000]");
    }
    sopts.calibration.frames = static_cast<uint32_t>(n);
  }
  if (flags->Has("scale-mm")) {
    double k = 0;
    if (!ParseNumber(flags->Get("scale-mm"), 1e-9, 1e6, &k)) {
      return Usage("--scale-mm must be a positive length in millimetres");
    }
    sopts.calibration.known_kappa_index_m = k / 1000.0;
  }
  sopts.user_id = flags->Get("user");
  // The summary's RTT figures cover the whole run, or its last kMaxRttWindow
  // poses (set below, once the input's length is known).
  sopts.rtt_window = 1024;
  const bool quiet = flags->Has("quiet");
  const bool strict = flags->Has("strict");
  const std::string input = flags->Get("input");
  const std::string output = flags->Get("output");

  if (grpc::Status s = ReadCameraJson(flags->Get("camera"), &sopts.camera); !s.ok()) {
    return Error(s.error_message());
  }
  if (flags->Has("profile")) {
    v1::Profile profile;
    if (grpc::Status s = ReadProfileJson(flags->Get("profile"), &profile); !s.ok()) {
      return Error(s.error_message());
    }
    if (profile.handedness() != static_cast<v1::Handedness>(sopts.hand)) {
      return Error(flags->Get("profile") + ": handedness does not match --hand " + hand);
    }
    sopts.profile_pb = profile.SerializeAsString();
  }
  std::vector<KeypointFrame> frames;
  if (grpc::Status s = ReadKeypoints2DCsv(input, /*require_11=*/true, &frames); !s.ok()) {
    return Error(s.error_message());
  }
  sopts.rtt_window = std::min(kMaxRttWindow, std::max<size_t>(sopts.rtt_window, frames.size()));
  std::vector<JointFrame> truth;
  TruthScore score;  // frames the truth does not cover are not scored
  if (flags->Has("truth")) {
    if (grpc::Status s = ReadJoints3DCsv(flags->Get("truth"), /*require_all=*/true, &truth);
        !s.ok()) {
      return Error(s.error_message());
    }
    score = TruthScore(truth);
  }

  std::unique_ptr<Client> client;
  if (grpc::Status s = Client::Connect(copts, &client); !s.ok()) return Error(StatusText(s));
  std::unique_ptr<Session> session;
  if (grpc::Status s = client->OpenSession(sopts, &session); !s.ok()) {
    return Error("open session: " + StatusText(s));
  }
  const SessionInfo& info = session->open_info();
  if (!quiet) {
    std::fprintf(stderr, "handlift-client: session %s on %s: %zu frames at %s, profile %s, %s%s\n",
                 info.session_id.c_str(), copts.target.c_str(), frames.size(),
                 rate > 0 ? (std::to_string(rate) + " Hz").c_str() : "lock step",
                 SourceName(info.profile_source), CalibrationName(info.calibration_state),
                 info.calibration_state == CalibrationState::kCalibrating
                     ? (" (" + std::to_string(info.calibration_frames) + " frames)").c_str()
                     : "");
  }

  // seq (1-based, in send order) -> index into `frames`.
  std::vector<std::optional<Pose>> poses(frames.size());
  std::map<uint64_t, size_t> index_of_seq;
  const Accuracy& accuracy = score.accuracy();
  Pose last;
  bool have_last = false;
  uint64_t newest_answered = 0;
  const auto store = [&](Pose&& p) {
    auto it = index_of_seq.find(p.seq);
    if (it == index_of_seq.end()) return;
    const size_t i = it->second;
    if (p.ok()) score.Lifted(frames[i].frame, p.joints_m);
    last = p;
    have_last = true;
    newest_answered = std::max(newest_answered, p.seq);
    poses[i] = std::move(p);
  };

  const auto t0 = std::chrono::steady_clock::now();
  auto next_report = t0 + std::chrono::seconds(1);
  const auto report = [&](bool force) {
    const auto now = std::chrono::steady_clock::now();
    if (quiet || (!force && now < next_report)) return;
    next_report = now + std::chrono::seconds(1);
    const SessionStats st = session->GetStats();
    std::string line =
        "handlift-client: " +
        std::to_string(std::chrono::duration<double>(now - t0).count()).substr(0, 5) + " s: sent " +
        std::to_string(st.frames_sent) + ", poses " + std::to_string(st.poses_received) +
        " (failed " + std::to_string(st.poses_failed) + "), dropped local " +
        std::to_string(st.frames_dropped_local) + " / server " +
        std::to_string(st.server_frames_dropped) + ", " + RttLine(session->GetRttStats());
    if (have_last) {
      char buf[96];
      std::snprintf(buf, sizeof(buf), ", %s %.0f%% (profile %s, gen %u)",
                    CalibrationName(last.calibration_state), 100.0 * last.calibration_progress,
                    SourceName(last.profile_source), last.profile_generation);
      line += buf;
    }
    if (!truth.empty() && accuracy.lifted() > 0) {
      char buf[96];
      std::snprintf(buf, sizeof(buf), ", AUC %.3f aligned / %.3f, error %.1f mm",
                    accuracy.Auc(true), accuracy.Auc(false), accuracy.MeanErrorMm(false));
      line += buf;
    }
    if (st.reconnects > 0) line += ", reconnects " + std::to_string(st.reconnects);
    std::fprintf(stderr, "%s\n", line.c_str());
  };

  const auto sys_deadline = [](std::chrono::steady_clock::time_point t) {
    return std::chrono::system_clock::now() +
           std::chrono::duration_cast<std::chrono::system_clock::duration>(
               t - std::chrono::steady_clock::now());
  };
  const double period_s = rate > 0 ? 1.0 / rate : 1.0 / 60.0;  // capture-time spacing
  const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(rate > 0 ? 1.0 / rate : 0.0));
  const auto answer_timeout =
      std::chrono::milliseconds(static_cast<int64_t>(timeout_ms)) + std::chrono::seconds(5);
  uint64_t last_seq = 0;
  bool failed = false;
  for (size_t i = 0; i < frames.size() && !failed; ++i) {
    const auto due = t0 + period * static_cast<int64_t>(i);
    Pose p;
    while (std::chrono::steady_clock::now() < due && session->WaitForPose(&p, sys_deadline(due))) {
      store(std::move(p));
      report(false);
    }
    Frame f;
    f.capture_time_ns = static_cast<int64_t>(std::llround(1e9 * period_s * static_cast<double>(i)));
    f.keypoints = frames[i].keypoints;
    last_seq = session->Send(f);
    if (last_seq == 0) {
      failed = true;
      break;
    }
    index_of_seq[last_seq] = i;
    if (rate == 0) {
      // Lock step: this frame's pose (or a failure) before the next one.
      const auto limit = std::chrono::steady_clock::now() + answer_timeout;
      bool answered = false;
      while (!answered && session->WaitForPose(&p, sys_deadline(limit))) {
        answered = p.seq >= last_seq;
        store(std::move(p));
      }
      if (!answered) {
        const SessionState st = session->state();
        if (st == SessionState::kFailed || st == SessionState::kClosed) {
          failed = true;
        } else {
          std::fprintf(stderr, "handlift-client: no answer to frame %lld within %lld ms\n",
                       static_cast<long long>(frames[i].frame),
                       static_cast<long long>(answer_timeout.count()));
        }
      }
    }
    report(false);
  }
  // The last answers: until the last frame's pose, or quiet for a while
  // (frames dropped by newest-frame-wins are never answered).
  {
    Pose p;
    bool done = newest_answered >= last_seq;
    while (!done && !failed) {
      const auto limit = std::chrono::steady_clock::now() + std::chrono::seconds(2);
      if (!session->WaitForPose(&p, sys_deadline(limit))) break;
      done = p.seq >= last_seq;
      store(std::move(p));
    }
  }
  const grpc::Status close_status = session->Close();
  {
    Pose p;
    while (session->Poll(&p)) store(std::move(p));
  }
  report(true);
  // Close() leaves a failed session kFailed, with its last_error(): a failure
  // after the last frame was sent (e.g. the server expired the session while
  // lifting it) is caught here.
  if (failed || session->state() == SessionState::kFailed) {
    return Error("session failed: " + StatusText(session->last_error()));
  }
  if (!close_status.ok()) {
    std::fprintf(stderr, "handlift-client: warning: close: %s\n", StatusText(close_status).c_str());
  }

  // Output, and what was not lifted.
  std::vector<JointFrame> out;
  out.reserve(frames.size());
  int lift_failed = 0, unanswered = 0;
  for (size_t i = 0; i < frames.size(); ++i) {
    if (!poses[i]) {
      ++unanswered;
      score.NotLifted(frames[i].frame);
      continue;
    }
    const Pose& p = *poses[i];
    if (!p.ok()) {
      if (lift_failed < kMaxReported) {
        std::fprintf(stderr, "%s:%d: frame %lld: cannot lift: %s\n", input.c_str(), frames[i].line,
                     static_cast<long long>(frames[i].frame), p.status_message.c_str());
      }
      ++lift_failed;
      score.NotLifted(frames[i].frame);
      continue;
    }
    JointFrame jf;
    jf.frame = frames[i].frame;
    jf.line = frames[i].line;
    jf.mask = (1u << kNumJoints) - 1;
    jf.joints_m = p.joints_m;
    out.push_back(jf);
  }
  if (lift_failed > kMaxReported) {
    std::fprintf(stderr, "... and %d more frames could not be lifted\n",
                 lift_failed - kMaxReported);
  }
  const SessionStats st = session->GetStats();
  const RttStats rtt = session->GetRttStats();
  std::fprintf(stderr,
               "handlift-client: %zu/%zu frames lifted, %d failed, %d unanswered (dropped: local "
               "%llu, server %llu); reconnects %llu; %s over %llu poses\n",
               out.size(), frames.size(), lift_failed, unanswered,
               static_cast<unsigned long long>(st.frames_dropped_local),
               static_cast<unsigned long long>(st.server_frames_dropped),
               static_cast<unsigned long long>(st.reconnects), RttLine(rtt).c_str(),
               static_cast<unsigned long long>(rtt.samples));
  if (have_last) {
    std::fprintf(stderr, "handlift-client: final profile %s (generation %u), %s\n",
                 SourceName(last.profile_source), last.profile_generation,
                 CalibrationName(last.calibration_state));
  }
  if (!truth.empty()) {
    std::fprintf(stderr,
                 "handlift-client: accuracy vs %s: AUC(20-50 mm) aligned %.4f, unaligned %.4f; "
                 "mean error aligned %.2f mm, unaligned %.2f mm (%d lifted, %d without pose)\n",
                 flags->Get("truth").c_str(), accuracy.Auc(true), accuracy.Auc(false),
                 accuracy.MeanErrorMm(true), accuracy.MeanErrorMm(false), accuracy.lifted(),
                 accuracy.missing());
  }
  if (strict && (lift_failed > 0 || unanswered > 0)) {
    return Error(std::to_string(lift_failed + unanswered) + " of " + std::to_string(frames.size()) +
                 " frames not lifted (--strict); nothing written");
  }
  if (grpc::Status s = WriteFile(output, FormatJoints3DCsv(out)); !s.ok()) {
    return Error(s.error_message());
  }
  return kExitOk;
}

}  // namespace
}  // namespace handlift::client::tool

int main(int argc, char** argv) { return handlift::client::tool::Run(argc, argv); }
