#include "client_test_util.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <map>

#include "spawn_process.h"
#include "tool_files.h"

namespace handlift::client::testing {
namespace {

using Clock = std::chrono::steady_clock;

// Waits for `pid` until `deadline`; true (and *status) if it exited.
bool WaitUntil(pid_t pid, Clock::time_point deadline, int* status) {
  while (true) {
    const pid_t r = waitpid(pid, status, WNOHANG);
    if (r == pid) return true;
    if (r < 0 && errno != EINTR) return true;  // not our child any more
    if (Clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

}  // namespace

std::string ServerBinary() {
#ifdef HANDLIFT_SERVER_BINARY
  return HANDLIFT_SERVER_BINARY;
#else
  return "";
#endif
}
std::string ClientToolBinary() {
#ifdef HANDLIFT_CLIENT_BINARY
  return HANDLIFT_CLIENT_BINARY;
#else
  return "";
#endif
}
std::string CliBinary() {
#ifdef HANDLIFT_CLI_BINARY
  return HANDLIFT_CLI_BINARY;
#else
  return "";
#endif
}

bool Executable(const std::string& path) {
  return !path.empty() && access(path.c_str(), X_OK) == 0;
}

std::string DataPath(const std::string& name) {
  return std::string(HANDLIFT_SOURCE_DIR) + "/tests/client/data/" + name;
}

Fixture LoadFixture() {
  Fixture f;
  std::vector<tool::KeypointFrame> frames;
  grpc::Status s = tool::ReadKeypoints2DCsv(DataPath("keypoints2d.csv"), true, &frames);
  if (!s.ok()) std::abort();
  s = tool::ReadCameraJson(DataPath("camera.json"), &f.camera);
  if (!s.ok()) std::abort();
  v1::Profile profile;
  s = tool::ReadProfileJson(DataPath("profile.json"), &profile);
  if (!s.ok()) std::abort();
  f.profile_pb = profile.SerializeAsString();
  for (size_t i = 0; i < frames.size(); ++i) {
    Frame fr;
    fr.capture_time_ns = static_cast<int64_t>(i) * 16'666'667;
    fr.keypoints = frames[i].keypoints;
    f.frames.push_back(std::move(fr));
  }
  return f;
}

std::unique_ptr<SpawnedServer> SpawnedServer::Start(const std::vector<std::string>& extra_args,
                                                    std::string* error) {
  const std::string bin = ServerBinary();
  if (!Executable(bin)) {
    *error = "handlift-server is not built (" + bin + ")";
    return nullptr;
  }
  int out[2];
  if (pipe(out) != 0) {
    *error = std::string("pipe: ") + std::strerror(errno);
    return nullptr;
  }
  std::vector<std::string> args = {bin, "--listen=127.0.0.1:0",
                                   "--metrics-listen=", "--store=memory", "--log-level=warn"};
  args.insert(args.end(), extra_args.begin(), extra_args.end());
  const pid_t pid = SpawnProcess(args, out[1], -1);
  close(out[1]);
  if (pid < 0) {
    close(out[0]);
    *error = "cannot start " + bin;
    return nullptr;
  }
  auto server = std::unique_ptr<SpawnedServer>(new SpawnedServer());
  server->pid_ = pid;
  // "listening on 127.0.0.1:PORT metrics M" (server/main.cc), within 30 s.
  std::string text;
  const auto deadline = Clock::now() + std::chrono::seconds(30);
  while (text.find('\n') == std::string::npos && Clock::now() < deadline) {
    pollfd p{out[0], POLLIN, 0};
    if (poll(&p, 1, 100) <= 0) continue;
    char buf[256];
    const ssize_t n = read(out[0], buf, sizeof(buf));
    if (n <= 0) break;
    text.append(buf, static_cast<size_t>(n));
  }
  // The read end stays open while the server runs: a later write to its
  // stdout must not kill it with SIGPIPE.
  server->stdout_fd_ = out[0];
  const size_t at = text.find("listening on 127.0.0.1:");
  if (at == std::string::npos) {
    *error = "handlift-server did not report its port; it printed: '" + text + "'";
    return nullptr;  // the destructor kills it
  }
  server->port_ = std::atoi(text.c_str() + at + std::strlen("listening on 127.0.0.1:"));
  return server;
}

SpawnedServer::~SpawnedServer() {
  if (pid_ > 0) Stop(false);
  if (stdout_fd_ >= 0) close(stdout_fd_);
}

int SpawnedServer::Stop(bool graceful) {
  if (pid_ <= 0) return -1;
  int status = 0;
  kill(pid_, graceful ? SIGTERM : SIGKILL);
  if (!WaitUntil(pid_, Clock::now() + std::chrono::seconds(20), &status)) {
    kill(pid_, SIGKILL);
    WaitUntil(pid_, Clock::now() + std::chrono::seconds(5), &status);
    status = -1;
  }
  pid_ = -1;
  return status;
}

namespace {

// A listening socket on 127.0.0.1:port (0 = any); -1 on failure.
int Listen(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  int one = 1;
  setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = htons(static_cast<uint16_t>(port));
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 || listen(fd, 16) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

}  // namespace

Proxy::Proxy(int backend_port) : backend_(backend_port) {
  listen_fd_ = Listen(0);
  if (listen_fd_ < 0) std::abort();
  sockaddr_in addr{};
  socklen_t len = sizeof(addr);
  getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  port_ = ntohs(addr.sin_port);
  acceptor_ = std::thread([this] { AcceptLoop(); });
}

Proxy::~Proxy() {
  stop_.store(true);
  acceptor_.join();
  std::lock_guard<std::mutex> lock(mu_);
  for (std::thread& t : pumps_) t.join();
  if (listen_fd_ >= 0) close(listen_fd_);
}

void Proxy::AcceptLoop() {
  while (!stop_.load()) {
    // No backend: stop listening, so that connects are refused as by a host
    // whose server is down (accepting and closing would look like a broken
    // load balancer instead).
    const int backend_port = backend_.load();
    if (backend_port == 0 && listen_fd_ >= 0) {
      close(listen_fd_);
      listen_fd_ = -1;
    } else if (backend_port != 0 && listen_fd_ < 0) {
      listen_fd_ = Listen(port_);  // SO_REUSEADDR: the same port again
    }
    if (listen_fd_ < 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
      continue;
    }
    pollfd p{listen_fd_, POLLIN, 0};
    if (poll(&p, 1, 20) <= 0) continue;
    const int client = accept(listen_fd_, nullptr, nullptr);
    if (client < 0) continue;
    accepted_.fetch_add(1);
    const int server = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = htons(static_cast<uint16_t>(backend_port));
    if (connect(server, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
      close(server);
      close(client);
      continue;
    }
    const int generation = generation_.load();
    std::lock_guard<std::mutex> lock(mu_);
    pumps_.emplace_back([this, client, server, generation] { Pump(client, server, generation); });
  }
}

void Proxy::Pump(int a, int b, int generation) {
  char buf[16384];
  bool open = true;
  while (open && !stop_.load() && generation_.load() == generation) {
    pollfd p[2] = {{a, POLLIN, 0}, {b, POLLIN, 0}};
    if (poll(p, 2, 20) <= 0) continue;
    for (int i = 0; i < 2 && open; ++i) {
      if (!(p[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      const int from = i == 0 ? a : b, to = i == 0 ? b : a;
      const ssize_t n = read(from, buf, sizeof(buf));
      if (n <= 0) {
        open = false;
        break;
      }
      for (ssize_t done = 0; done < n;) {
        const ssize_t w = send(to, buf + done, static_cast<size_t>(n - done), MSG_NOSIGNAL);
        if (w <= 0) {
          open = false;
          break;
        }
        done += w;
      }
    }
  }
  // A reset rather than a polite FIN: like a dropped Wi-Fi link, the peers
  // learn only that the connection is gone.
  for (int fd : {a, b}) {
    linger l{1, 0};
    setsockopt(fd, SOL_SOCKET, SO_LINGER, &l, sizeof(l));
    close(fd);
  }
}

int RunCommand(const std::vector<std::string>& argv_in, std::chrono::seconds timeout,
               std::string* output) {
  int out[2];
  if (pipe(out) != 0) return -1;
  const pid_t pid = SpawnProcess(argv_in, out[1], out[1]);
  close(out[1]);
  if (pid < 0) {
    close(out[0]);
    return -1;
  }
  output->clear();
  const auto deadline = Clock::now() + timeout;
  while (Clock::now() < deadline) {
    pollfd p{out[0], POLLIN, 0};
    if (poll(&p, 1, 100) <= 0) continue;
    char buf[4096];
    const ssize_t n = read(out[0], buf, sizeof(buf));
    if (n <= 0) break;
    output->append(buf, static_cast<size_t>(n));
  }
  close(out[0]);
  int status = 0;
  if (!WaitUntil(pid, deadline, &status)) {
    kill(pid, SIGKILL);
    WaitUntil(pid, Clock::now() + std::chrono::seconds(5), &status);
    return -1;
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace handlift::client::testing
