// The handlift binary end to end, on small synthetic data made here.
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "handlift/io/camera_json.h"
#include "handlift/io/csv.h"
#include "handlift/io/file.h"
#include "handlift/io/profile_json.h"
#include "scoped_temp_dir.h"
#include "spawn_process.h"

namespace handlift {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

struct Result {
  int code = -1;
  std::string out, err;
};

std::string Slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

class Cli : public ::testing::Test {
 protected:
  std::string P(const std::string& name) const { return dir_.File(name); }

  // Runs the binary with `args`; captures exit code, stdout and stderr.
  Result Run(const std::vector<std::string>& args) const {
    const std::string out = P("stdout.txt"), err = P("stderr.txt");
    const int o = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    std::vector<std::string> argv = {HANDLIFT_CLI};
    argv.insert(argv.end(), args.begin(), args.end());
    const pid_t pid = o >= 0 && e >= 0 ? SpawnProcess(std::move(argv), o, e) : -1;
    if (o >= 0) ::close(o);
    if (e >= 0) ::close(e);
    Result r;
    int status = 0;
    if (pid < 0 || ::waitpid(pid, &status, 0) != pid) {
      r.code = 127;  // as a shell reports a command it could not run
      r.err = std::string("cannot start ") + HANDLIFT_CLI;
      return r;
    }
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    r.out = Slurp(out);
    r.err = Slurp(err);
    return r;
  }

  // A synthetic sequence in dir_/<name>: joints3d.csv, keypoints2d.csv,
  // camera.json, profile.json.
  void Synth(const std::string& name, int frames, const std::string& hand,
             const std::string& sigma = "0", const std::string& seed = "3") {
    const Result r = Run({"synth", "--output-dir", P(name), "--frames", std::to_string(frames),
                          "--seed", seed, "--hand", hand, "--sigma", sigma});
    ASSERT_EQ(r.code, 0) << r.err;
  }

  ScopedTempDir dir_{"handlift_cli_test"};
};

void ExpectAll21(const std::vector<io::Frame3D>& frames) {
  for (const io::Frame3D& f : frames) EXPECT_EQ(f.keypoints.present, kAllJointsMask) << f.frame;
}

double MeanErrorMm(const std::vector<io::Frame3D>& a, const std::vector<io::Frame3D>& b) {
  double sum = 0;
  int n = 0;
  std::map<int64_t, const io::Frame3D*> by_id;
  for (const io::Frame3D& f : b) by_id[f.frame] = &f;
  for (const io::Frame3D& f : a) {
    auto it = by_id.find(f.frame);
    if (it == by_id.end()) continue;
    for (int j = 0; j < kNumJoints; ++j) {
      sum += 1000 * (f.keypoints.xyz[j] - it->second->keypoints.xyz[j]).norm();
      ++n;
    }
  }
  return n ? sum / n : 1e9;
}

// ---- usage ----

TEST_F(Cli, UsageAndHelp) {
  Result r = Run({});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("usage: handlift <command>"));
  r = Run({"help"});
  EXPECT_EQ(r.code, 0);
  for (const char* c : {"lift", "fit", "calibrate", "synth", "eval", "project"})
    EXPECT_THAT(r.out, HasSubstr(c));
  r = Run({"frobnicate"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("unknown command 'frobnicate'"));
  r = Run({"lift", "--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_THAT(r.out, HasSubstr("usage: handlift lift --camera CAM.json"));
}

TEST_F(Cli, UsageErrorsExitTwoAndSayWhy) {
  struct Case {
    std::vector<std::string> args;
    const char* message;
  };
  const std::vector<Case> cases = {
      {{"lift", "--camera", "c.json", "--input", "i.csv", "--output", "o.csv"},
       "missing required flag --hand"},
      {{"lift", "--camera", "c.json", "--input", "i.csv", "--output", "o.csv", "--hand", "up"},
       "--hand must be right or left, got 'up'"},
      {{"lift", "--bogus"}, "unknown flag --bogus"},
      {{"lift", "--camera", "c", "--input", "i", "--output", "o", "--hand", "left", "--threads",
        "0"},
       "--threads must be in [1, 256], got 0"},
      {{"lift", "--camera", "c", "--input", "i", "--output", "o", "--hand", "left", "--sequence",
        "--threads", "2"},
       "--sequence lifts frames in order"},
      {{"calibrate", "--hand", "left", "--output", "p.json"},
       "give exactly one of --from-3d and --from-2d"},
      {{"calibrate", "--from-2d", "x.csv", "--hand", "left", "--output", "p.json"},
       "missing required flag --camera"},
      {{"calibrate", "--from-3d", "x.csv", "--hand", "left", "--output", "p.json", "--scale-mm",
        "80"},
       "--camera and --scale-mm go with --from-2d only"},
      {{"synth"}, "missing required flag --output-dir"},
      {{"synth", "--output-dir", "d", "--camera", "side"},
       "--camera must be egocentric or frontal, got 'side'"},
      {{"eval", "--dataset", "d", "--joints", "fl12"}, "--joints takes a comma-separated list"},
      {{"eval", "--dataset", "d", "--sigma", "0,x"}, "--sigma must be a comma-separated list"},
      {{"eval", "--dataset", "d", "--profile", "p.json", "--calibrate", "gt"},
       "give --profile or --calibrate, not both"},
      {{"eval", "--dataset", "d", "--method", "magic"},
       "--method must be fast or ceres, got 'magic'"},
      {{"eval", "--dataset", "d", "--no-track"}, "--no-track needs --sequence"},
      {{"lift", "--camera", "c", "--input", "i", "--output", "o", "--hand", "right",
        "--defer-periodic-search"},
       "--defer-periodic-search needs --sequence"},
      {{"eval", "--dataset", "d", "--defer-periodic-search"},
       "--defer-periodic-search needs --sequence, tracking and --method fast"},
      {{"eval", "--dataset", "d", "--sequence", "--no-track", "--defer-periodic-search"},
       "--defer-periodic-search needs --sequence, tracking and --method fast"},
  };
  for (const Case& c : cases) {
    const Result r = Run(c.args);
    EXPECT_EQ(r.code, 2) << c.message << "\n" << r.err;
    EXPECT_THAT(r.err, HasSubstr(c.message));
    EXPECT_THAT(r.err, HasSubstr("usage: handlift"));
  }
}

// ---- synth ----

TEST_F(Cli, SynthWritesTheFourFilesDeterministically) {
  Synth("a", 40, "right", "2");
  Synth("b", 40, "right", "2");
  Synth("c", 40, "right", "0");
  for (const char* f : {"joints3d.csv", "keypoints2d.csv", "camera.json", "profile.json"}) {
    EXPECT_EQ(Slurp(P(std::string("a/") + f)), Slurp(P(std::string("b/") + f))) << f;
  }
  // Noise changes the 2D only.
  EXPECT_EQ(Slurp(P("a/joints3d.csv")), Slurp(P("c/joints3d.csv")));
  EXPECT_NE(Slurp(P("a/keypoints2d.csv")), Slurp(P("c/keypoints2d.csv")));
  absl::StatusOr<std::vector<io::Frame3D>> gt =
      io::ReadJoints3DCsv(P("a/joints3d.csv"), {.required = kAllJointsMask});
  ASSERT_TRUE(gt.ok()) << gt.status();
  EXPECT_EQ(gt->size(), 40u);
  absl::StatusOr<std::vector<io::Frame2D>> kp = io::ReadKeypoints2DCsv(P("c/keypoints2d.csv"));
  ASSERT_TRUE(kp.ok()) << kp.status();
  absl::StatusOr<CameraIntrinsics> cam = io::ReadCameraJson(P("c/camera.json"));
  ASSERT_TRUE(cam.ok()) << cam.status();
  // Noise-free 2D is the projection of the 3D, and the 3D is in front of the camera.
  for (size_t i = 0; i < gt->size(); ++i) {
    for (int j = 0; j < kNumJoints; ++j) {
      EXPECT_GT((*gt)[i].keypoints.xyz[j].z(), 0.05);
      EXPECT_LT(((*kp)[i].keypoints.px[j] - cam->Project((*gt)[i].keypoints.xyz[j])).norm(), 1e-3);
    }
  }
  absl::StatusOr<HandProfile> prof = io::ReadProfileJson(P("a/profile.json"));
  ASSERT_TRUE(prof.ok()) << prof.status();
  EXPECT_EQ(prof->handedness, Handedness::kRight);
}

// ---- project ----

TEST_F(Cli, ProjectEqualsSynthsProjectionsAndAddsSeededNoise) {
  Synth("s", 30, "right", "0");
  Result r = Run({"project", "--camera", P("s/camera.json"), "--input", P("s/joints3d.csv"),
                  "--output", P("p0.csv")});
  ASSERT_EQ(r.code, 0) << r.err;
  absl::StatusOr<std::vector<io::Frame2D>> synth = io::ReadKeypoints2DCsv(P("s/keypoints2d.csv"));
  absl::StatusOr<std::vector<io::Frame2D>> projected = io::ReadKeypoints2DCsv(P("p0.csv"));
  ASSERT_TRUE(synth.ok() && projected.ok());
  ASSERT_EQ(synth->size(), projected->size());
  for (size_t i = 0; i < synth->size(); ++i) {
    ASSERT_EQ((*projected)[i].keypoints.present, kAllJointsMask);
    for (int j = 0; j < kNumJoints; ++j) {
      EXPECT_LT(((*projected)[i].keypoints.px[j] - (*synth)[i].keypoints.px[j]).norm(), 2e-3);
    }
  }
  // sigma 2: seeded (same seed, same file), and the noise has about that size.
  for (const char* out : {"p2a.csv", "p2b.csv"}) {
    r = Run({"project", "--camera", P("s/camera.json"), "--input", P("s/joints3d.csv"),
             "--output", P(out), "--sigma", "2", "--seed", "9"});
    ASSERT_EQ(r.code, 0) << r.err;
  }
  EXPECT_EQ(Slurp(P("p2a.csv")), Slurp(P("p2b.csv")));
  absl::StatusOr<std::vector<io::Frame2D>> noisy = io::ReadKeypoints2DCsv(P("p2a.csv"));
  ASSERT_TRUE(noisy.ok());
  double sum_sq = 0;
  int n = 0;
  for (size_t i = 0; i < noisy->size(); ++i) {
    for (int j = 0; j < kNumJoints; ++j) {
      sum_sq += ((*noisy)[i].keypoints.px[j] - (*projected)[i].keypoints.px[j]).squaredNorm();
      n += 2;
    }
  }
  EXPECT_NEAR(std::sqrt(sum_sq / n), 2.0, 0.2);
}

TEST_F(Cli, ProjectRefusesAJointBehindTheCamera) {
  Synth("s", 3, "right", "0");
  std::string csv = Slurp(P("s/joints3d.csv"));
  std::ofstream(P("behind.csv")) << csv << "3,0,10,10,-5\n";
  const Result r = Run({"project", "--camera", P("s/camera.json"), "--input", P("behind.csv"),
                        "--output", P("o.csv")});
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr("frame 3"));
  EXPECT_THAT(r.err, HasSubstr("behind the camera"));
}

// A joint just in front of the camera (z a denormal) has a projection that
// overflows: refused like one behind it, not written as inf.
TEST_F(Cli, ProjectRefusesAProjectionThatIsNotFinite) {
  Synth("s", 3, "right", "0");
  const std::string csv = Slurp(P("s/joints3d.csv"));
  const int line = 1 + static_cast<int>(std::count(csv.begin(), csv.end(), '\n'));  // the new row
  std::ofstream(P("tiny_z.csv")) << csv << "3,0,1,1,1e-318\n";
  const Result r = Run({"project", "--camera", P("s/camera.json"), "--input", P("tiny_z.csv"),
                        "--output", P("o.csv")});
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_THAT(r.err, HasSubstr(P("tiny_z.csv") + ": frame 3 (from line " + std::to_string(line)));
  EXPECT_THAT(r.err, HasSubstr("not finite"));
  EXPECT_FALSE(std::filesystem::exists(P("o.csv")));
}

// ---- lift ----

TEST_F(Cli, LiftWritesAll21JointsForEveryFrame) {
  Synth("s", 60, "right");
  const Result r =
      Run({"lift", "--camera", P("s/camera.json"), "--input", P("s/keypoints2d.csv"), "--output",
           P("out.csv"), "--hand", "right", "--profile", P("s/profile.json")});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr("60/60 frames lifted, 0 failed"));
  absl::StatusOr<std::vector<io::Frame3D>> out = io::ReadJoints3DCsv(P("out.csv"));
  ASSERT_TRUE(out.ok()) << out.status();
  ASSERT_EQ(out->size(), 60u);
  ExpectAll21(*out);
  // Millimetres in, millimetres out: with the true profile and exact 2D the
  // lift lands on the ground truth (a unit or mirroring slip would be off by
  // metres).
  absl::StatusOr<std::vector<io::Frame3D>> gt = io::ReadJoints3DCsv(P("s/joints3d.csv"));
  ASSERT_TRUE(gt.ok());
  EXPECT_LT(MeanErrorMm(*out, *gt), 5.0);
}

TEST_F(Cli, LiftLeftHandSequenceAndThreadsAgree) {
  Synth("s", 50, "left");
  const std::vector<std::string> base = {
      "lift",   "--camera", P("s/camera.json"), "--input",          P("s/keypoints2d.csv"),
      "--hand", "left",     "--profile",        P("s/profile.json")};
  auto with = [&](std::vector<std::string> extra) {
    std::vector<std::string> a = base;
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  };
  Result r = Run(with({"--output", P("t1.csv")}));
  ASSERT_EQ(r.code, 0) << r.err;
  r = Run(with({"--output", P("t3.csv"), "--threads", "3"}));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr("on 3 threads"));
  EXPECT_EQ(Slurp(P("t1.csv")), Slurp(P("t3.csv")));  // per-frame lifts do not depend on order
  r = Run(with({"--output", P("seq.csv"), "--sequence"}));
  ASSERT_EQ(r.code, 0) << r.err;
  absl::StatusOr<std::vector<io::Frame3D>> seq = io::ReadJoints3DCsv(P("seq.csv"));
  absl::StatusOr<std::vector<io::Frame3D>> gt = io::ReadJoints3DCsv(P("s/joints3d.csv"));
  ASSERT_TRUE(seq.ok() && gt.ok());
  ASSERT_EQ(seq->size(), 50u);
  ExpectAll21(*seq);
  EXPECT_LT(MeanErrorMm(*seq, *gt), 5.0);
  // A right-hand profile for left-hand data is refused.
  r = Run({"lift", "--camera", P("s/camera.json"), "--input", P("s/keypoints2d.csv"), "--output",
           P("x.csv"), "--hand", "right", "--profile", P("s/profile.json")});
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr("the profile is for a left hand, but --hand is right"));
}

TEST_F(Cli, LiftAcceptsRowsInAnyOrder) {
  Synth("s", 20, "right");
  std::vector<std::string> rows =
      absl::StrSplit(Slurp(P("s/keypoints2d.csv")), '\n', absl::SkipEmpty());
  std::string shuffled = rows[0] + "\n";
  rows.erase(rows.begin());
  std::mt19937 rng(1);
  std::shuffle(rows.begin(), rows.end(), rng);
  for (const std::string& row : rows) shuffled += row + "\n";
  ASSERT_TRUE(io::WriteFile(P("shuffled.csv"), shuffled).ok());
  for (const char* in : {"s/keypoints2d.csv", "shuffled.csv"}) {
    const Result r =
        Run({"lift", "--camera", P("s/camera.json"), "--input", P(in), "--output",
             P(std::string(in) == "shuffled.csv" ? "b.csv" : "a.csv"), "--hand", "right"});
    ASSERT_EQ(r.code, 0) << r.err;
  }
  EXPECT_EQ(Slurp(P("a.csv")), Slurp(P("b.csv")));
}

TEST_F(Cli, LiftBadInputNamesFileLineAndReason) {
  Synth("s", 5, "right");
  const std::string cam = P("s/camera.json");
  const std::string good = Slurp(P("s/keypoints2d.csv"));
  auto lift = [&](const std::string& camera, const std::string& input) {
    return Run(
        {"lift", "--camera", camera, "--input", input, "--output", P("o.csv"), "--hand", "right"});
  };
  struct Case {
    const char* name;
    std::string csv;
    std::string message;
  };
  std::vector<std::string> lines = absl::StrSplit(good, '\n', absl::SkipEmpty());
  // Drop frame 1's index tip: frame 1 starts on line 23.
  std::string missing;
  for (const std::string& l : lines) {
    if (l.rfind("1,8,", 0) != 0) missing += l + "\n";
  }
  std::string nan_row = good;
  nan_row.replace(nan_row.find("\n0,3,") + 1, 0, "0,21,1,2\n");  // line 5: joint 21
  const std::vector<Case> cases = {
      {"missing tip", missing, ":23: frame 1 lacks required joint(s) index_tip (8)"},
      {"unknown joint", nan_row, ":5: unknown joint index 21"},
      {"nan", "frame,joint,u_px,v_px\n0,0,nan,3\n", ":2: u_px is not finite"},
      {"header", "frame,joint,x_mm,y_mm,z_mm\n", ":1: expected the header"},
  };
  for (const Case& c : cases) {
    const std::string path = P(absl::StrCat("bad_", &c - cases.data(), ".csv"));
    ASSERT_TRUE(io::WriteFile(path, c.csv).ok());
    const Result r = lift(cam, path);
    EXPECT_EQ(r.code, 1) << c.name << "\n" << r.err;
    EXPECT_THAT(r.err, HasSubstr(path + c.message)) << c.name;
    EXPECT_FALSE(std::filesystem::exists(P("o.csv"))) << c.name;
  }
  // Camera files.
  ASSERT_TRUE(io::WriteFile(P("broken.json"), "{\n \"fx\": 500,\n \"fy\": 500\n \"cx\": 1}").ok());
  Result r = lift(P("broken.json"), P("s/keypoints2d.csv"));
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr(P("broken.json") + ":4:"));
  EXPECT_THAT(r.err, HasSubstr("invalid JSON"));
  ASSERT_TRUE(
      io::WriteFile(P("f0.json"), "{\"fx\": 500,\n \"fy\": 0, \"cx\": 320, \"cy\": 240}").ok());
  r = lift(P("f0.json"), P("s/keypoints2d.csv"));
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr(P("f0.json") + ":2: fy must be > 0 pixels, got 0"));
  ASSERT_TRUE(io::WriteFile(P("nofx.json"), "{\"fy\": 5, \"cx\": 320, \"cy\": 240}").ok());
  r = lift(P("nofx.json"), P("s/keypoints2d.csv"));
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr("missing field 'fx'"));
  r = lift(P("none.json"), P("s/keypoints2d.csv"));
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr(P("none.json") + ": cannot open"));
  // A broken profile.
  ASSERT_TRUE(
      io::WriteFile(P("p.json"), "{\"format\": \"handlift.profile\", \"version\": 7}").ok());
  r = Run({"lift", "--camera", cam, "--input", P("s/keypoints2d.csv"), "--output", P("o.csv"),
           "--hand", "right", "--profile", P("p.json")});
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr(P("p.json") + ":1: unsupported profile version 7"));
}

// A frame the lifter cannot solve is reported and skipped; --strict makes it
// fatal.
TEST_F(Cli, UnliftableFrameIsReportedAndSkippedOrFatalWithStrict) {
  Synth("s", 4, "right");
  std::string csv = Slurp(P("s/keypoints2d.csv"));
  // Frame 2: every keypoint at an absurd pixel position.
  std::string bad;
  for (absl::string_view l : absl::StrSplit(csv, '\n', absl::SkipEmpty())) {
    if (absl::StartsWith(l, "2,")) {
      std::vector<std::string> f = absl::StrSplit(l, ',');
      bad += absl::StrCat(f[0], ",", f[1], ",1e300,-1e300\n");
    } else {
      absl::StrAppend(&bad, l, "\n");
    }
  }
  ASSERT_TRUE(io::WriteFile(P("in.csv"), bad).ok());
  const std::vector<std::string> args = {"lift",     "--camera",  P("s/camera.json"),
                                         "--input",  P("in.csv"), "--output",
                                         P("o.csv"), "--hand",    "right"};
  Result r = Run(args);
  // (If the lifter ever solves such a frame, this test needs another
  // unliftable input: the report-and-skip path must stay covered.)
  ASSERT_THAT(r.err, HasSubstr("cannot lift")) << r.err;
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.err, HasSubstr(P("in.csv") + ":44: frame 2: cannot lift: "));
  EXPECT_THAT(r.err, HasSubstr("3/4 frames lifted, 1 failed"));
  absl::StatusOr<std::vector<io::Frame3D>> out = io::ReadJoints3DCsv(P("o.csv"));
  ASSERT_TRUE(out.ok());
  ASSERT_EQ(out->size(), 3u);
  for (const io::Frame3D& f : *out) EXPECT_NE(f.frame, 2);
  std::filesystem::remove(P("o.csv"));
  std::vector<std::string> strict = args;
  strict.push_back("--strict");
  r = Run(strict);
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr("1 of 4 frames could not be lifted (--strict)"));
  EXPECT_FALSE(std::filesystem::exists(P("o.csv")));
}

// ---- fit ----

TEST_F(Cli, FitDenoisesToACompliantSkeleton) {
  Synth("s", 30, "right");
  absl::StatusOr<std::vector<io::Frame3D>> gt = io::ReadJoints3DCsv(P("s/joints3d.csv"));
  ASSERT_TRUE(gt.ok());
  std::vector<io::Frame3D> noisy = *gt;
  std::mt19937 rng(2);
  std::normal_distribution<double> n(0, 0.003);  // 3 mm
  for (io::Frame3D& f : noisy) {
    for (int j = 0; j < kNumJoints; ++j) {
      f.keypoints.xyz[j] += Eigen::Vector3d(n(rng), n(rng), n(rng));
    }
  }
  ASSERT_TRUE(io::WriteJoints3DCsv(P("noisy.csv"), noisy).ok());
  const Result r = Run({"fit", "--input", P("noisy.csv"), "--output", P("fit.csv"), "--hand",
                        "right", "--profile", P("s/profile.json")});
  ASSERT_EQ(r.code, 0) << r.err;
  absl::StatusOr<std::vector<io::Frame3D>> fit = io::ReadJoints3DCsv(P("fit.csv"));
  ASSERT_TRUE(fit.ok());
  ASSERT_EQ(fit->size(), 30u);
  ExpectAll21(*fit);
  // Closer to the truth than the noise (mean |noise| ~ 4.8 mm), and every
  // frame has the profile's bone lengths.
  EXPECT_LT(MeanErrorMm(*fit, *gt), MeanErrorMm(noisy, *gt));
  for (const io::Frame3D& f : *fit) {
    const double index_pip = (f.keypoints.xyz[kIndexPip] - f.keypoints.xyz[kIndexMcp]).norm();
    const double first =
        ((*fit)[0].keypoints.xyz[kIndexPip] - (*fit)[0].keypoints.xyz[kIndexMcp]).norm();
    EXPECT_NEAR(index_pip, first, 2e-4);  // 4 decimals of mm in the file
  }
  // Bad input: a 2D file given as 3D.
  const Result bad =
      Run({"fit", "--input", P("s/keypoints2d.csv"), "--output", P("f.csv"), "--hand", "right"});
  EXPECT_EQ(bad.code, 1);
  EXPECT_THAT(bad.err, HasSubstr(P("s/keypoints2d.csv") + ":1: expected the header"));
}

// ---- calibrate ----

TEST_F(Cli, CalibrateFrom3DRecoversTheProfile) {
  Synth("s", 60, "left");
  const Result r = Run(
      {"calibrate", "--from-3d", P("s/joints3d.csv"), "--hand", "left", "--output", P("p.json")});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("calibrated from"));
  absl::StatusOr<HandProfile> est = io::ReadProfileJson(P("p.json"));
  absl::StatusOr<HandProfile> truth = io::ReadProfileJson(P("s/profile.json"));
  ASSERT_TRUE(est.ok() && truth.ok());
  EXPECT_EQ(est->handedness, Handedness::kLeft);
  EXPECT_NEAR(est->kappa_index, truth->kappa_index, 0.002);
  EXPECT_NEAR(est->bone_length[kIndex][0], truth->bone_length[kIndex][0], 0.002);
  // Incomplete frames are refused with file and line.
  std::string csv = Slurp(P("s/joints3d.csv"));
  csv.erase(csv.find("\n0,1,") + 1, csv.find('\n', csv.find("\n0,1,") + 1) - csv.find("\n0,1,"));
  ASSERT_TRUE(io::WriteFile(P("gap.csv"), csv).ok());
  const Result bad =
      Run({"calibrate", "--from-3d", P("gap.csv"), "--hand", "left", "--output", P("q.json")});
  EXPECT_EQ(bad.code, 1);
  EXPECT_THAT(bad.err,
              HasSubstr(P("gap.csv") + ":2: frame 0 lacks required joint(s) thumb_cmc (1)"));
}

// The profile's comment names the input; a path that is not UTF-8 must not
// make the JSON writer throw (it used to abort with type_error 316).
TEST_F(Cli, CalibrateFromAPathThatIsNotUtf8WritesTheProfile) {
  Synth("s", 60, "left");
  const std::string input = P("x\xff.csv");
  ASSERT_TRUE(io::WriteFile(input, Slurp(P("s/joints3d.csv"))).ok());
  const Result r =
      Run({"calibrate", "--from-3d", input, "--hand", "left", "--output", P("p.json")});
  ASSERT_EQ(r.code, 0) << r.err;
  absl::StatusOr<HandProfile> est = io::ReadProfileJson(P("p.json"));
  ASSERT_TRUE(est.ok()) << est.status();
  EXPECT_EQ(est->handedness, Handedness::kLeft);
  EXPECT_THAT(Slurp(P("p.json")), HasSubstr("x\xEF\xBF\xBD.csv"));  // U+FFFD for the 0xFF
}

TEST_F(Cli, CalibrateFrom2DReportsWhatItEstimated) {
  Synth("s", 150, "right", "1");
  absl::StatusOr<HandProfile> truth = io::ReadProfileJson(P("s/profile.json"));
  ASSERT_TRUE(truth.ok());
  const Result r = Run({"calibrate", "--from-2d", P("s/keypoints2d.csv"), "--camera",
                        P("s/camera.json"), "--hand", "right", "--scale-mm",
                        std::to_string(1000 * truth->kappa_index), "--output", P("p.json")});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("confidence"));
  EXPECT_THAT(r.out, HasSubstr("kappa_I = "));
  absl::StatusOr<HandProfile> est = io::ReadProfileJson(P("p.json"));
  ASSERT_TRUE(est.ok()) << est.status();
  EXPECT_NEAR(est->kappa_index, truth->kappa_index, 0.001);  // the scale given
}

// ---- eval ----

TEST_F(Cli, EvalPrintsTheTableAndWritesCurves) {
  Synth("s", 80, "right");
  const Result r = Run({"eval", "--dataset", P("s"), "--sigma", "0,3", "--joints", "fl11,all",
                        "--profile", P("s/profile.json"), "--out-dir", P("ev")});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("AUC_aligned"));
  EXPECT_THAT(r.out, HasSubstr("AUC_unaligned"));
  // Four rows: sigma 0 and 3, fl11 and all.
  const std::string summary = Slurp(P("ev/summary.csv"));
  std::vector<std::string> rows = absl::StrSplit(summary, '\n', absl::SkipEmpty());
  ASSERT_EQ(rows.size(), 5u) << summary;
  EXPECT_EQ(rows[0].rfind("sigma_px,joints,auc_aligned,auc_unaligned", 0), 0u);
  EXPECT_EQ(rows[1].rfind("0,fl11,", 0), 0u);
  EXPECT_EQ(rows[4].rfind("3,all,", 0), 0u);
  // Noise-free input with the true profile: near-perfect.
  std::vector<std::string> f = absl::StrSplit(rows[1], ',');
  EXPECT_GT(std::stod(f[2]), 0.95) << rows[1];
  const std::string pck = Slurp(P("ev/pck.csv"));
  EXPECT_EQ(std::count(pck.begin(), pck.end(), '\n'), 1 + 4 * 2 * 16);
  const std::string svg = Slurp(P("ev/pck.svg"));
  size_t polylines = 0;
  for (size_t p = svg.find("<polyline"); p != std::string::npos; p = svg.find("<polyline", p + 1)) {
    ++polylines;
  }
  EXPECT_EQ(polylines, 8u);
  // Same seed, same numbers.
  const Result again = Run({"eval", "--dataset", P("s"), "--sigma", "0,3", "--joints", "fl11,all",
                            "--profile", P("s/profile.json"), "--out-dir", P("ev2")});
  ASSERT_EQ(again.code, 0);
  EXPECT_EQ(Slurp(P("ev/pck.csv")), Slurp(P("ev2/pck.csv")));
}

TEST_F(Cli, EvalCalibratesFromGroundTruthByDefault) {
  Synth("s", 60, "left");
  const Result r = Run({"eval", "--dataset", P("s"), "--hand", "left", "--sigma", "0", "--out-dir",
                        P("ev"), "--sequence"});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("calibrated from the 3D ground truth"));
  EXPECT_THAT(r.out, HasSubstr("sequence"));
  const Result missing = Run({"eval", "--dataset", P("nothing"), "--out-dir", P("ev")});
  EXPECT_EQ(missing.code, 1);
  EXPECT_THAT(missing.err, HasSubstr(P("nothing/camera.json") + ": cannot open"));
}

TEST_F(Cli, EvalOnSharedStbSmoke) {
  const std::string stb = std::string(HANDLIFT_SHARED_DIR) + "/data/stb_b1counting";
  if (!std::filesystem::exists(stb + "/joints3d.csv")) {
    GTEST_SKIP() << "../shared/data/stb_b1counting is absent (" << stb << ")";
  }
  const Result r = Run({"eval", "--dataset", stb, "--hand", "left", "--sigma", "0", "--frames",
                        "150", "--out-dir", P("ev")});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("150 frames, left hand"));
  EXPECT_THAT(Slurp(P("ev/summary.csv")), HasSubstr("\n0,fl11,"));
}

}  // namespace
}  // namespace handlift
