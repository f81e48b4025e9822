// handlift-server: the lifting service. Flags and environment: --help.
// SIGTERM or SIGINT drains gracefully within --drain-timeout.
#include <signal.h>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "server/config.h"
#include "server/log.h"
#include "server/server.h"

int main(int argc, char** argv) {
  using handlift::server::HandliftServer;
  using handlift::server::Log;
  using handlift::server::LogLevel;
  using handlift::server::ParseConfig;
  using handlift::server::UsageText;
  std::vector<std::string> args(argv + 1, argv + argc);
  auto config = ParseConfig(args, [](const char* name) { return std::getenv(name); });
  if (!config.ok()) {
    std::fprintf(stderr, "handlift-server: %s\n", std::string(config.status().message()).c_str());
    return 2;
  }
  if (config->help) {
    std::fputs(UsageText().c_str(), stdout);
    return 0;
  }
  absl::SetMutexDeadlockDetectionMode(config->mutex_deadlock_detection
                                          ? absl::OnDeadlockCycle::kAbort
                                          : absl::OnDeadlockCycle::kIgnore);
  // Block the signals in every thread (the pools and gRPC inherit the mask)
  // and take them synchronously below.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  auto server = HandliftServer::Start(config->options);
  if (!server.ok()) {
    Log(LogLevel::kError, "server_start_failed", {{"error", server.status().ToString()}});
    return 1;
  }
  // Tools that spawn the server (tests, loadgen) read the bound port here.
  std::printf("listening on 127.0.0.1:%d metrics %d\n", (*server)->port(),
              (*server)->metrics_port());
  std::fflush(stdout);

  int sig = 0;
  sigwait(&signals, &sig);
  Log(LogLevel::kInfo, "signal", {{"signal", sig == SIGTERM ? "SIGTERM" : "SIGINT"}});
  (*server)->Shutdown(config->options.drain_timeout);
  return 0;
}
