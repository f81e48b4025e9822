#include "server/config.h"

#include <limits>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "absl/time/time.h"

namespace handlift::server {
namespace {

enum class Kind { kString, kInt, kDuration, kBool, kLogLevel };

struct Flag {
  const char* name;
  Kind kind;
  const char* help;
  void* target;
};

std::vector<Flag> Flags(ParsedConfig* c) {
  ServerOptions* o = &c->options;
  return {
      {"listen", Kind::kString, "gRPC address host:port (port 0 = any)", &o->listen},
      {"metrics-listen", Kind::kString, "Prometheus /metrics address; '' = off",
       &o->metrics_listen},
      {"store", Kind::kString, "profile store: memory | sqlite:PATH", &o->store},
      {"max-sessions", Kind::kInt, "sessions held at most (then RESOURCE_EXHAUSTED)",
       &o->max_sessions},
      {"idle-timeout", Kind::kDuration, "close sessions without frames this long (e.g. 60s)",
       &o->idle_timeout},
      {"workers", Kind::kInt, "lift threads (0 = one per core)", &o->workers},
      {"calibration-workers", Kind::kInt, "low-priority calibration threads",
       &o->calibration_workers},
      {"calibration-nice", Kind::kInt,
       "nice increment of the calibration threads (0..19): how far solves yield to lifts",
       &o->calibration_nice},
      {"calibration-idle", Kind::kBool,
       "run the calibration threads under SCHED_IDLE: solves use only CPU no frame wants (frames' "
       "tail unaffected; on a saturated machine calibrations wait)",
       &o->calibration_idle},
      {"calibration-idle-promote-after", Kind::kDuration,
       "with --calibration-idle: a solve still running this long (a machine too busy to leave "
       "it any CPU) continues at the --calibration-nice priority",
       &o->calibration_idle_promote_after},
      {"control-workers", Kind::kInt, "threads for unary RPCs", &o->control_workers},
      {"calibration-frames", Kind::kInt, "default calibration window in frames (~2 s at 60 Hz)",
       &o->calibration_frames},
      {"max-message-bytes", Kind::kInt, "largest request message accepted", &o->max_message_bytes},
      {"max-write-queue", Kind::kInt, "replies queued per stream before the oldest are dropped",
       &o->max_write_queue},
      {"keepalive-time", Kind::kDuration, "ping idle connections this often to find dead ones",
       &o->keepalive_time},
      {"drain-timeout", Kind::kDuration, "graceful shutdown deadline on SIGTERM (e.g. 10s)",
       &o->drain_timeout},
      {"close-calibration-wait", Kind::kDuration,
       "CloseSession waits at most this long for a calibration whose window had closed to be "
       "solved and stored (it then finishes in the background)",
       &o->close_calibration_wait},
      {"track", Kind::kBool,
       "lift a stream's frames by tracking the previous pose, searching only when it does not "
       "fit",
       &o->lift_options.track},
      {"track-search-every", Kind::kInt,
       "search (not track) at least every this many frames (0 = no limit)",
       &o->lift_options.track_search_every},
      {"defer-periodic-search", Kind::kBool,
       "answer a frame due for the periodic search (--track-search-every) by tracking, and run "
       "its search after the reply, at nice 19; later frames are lifted as without",
       &o->lift_options.defer_periodic_search},
      {"track-palm-flip", Kind::kBool,
       "tracked frames also test the palm's mirror pose, so kPalmFlipAmbiguous is set on them "
       "as on searched ones (about twice the lift's CPU)",
       &o->lift_options.track_tests_palm_flip},
      {"lift-inline", Kind::kBool,
       "lift a frame on the gRPC thread that read it when its session has none in flight "
       "(false: every frame goes through the lift pool)",
       &o->lift_inline},
      {"echo", Kind::kBool, "answer frames without lifting (latency baseline)", &o->echo},
      {"log-level", Kind::kLogLevel, "debug | info | warn | error | off", &o->log_level},
      {"test-lift-delay", Kind::kDuration, "TESTS ONLY: sleep this long before every lift",
       &o->test_lift_delay},
      {"mutex-deadlock-detection", Kind::kBool,
       "check every mutex acquisition (abseil's and gRPC's) for lock-order cycles; a debugging "
       "aid that takes a global lock per acquisition",
       &c->mutex_deadlock_detection},
  };
}

absl::Status SetFlag(const Flag& f, absl::string_view value, absl::string_view source) {
  auto bad = [&](absl::string_view why) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": '", value, "' ", why));
  };
  switch (f.kind) {
    case Kind::kString:
      *static_cast<std::string*>(f.target) = std::string(value);
      return absl::OkStatus();
    case Kind::kInt: {
      int v;
      if (!absl::SimpleAtoi(value, &v)) return bad("is not an integer");
      *static_cast<int*>(f.target) = v;
      return absl::OkStatus();
    }
    case Kind::kDuration: {
      absl::Duration d;
      if (!absl::ParseDuration(value, &d)) return bad("is not a duration (e.g. 500ms, 30s, 2m)");
      if (d < absl::ZeroDuration()) return bad("is negative");
      *static_cast<absl::Duration*>(f.target) = d;
      return absl::OkStatus();
    }
    case Kind::kBool: {
      bool b;
      if (!absl::SimpleAtob(value, &b)) return bad("is not a boolean (true/false/1/0)");
      *static_cast<bool*>(f.target) = b;
      return absl::OkStatus();
    }
    case Kind::kLogLevel: {
      LogLevel l;
      if (!ParseLogLevel(value, &l)) return bad("is not a log level (debug|info|warn|error|off)");
      *static_cast<LogLevel*>(f.target) = l;
      return absl::OkStatus();
    }
  }
  return absl::InternalError("unknown flag kind");
}

std::string EnvName(const char* flag) {
  return absl::StrCat("HANDLIFT_", absl::AsciiStrToUpper(absl::StrReplaceAll(flag, {{"-", "_"}})));
}

}  // namespace

std::string UsageText() {
  ParsedConfig defaults;
  std::string out =
      "Usage: handlift-server [--flag=value | --flag value]...\n"
      "Serves handlift.v1.HandLift (2D hand keypoints -> 3D poses) over gRPC.\n"
      "Every flag can also be set by its environment variable; flags win.\n\n";
  for (const Flag& f : Flags(&defaults)) {
    absl::StrAppend(&out, "  --", f.name, "  (", EnvName(f.name), ")\n      ", f.help, "\n");
  }
  absl::StrAppend(&out, "  --help\n");
  return out;
}

absl::StatusOr<ParsedConfig> ParseConfig(const std::vector<std::string>& args,
                                         const std::function<const char*(const char*)>& getenv) {
  ParsedConfig config;
  std::vector<Flag> flags = Flags(&config);
  for (const Flag& f : flags) {
    const std::string env = EnvName(f.name);
    if (const char* v = getenv(env.c_str()); v != nullptr) {
      if (auto s = SetFlag(f, v, env); !s.ok()) return s;
    }
  }
  for (size_t i = 0; i < args.size(); ++i) {
    absl::string_view arg = args[i];
    if (arg == "--help" || arg == "-h") {
      config.help = true;
      continue;
    }
    if (!absl::StartsWith(arg, "--")) {
      return absl::InvalidArgumentError(
          absl::StrCat("unexpected argument '", arg, "' (see --help)"));
    }
    arg.remove_prefix(2);
    std::string name(arg), value;
    bool has_value = false;
    if (size_t eq = arg.find('='); eq != absl::string_view::npos) {
      name = std::string(arg.substr(0, eq));
      value = std::string(arg.substr(eq + 1));
      has_value = true;
    }
    const Flag* flag = nullptr;
    for (const Flag& f : flags) {
      if (name == f.name) flag = &f;
    }
    if (flag == nullptr) {
      return absl::InvalidArgumentError(absl::StrCat("unknown flag --", name, " (see --help)"));
    }
    if (!has_value) {
      if (flag->kind == Kind::kBool) {
        value = "true";
      } else if (i + 1 < args.size()) {
        value = args[++i];
      } else {
        return absl::InvalidArgumentError(absl::StrCat("--", name, " needs a value"));
      }
    }
    if (auto s = SetFlag(*flag, value, absl::StrCat("--", name)); !s.ok()) return s;
  }
  return config;
}

}  // namespace handlift::server
