// The C ABI's error paths: every bad argument gets a status and a message
// naming it, and nothing crashes. (Calls against a real server are in
// client_integration_test.cc.)
#include "handlift/client/handlift_client_c.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <new>
#include <string>
#include <thread>

// While set on a thread, every allocation there fails: the C ABI's
// out-of-memory path must then report without allocating (a second
// bad_alloc from its handler would escape into C). Not under ASan, which
// has its own operator new and would see malloc'd memory reach its delete.
namespace {
thread_local bool fail_allocations = false;
}  // namespace

#if defined(__SANITIZE_ADDRESS__)
#define HANDLIFT_TEST_FAILING_NEW 0
#else
#define HANDLIFT_TEST_FAILING_NEW 1
// (libstdc++'s operator delete is free(), so it is kept.)
void* operator new(std::size_t n) {
  if (fail_allocations) throw std::bad_alloc();
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
#endif

namespace {

using ::testing::HasSubstr;

// A loopback port with nothing listening (bound, then closed).
int DeadPort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr));
  socklen_t len = sizeof(addr);
  getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  close(fd);
  return ntohs(addr.sin_port);
}

TEST(CApiTest, VersionAndStatusNames) {
  EXPECT_EQ(hl_abi_version(), static_cast<uint32_t>(HL_ABI_VERSION));
  EXPECT_STREQ(hl_status_name(HL_OK), "OK");
  EXPECT_STREQ(hl_status_name(HL_INVALID_ARGUMENT), "INVALID_ARGUMENT");
  EXPECT_STREQ(hl_status_name(HL_UNAVAILABLE), "UNAVAILABLE");
  EXPECT_STREQ(hl_status_name(HL_UNAUTHENTICATED), "UNAUTHENTICATED");
  EXPECT_STREQ(hl_status_name(-1), "UNKNOWN_STATUS");
  EXPECT_STREQ(hl_status_name(17), "UNKNOWN_STATUS");
}

TEST(CApiTest, InitFillsDefaultsAndSize) {
  hl_client_options o;
  hl_client_options_init(&o);
  EXPECT_EQ(o.struct_size, sizeof(hl_client_options));
  EXPECT_EQ(o.use_tls, 0);
  EXPECT_EQ(o.rpc_timeout_ms, 5000);
  EXPECT_EQ(o.reconnect_initial_ms, 50);
  hl_session_config c;
  hl_session_config_init(&c);
  EXPECT_EQ(c.struct_size, sizeof(hl_session_config));
  EXPECT_EQ(c.hand, HL_HAND_RIGHT);
  EXPECT_EQ(c.calibration_mode, HL_CALIBRATION_AUTO);
  EXPECT_EQ(c.poll_queue_capacity, 256u);
  hl_client_options_init(nullptr);  // tolerated
  hl_session_config_init(nullptr);
}

TEST(CApiTest, ConnectRejectsBadArguments) {
  hl_client* client = reinterpret_cast<hl_client*>(0x1);
  hl_client_options o;
  hl_client_options_init(&o);

  EXPECT_EQ(hl_client_connect(&o, nullptr), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("out is NULL"));

  EXPECT_EQ(hl_client_connect(nullptr, &client), HL_INVALID_ARGUMENT);
  EXPECT_EQ(client, nullptr);  // always reset on error
  EXPECT_THAT(hl_last_error(), HasSubstr("options is NULL"));

  EXPECT_EQ(hl_client_connect(&o, &client), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("target is required"));

  o.target = "127.0.0.1:1";
  o.struct_size = sizeof(hl_client_options) - 8;  // an older/newer header
  EXPECT_EQ(hl_client_connect(&o, &client), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("struct_size"));

  hl_client_options_init(&o);
  o.target = "127.0.0.1:1";
  o.reconnect_jitter = 1.5;
  EXPECT_EQ(hl_client_connect(&o, &client), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("jitter"));

  hl_client_options_init(&o);
  o.target = "127.0.0.1:1";
  o.rpc_timeout_ms = 0;
  EXPECT_EQ(hl_client_connect(&o, &client), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("rpc_timeout"));
}

TEST(CApiTest, ConnectToNothingIsUnavailableAndNamesTheTarget) {
  const std::string target = "127.0.0.1:" + std::to_string(DeadPort());
  hl_client_options o;
  hl_client_options_init(&o);
  o.target = target.c_str();
  o.connect_timeout_ms = 300;
  hl_client* client = nullptr;
  EXPECT_EQ(hl_client_connect(&o, &client), HL_UNAVAILABLE);
  EXPECT_EQ(client, nullptr);
  EXPECT_THAT(hl_last_error(), HasSubstr(target));
}

TEST(CApiTest, LastErrorIsPerThread) {
  hl_client* client = nullptr;
  EXPECT_EQ(hl_client_connect(nullptr, &client), HL_INVALID_ARGUMENT);
  std::string other;
  std::thread t([&] { other = hl_last_error(); });
  t.join();
  EXPECT_EQ(other, "");
  EXPECT_THAT(hl_last_error(), HasSubstr("options is NULL"));
}

TEST(CApiTest, OutOfMemoryIsReportedWithoutAllocating) {
  if (!HANDLIFT_TEST_FAILING_NEW) GTEST_SKIP() << "operator new is ASan's";
  hl_client_options o;
  hl_client_options_init(&o);
  // Longer than std::string's inline buffer: copying it allocates.
  o.target = "a-target-name-too-long-to-be-stored-inline.example:50051";
  hl_client* client = reinterpret_cast<hl_client*>(0x1);
  hl_status s = HL_OK;
  bool threw = false;
  fail_allocations = true;
  try {
    s = hl_client_connect(&o, &client);
  } catch (...) {
    threw = true;
  }
  fail_allocations = false;
  ASSERT_FALSE(threw) << "an exception escaped the C ABI";
  EXPECT_EQ(s, HL_RESOURCE_EXHAUSTED);
  EXPECT_EQ(client, nullptr);
  EXPECT_STREQ(hl_last_error(), "hl_client_connect: out of memory");
  // The next call's message replaces it.
  EXPECT_EQ(hl_client_connect(nullptr, &client), HL_INVALID_ARGUMENT);
  EXPECT_THAT(hl_last_error(), HasSubstr("options is NULL"));
  // Even the message of a bad argument needs memory: then the report is the
  // out-of-memory one too, and the previous message is gone.
  fail_allocations = true;
  try {
    s = hl_client_connect(nullptr, &client);
  } catch (...) {
    threw = true;
  }
  fail_allocations = false;
  ASSERT_FALSE(threw) << "an exception escaped the C ABI";
  EXPECT_EQ(s, HL_RESOURCE_EXHAUSTED);
  EXPECT_STREQ(hl_last_error(), "hl_client_connect: out of memory");
}

TEST(CApiTest, SessionCallsRejectNullHandles) {
  hl_session_config c;
  hl_session_config_init(&c);
  hl_session* session = reinterpret_cast<hl_session*>(0x1);
  EXPECT_EQ(hl_session_open(nullptr, &c, &session), HL_INVALID_ARGUMENT);
  EXPECT_EQ(session, nullptr);
  EXPECT_THAT(hl_last_error(), HasSubstr("client is NULL"));

  hl_frame frame = {};
  uint64_t seq = 99;
  EXPECT_EQ(hl_session_send(nullptr, &frame, &seq), HL_INVALID_ARGUMENT);
  EXPECT_EQ(seq, 0u);
  hl_pose pose;
  int32_t got = 5;
  EXPECT_EQ(hl_session_poll(nullptr, &pose, &got), HL_INVALID_ARGUMENT);
  EXPECT_EQ(got, 0);
  EXPECT_EQ(hl_session_wait(nullptr, &pose, 10, &got), HL_INVALID_ARGUMENT);
  hl_rtt_stats rtt;
  EXPECT_EQ(hl_session_get_rtt_stats(nullptr, &rtt), HL_INVALID_ARGUMENT);
  hl_session_stats stats;
  EXPECT_EQ(hl_session_get_stats(nullptr, &stats), HL_INVALID_ARGUMENT);
  char id[64];
  EXPECT_EQ(hl_session_id(nullptr, id, sizeof(id)), HL_INVALID_ARGUMENT);
  EXPECT_EQ(hl_session_close(nullptr), HL_INVALID_ARGUMENT);
  int32_t serving = 0;
  EXPECT_EQ(hl_client_check_health(nullptr, &serving), HL_INVALID_ARGUMENT);
  hl_session_destroy(nullptr);  // tolerated
  hl_client_destroy(nullptr);
}

}  // namespace
