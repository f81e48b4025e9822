// Helpers for the client's integration tests: a spawned handlift-server
// on 127.0.0.1 (ephemeral port), a TCP proxy that can cut every connection
// (to break streams without stopping the server), the test fixture files and
// a child-process runner for the tools.
#ifndef HANDLIFT_TESTS_CLIENT_CLIENT_TEST_UTIL_H_
#define HANDLIFT_TESTS_CLIENT_CLIENT_TEST_UTIL_H_

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "handlift/client/client.h"

namespace handlift::client::testing {

// Where the built binaries are ("" when that target is not built here).
std::string ServerBinary();
std::string ClientToolBinary();
std::string CliBinary();
bool Executable(const std::string& path);

// tests/client/data: a 90-frame synthetic right hand (handlift synth
// --frames 90 --seed 11 --sigma 1): keypoints2d.csv, joints3d.csv,
// camera.json, profile.json.
std::string DataPath(const std::string& name);

// Loads the fixture as client frames (all 21 joints) and its camera.
struct Fixture {
  CameraIntrinsics camera;
  std::vector<Frame> frames;
  std::string profile_pb;  // serialized handlift.v1.Profile of profile.json
};
Fixture LoadFixture();

// A handlift-server child process: --listen 127.0.0.1:0, --store memory,
// no /metrics, plus `extra_args`. Killed (SIGKILL) by the destructor if
// still running.
class SpawnedServer {
 public:
  static std::unique_ptr<SpawnedServer> Start(const std::vector<std::string>& extra_args,
                                              std::string* error);
  ~SpawnedServer();
  int port() const { return port_; }
  pid_t pid() const { return pid_; }  // for the load generator's --server-pid
  std::string target() const { return "127.0.0.1:" + std::to_string(port_); }
  // SIGTERM (graceful) or SIGKILL; waits for the exit (bounded). Returns the
  // exit status as waitpid gives it, or -1 if it had to be killed.
  int Stop(bool graceful);

 private:
  pid_t pid_ = -1;
  int port_ = 0;
  int stdout_fd_ = -1;
};

// A TCP forwarder 127.0.0.1:port() -> 127.0.0.1:backend.
class Proxy {
 public:
  explicit Proxy(int backend_port);
  ~Proxy();
  int port() const { return port_; }
  // New connections go to this port; 0 = refuse them (the proxy stops
  // listening until a backend is set again).
  void SetBackend(int port) { backend_.store(port); }
  // Cuts every open connection (both sides see a reset/EOF).
  void KillConnections() { generation_.fetch_add(1); }
  int connections_accepted() const { return accepted_.load(); }

 private:
  void AcceptLoop();
  void Pump(int a, int b, int generation);

  int listen_fd_ = -1;
  int port_ = 0;
  std::atomic<int> backend_;
  std::atomic<int> generation_{0};
  std::atomic<int> accepted_{0};
  std::atomic<bool> stop_{false};
  std::thread acceptor_;
  std::mutex mu_;
  std::vector<std::thread> pumps_;
};

// Runs `argv` (argv[0] a path), waits at most `timeout`; returns the exit
// code (-1 on timeout or signal). Captures stdout and stderr together.
int RunCommand(const std::vector<std::string>& argv, std::chrono::seconds timeout,
               std::string* output);

}  // namespace handlift::client::testing

#endif  // HANDLIFT_TESTS_CLIENT_CLIENT_TEST_UTIL_H_
