// handlift-client end to end: with the same profile its output equals
// `handlift lift --sequence --defer-periodic-search`'s (the server's default), in
// lock step and at 60 Hz; --truth prints
// the accuracy; --health; usage and input errors. Runs the built binaries
// against a spawned server; skipped when one of them is not built.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>

#include "client_test_util.h"
#include "scoped_temp_dir.h"
#include "tool_files.h"

namespace handlift::client {
namespace {

using ::testing::HasSubstr;
using namespace std::chrono_literals;
using testing::CliBinary;
using testing::ClientToolBinary;
using testing::DataPath;
using testing::RunCommand;
using testing::SpawnedServer;

// The equality tolerance. Both sides run the same deterministic lift
// (core's SequenceLifter, default LiftOptions, the same profile and
// camera) on the same doubles: the tool's CSV reader is bit-identical to
// handlift_io's (tool_files_test), profiles and keypoints cross the wire as
// exact doubles, and the metres come back exactly. So the written millimetres
// should match to the last printed digit. The tolerance allows one unit of
// that digit (1e-4 mm = 0.1 um) for a value within an ulp of a rounding tie,
// and nothing else: any real difference in the lift (a dropped frame that
// changes the warm start, another profile, another option) moves joints by
// micrometres to millimetres and fails.
constexpr double kToleranceMm = 1.0001e-4;

std::string Slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

class ClientToolTest : public ::testing::Test {
 protected:
  void SetUp() override {
    for (const std::string& bin : {testing::ServerBinary(), ClientToolBinary(), CliBinary()}) {
      if (!testing::Executable(bin)) GTEST_SKIP() << "binary not built: '" << bin << "'";
    }
    std::string error;
    server_ = SpawnedServer::Start({}, &error);
    ASSERT_NE(server_, nullptr) << error;
  }

  int Client(std::vector<std::string> args, std::string* out) {
    args.insert(args.begin(), {ClientToolBinary(), "--target", server_->target()});
    return RunCommand(args, 120s, out);
  }

  // Parses a 3D CSV written by either tool.
  std::vector<tool::JointFrame> Read3D(const std::string& path) {
    std::vector<tool::JointFrame> frames;
    grpc::Status s = tool::ReadJoints3DCsv(path, true, &frames);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return frames;
  }

  void ExpectSameLift(const std::string& a_path, const std::string& b_path) {
    const std::vector<tool::JointFrame> a = Read3D(a_path), b = Read3D(b_path);
    ASSERT_EQ(a.size(), b.size());
    ASSERT_FALSE(a.empty());
    double worst = 0;
    for (size_t i = 0; i < a.size(); ++i) {
      ASSERT_EQ(a[i].frame, b[i].frame);
      for (int j = 0; j < 21; ++j) {
        worst = std::max({worst, std::abs(a[i].joints_m[j].x - b[i].joints_m[j].x),
                          std::abs(a[i].joints_m[j].y - b[i].joints_m[j].y),
                          std::abs(a[i].joints_m[j].z - b[i].joints_m[j].z)});
      }
    }
    EXPECT_LE(worst * 1000.0, kToleranceMm) << "largest joint difference " << worst * 1000 << " mm";
    // The usual case: the very same bytes.
    if (Slurp(a_path) != Slurp(b_path)) {
      std::printf("note: the outputs differ in the last printed digit somewhere (%.6f mm)\n",
                  worst * 1000);
    }
  }

  std::unique_ptr<SpawnedServer> server_;
  const ScopedTempDir tmp_{"handlift_client_test"};
  const std::string dir_ = tmp_.path();
};

TEST_F(ClientToolTest, OutputEqualsHandliftLiftSequenceInLockStepAndAt60Hz) {
  const std::string reference = dir_ + "/lift.csv";
  std::string out;
  ASSERT_EQ(RunCommand({CliBinary(), "lift", "--camera", DataPath("camera.json"), "--input",
                        DataPath("keypoints2d.csv"), "--output", reference, "--hand", "right",
                        "--profile", DataPath("profile.json"), "--sequence",
                        // As the server lifts a stream by default.
                        "--defer-periodic-search"},
                       120s, &out),
            0)
      << out;

  for (const char* rate : {"0", "60"}) {
    SCOPED_TRACE(std::string("--rate ") + rate);
    const std::string streamed = dir_ + "/client_" + rate + ".csv";
    ASSERT_EQ(
        Client({"--camera", DataPath("camera.json"), "--input", DataPath("keypoints2d.csv"),
                "--output", streamed, "--hand", "right", "--profile", DataPath("profile.json"),
                "--rate", rate, "--truth", DataPath("joints3d.csv")},
               &out),
        0)
        << out;
    // Every frame lifted, none dropped (a drop would change the warm start).
    EXPECT_THAT(out, HasSubstr("90/90 frames lifted, 0 failed, 0 unanswered (dropped: local 0, "
                               "server 0)"));
    EXPECT_THAT(out, HasSubstr("final profile explicit (generation 0), TRACKING"));
    std::smatch m;
    ASSERT_TRUE(std::regex_search(out, m, std::regex("AUC\\(20-50 mm\\) aligned ([0-9.]+)")))
        << out;
    // The fixture's true profile and 1 px noise: a good lift.
    EXPECT_GT(std::stod(m[1]), 0.9);
    ASSERT_TRUE(
        std::regex_search(out, m, std::regex("RTT p50 ([0-9.]+) p90 [0-9.]+ p99 ([0-9.]+)")));
    EXPECT_GT(std::stod(m[1]), 0.0);
    EXPECT_GE(std::stod(m[2]), std::stod(m[1]));
    ExpectSameLift(reference, streamed);
  }
}

// The session fails after the last frame was sent (the server expires it
// while the frame is being lifted): the tool must say so and exit 1, not
// write a partial output and exit 0.
TEST_F(ClientToolTest, ASessionThatFailsAfterTheLastFrameExitsOne) {
  std::string error;
  std::unique_ptr<SpawnedServer> expiring =
      SpawnedServer::Start({"--idle-timeout=300ms", "--test-lift-delay=3s"}, &error);
  ASSERT_NE(expiring, nullptr) << error;
  const std::string input = dir_ + "/one_frame.csv", output = dir_ + "/out.csv";
  {
    std::istringstream all(Slurp(DataPath("keypoints2d.csv")));
    std::ofstream f(input);
    std::string line;
    for (int i = 0; i < 22 && std::getline(all, line); ++i) f << line << "\n";  // header + frame 0
  }
  for (const char* rate : {"60", "0"}) {
    SCOPED_TRACE(std::string("--rate ") + rate);
    std::remove(output.c_str());
    std::string out;
    EXPECT_EQ(RunCommand({ClientToolBinary(), "--target", expiring->target(), "--camera",
                          DataPath("camera.json"), "--input", input, "--output", output, "--hand",
                          "right", "--profile", DataPath("profile.json"), "--rate", rate},
                         60s, &out),
              1)
        << out;
    EXPECT_THAT(out, HasSubstr("session failed: ABORTED"));
    EXPECT_THAT(out, HasSubstr("expired"));
    EXPECT_FALSE(std::ifstream(output).good()) << "an output was written";
  }
}

TEST_F(ClientToolTest, HealthProbe) {
  std::string out;
  EXPECT_EQ(Client({"--health"}, &out), 0) << out;
  EXPECT_THAT(out, HasSubstr("SERVING"));
  // Nothing listens on port 1.
  EXPECT_EQ(
      RunCommand({ClientToolBinary(), "--health", "--target", "127.0.0.1:1", "--timeout-ms", "300"},
                 30s, &out),
      1);
  EXPECT_THAT(out, HasSubstr("UNAVAILABLE"));
}

TEST_F(ClientToolTest, UsageAndInputErrors) {
  std::string out;
  EXPECT_EQ(Client({"--camera", DataPath("camera.json")}, &out), 2);
  EXPECT_THAT(out, HasSubstr("--input is required"));
  EXPECT_EQ(Client({"--bogus"}, &out), 2);
  EXPECT_THAT(out, HasSubstr("unknown flag --bogus"));
  const std::vector<std::string> base = {"--camera", DataPath("camera.json"),
                                         "--input",  DataPath("keypoints2d.csv"),
                                         "--output", dir_ + "/x.csv"};
  auto with = [&](std::vector<std::string> extra) {
    std::vector<std::string> a = base;
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  };
  EXPECT_EQ(Client(with({"--hand", "up"}), &out), 2);
  EXPECT_THAT(out, HasSubstr("--hand must be right or left"));
  EXPECT_EQ(Client(with({"--hand", "right", "--rate", "-3"}), &out), 2);
  EXPECT_THAT(out, HasSubstr("--rate"));
  // The profile is a right hand.
  EXPECT_EQ(Client(with({"--hand", "left", "--profile", DataPath("profile.json")}), &out), 1);
  EXPECT_THAT(out, HasSubstr("handedness does not match --hand left"));

  const std::string broken = dir_ + "/broken.csv";
  std::ofstream(broken) << "frame,joint,u_px,v_px\n0,0,1,2\n0,99,1,2\n";
  EXPECT_EQ(Client({"--camera", DataPath("camera.json"), "--input", broken, "--output",
                    dir_ + "/x.csv", "--hand", "right"},
                   &out),
            1);
  EXPECT_THAT(out, HasSubstr(broken + ":3: joint '99' is not a MediaPipe joint"));
}

}  // namespace
}  // namespace handlift::client
