#include "handlift/io/csv.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "handlift/io/file.h"
#include "scoped_temp_dir.h"

namespace handlift::io {
namespace {

using ::testing::HasSubstr;

std::vector<Frame2D> Random2D(int frames, uint64_t seed, bool with_conf, bool all_joints) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> px(-50, 1000);
  std::uniform_real_distribution<double> conf(0.05, 1);
  std::bernoulli_distribution keep(0.8);
  std::vector<Frame2D> out;
  for (int i = 0; i < frames; ++i) {
    Frame2D f;
    f.frame = 3 * i + 7;
    for (int j = 0; j < kNumJoints; ++j) {
      if (!all_joints && !keep(rng)) continue;
      f.keypoints.Set(j, Eigen::Vector2d(px(rng), px(rng)),
                      with_conf ? static_cast<float>(conf(rng)) : 1.0f);
    }
    out.push_back(f);
  }
  return out;
}

std::vector<Frame3D> Random3D(int frames, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> m(-0.3, 0.8);
  std::vector<Frame3D> out;
  for (int i = 0; i < frames; ++i) {
    Frame3D f;
    f.frame = i;
    for (int j = 0; j < kNumJoints; ++j)
      f.keypoints.Set(j, Eigen::Vector3d(m(rng), m(rng), m(rng)));
    out.push_back(f);
  }
  return out;
}

void Expect2DNear(const std::vector<Frame2D>& a, const std::vector<Frame2D>& b, bool conf) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].frame, b[i].frame);
    ASSERT_EQ(a[i].keypoints.present, b[i].keypoints.present) << "frame " << a[i].frame;
    for (int j = 0; j < kNumJoints; ++j) {
      if (!a[i].keypoints.Has(j)) continue;
      EXPECT_NEAR(a[i].keypoints.px[j].x(), b[i].keypoints.px[j].x(), 0.5e-4);
      EXPECT_NEAR(a[i].keypoints.px[j].y(), b[i].keypoints.px[j].y(), 0.5e-4);
      if (conf) {
        EXPECT_EQ(a[i].keypoints.confidence[j], b[i].keypoints.confidence[j]);
      }
    }
  }
}

TEST(Csv2D, RoundTripWithAndWithoutConfidence) {
  for (bool conf : {false, true}) {
    const std::vector<Frame2D> frames = Random2D(50, 1, conf, /*all_joints=*/false);
    const std::string text = FormatKeypoints2DCsv(frames);
    EXPECT_EQ(
        text.rfind(conf ? "frame,joint,u_px,v_px,confidence\n" : "frame,joint,u_px,v_px\n", 0), 0u);
    absl::StatusOr<std::vector<Frame2D>> back = ParseKeypoints2DCsv(text, "mem.csv");
    ASSERT_TRUE(back.ok()) << back.status();
    Expect2DNear(frames, *back, conf);
    for (const Frame2D& f : *back) EXPECT_GT(f.line, 1);
  }
}

TEST(Csv2D, RowsInAnyOrderAreGroupedAndSortedByFrame) {
  const std::vector<Frame2D> frames = Random2D(30, 2, true, true);
  const std::string text = FormatKeypoints2DCsv(frames);
  std::vector<std::string> rows = absl::StrSplit(text, '\n', absl::SkipEmpty());
  const std::string header = rows.front();
  rows.erase(rows.begin());
  std::mt19937 rng(5);
  std::shuffle(rows.begin(), rows.end(), rng);
  std::string shuffled = header + "\n";
  for (const std::string& r : rows) shuffled += r + "\n";
  absl::StatusOr<std::vector<Frame2D>> back = ParseKeypoints2DCsv(shuffled, "shuffled.csv");
  ASSERT_TRUE(back.ok()) << back.status();
  Expect2DNear(frames, *back, true);
}

TEST(Csv2D, ToleratesCrlfBomBlankLinesAndSpaces) {
  const std::string text =
      "\xEF\xBB\xBF"
      "frame, joint ,u_px,v_px\r\n"
      "\r\n"
      "2, 0, 10.5 ,+20\r\n"
      "1,0,1e2,-3.25\r\n"
      "   \n"
      "1,4,5,6";
  absl::StatusOr<std::vector<Frame2D>> f = ParseKeypoints2DCsv(text, "x.csv");
  ASSERT_TRUE(f.ok()) << f.status();
  ASSERT_EQ(f->size(), 2u);
  EXPECT_EQ((*f)[0].frame, 1);
  EXPECT_EQ((*f)[0].line, 4);
  EXPECT_EQ((*f)[0].keypoints.present, (1u << 0) | (1u << 4));
  EXPECT_DOUBLE_EQ((*f)[0].keypoints.px[0].x(), 100);
  EXPECT_DOUBLE_EQ((*f)[0].keypoints.px[0].y(), -3.25);
  EXPECT_EQ((*f)[1].frame, 2);
  EXPECT_DOUBLE_EQ((*f)[1].keypoints.px[0].x(), 10.5);
  EXPECT_DOUBLE_EQ((*f)[1].keypoints.px[0].y(), 20);
}

TEST(Csv3D, FileHoldsMillimetresMemoryHoldsMetres) {
  Frame3D f;
  f.frame = 4;
  f.keypoints.Set(0, Eigen::Vector3d(0.1265023, -0.0568432, 0.664353));
  const std::string text = FormatJoints3DCsv({f});
  EXPECT_EQ(text, "frame,joint,x_mm,y_mm,z_mm\n4,0,126.5023,-56.8432,664.3530\n");
  absl::StatusOr<std::vector<Frame3D>> back =
      ParseJoints3DCsv("frame,joint,x_mm,y_mm,z_mm\n4,0,126.5023,-56.8432,664.3530\n", "m.csv");
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->size(), 1u);
  EXPECT_NEAR((*back)[0].keypoints.xyz[0].x(), 0.1265023, 1e-15);
  EXPECT_NEAR((*back)[0].keypoints.xyz[0].y(), -0.0568432, 1e-15);
  EXPECT_NEAR((*back)[0].keypoints.xyz[0].z(), 0.664353, 1e-15);
}

TEST(Csv3D, RoundTripThroughFile) {
  ScopedTempDir dir("handlift_io_test");
  const std::vector<Frame3D> frames = Random3D(40, 3);
  ASSERT_TRUE(WriteJoints3DCsv(dir.File("j.csv"), frames).ok());
  absl::StatusOr<std::vector<Frame3D>> back =
      ReadJoints3DCsv(dir.File("j.csv"), {.required = kAllJointsMask});
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->size(), frames.size());
  for (size_t i = 0; i < frames.size(); ++i) {
    EXPECT_EQ((*back)[i].frame, frames[i].frame);
    EXPECT_EQ((*back)[i].keypoints.present, kAllJointsMask);
    for (int j = 0; j < kNumJoints; ++j) {
      EXPECT_LT(((*back)[i].keypoints.xyz[j] - frames[i].keypoints.xyz[j]).cwiseAbs().maxCoeff(),
                0.51e-7);  // 4 decimals of a millimetre
    }
  }
  // No temporary file left behind.
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir.File(""))) {
    (void)e;
    ++files;
  }
  EXPECT_EQ(files, 1);
}

TEST(Csv3D, NegativeZeroIsWrittenAsZero) {
  Frame3D f;
  f.keypoints.Set(1, Eigen::Vector3d(-1e-12, 0, 0.5));
  EXPECT_THAT(FormatJoints3DCsv({f}), HasSubstr("\n0,1,0.0000,0.0000,500.0000\n"));
}

struct BadCase {
  const char* name;
  std::string text;
  int line;
  const char* reason;
};

void ExpectError(const absl::Status& s, const std::string& source, int line, const char* reason) {
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
  EXPECT_THAT(std::string(s.message()), HasSubstr(absl::StrCat(source, ":", line, ": "))) << s;
  EXPECT_THAT(std::string(s.message()), HasSubstr(reason)) << s;
}

TEST(Csv2D, EveryBadInputNamesFileLineAndReason) {
  const std::string h = "frame,joint,u_px,v_px\n";
  const std::string hc = "frame,joint,u_px,v_px,confidence\n";
  const std::vector<BadCase> cases = {
      {"empty", "", 1, "empty file"},
      {"only blank", "\n\n", 1, "empty file"},
      {"wrong header", "frame,joint,x_mm,y_mm,z_mm\n0,0,1,2,3\n", 1, "expected the header"},
      {"header typo", "frame,joint,u,v\n", 1, "expected the header"},
      {"too few fields", h + "0,0,1\n", 2, "expected 4 comma-separated fields, got 3"},
      {"too many fields", h + "0,0,1,2\n0,1,1,2,3\n", 3, "got 5"},
      {"frame not int", h + "0,0,1,2\nx,1,1,2\n", 3, "frame 'x' is not an integer"},
      {"frame float", h + "1.5,1,1,2\n", 2, "frame '1.5' is not an integer"},
      {"joint not int", h + "0,tip,1,2\n", 2, "joint 'tip' is not an integer"},
      {"joint 21", h + "0,21,1,2\n", 2, "unknown joint index 21"},
      {"joint -1", h + "0,-1,1,2\n", 2, "unknown joint index -1"},
      {"nan", h + "0,0,nan,2\n", 2, "u_px is not finite"},
      {"inf", h + "0,0,1,-inf\n", 2, "v_px is not finite"},
      {"not a number", h + "0,0,1,2x\n", 2, "v_px '2x' is not a number"},
      {"empty field", h + "0,0,,2\n", 2, "u_px '' is not a number"},
      {"confidence > 1", hc + "0,0,1,2,1.5\n", 2, "confidence '1.5' is not a number in [0, 1]"},
      {"confidence nan", hc + "0,0,1,2,nan\n", 2, "confidence 'nan'"},
      {"duplicate", h + "0,0,1,2\n0,1,1,2\n1,0,1,2\n0,0,5,6\n", 5,
       "duplicate row for frame 0 joint 0 (wrist); first at line 2"},
  };
  for (const BadCase& c : cases) {
    SCOPED_TRACE(c.name);
    absl::StatusOr<std::vector<Frame2D>> r = ParseKeypoints2DCsv(c.text, "in.csv");
    ASSERT_FALSE(r.ok());
    ExpectError(r.status(), "in.csv", c.line, c.reason);
  }
}

TEST(Csv3D, EveryBadInputNamesFileLineAndReason) {
  const std::string h = "frame,joint,x_mm,y_mm,z_mm\n";
  const std::vector<BadCase> cases = {
      {"2d header", "frame,joint,u_px,v_px\n", 1, "expected the header 'frame,joint,x_mm"},
      {"confidence column", h.substr(0, h.size() - 1) + ",confidence\n", 1, "expected the header"},
      {"fields", h + "0,0,1,2\n", 2, "expected 5 comma-separated fields, got 4"},
      {"joint 99", h + "0,99,1,2,3\n", 2, "unknown joint index 99"},
      {"nan", h + "0,0,1,2,NaN\n", 2, "z_mm is not finite"},
      {"dup", h + "3,7,1,2,3\n3,7,1,2,3\n", 3, "duplicate row for frame 3 joint 7 (index_dip)"},
  };
  for (const BadCase& c : cases) {
    SCOPED_TRACE(c.name);
    absl::StatusOr<std::vector<Frame3D>> r = ParseJoints3DCsv(c.text, "gt.csv");
    ASSERT_FALSE(r.ok());
    ExpectError(r.status(), "gt.csv", c.line, c.reason);
  }
}

TEST(Csv, MissingRequiredJointsNamesFrameLineAndJoints) {
  std::string text = "frame,joint,u_px,v_px\n";
  for (int j = 0; j < kNumJoints; ++j) absl::StrAppend(&text, "0,", j, ",1,2\n");
  // Frame 1 starts on line 23 and lacks the thumb tip and the pinky tip.
  for (int j = 0; j < kNumJoints; ++j) {
    if (j != kThumbTip && j != kPinkyTip) absl::StrAppend(&text, "1,", j, ",1,2\n");
  }
  EXPECT_TRUE(ParseKeypoints2DCsv(text, "in.csv").ok());  // not asked: fine
  absl::StatusOr<std::vector<Frame2D>> r =
      ParseKeypoints2DCsv(text, "in.csv", {.required = RequiredJointsMask()});
  ASSERT_FALSE(r.ok());
  ExpectError(r.status(), "in.csv", 23,
              "frame 1 lacks required joint(s) thumb_tip (4), pinky_tip (20)");
  // Joints not required may be missing.
  JointMask not_tips = kAllJointsMask & ~(1u << kThumbTip) & ~(1u << kPinkyTip);
  EXPECT_TRUE(ParseKeypoints2DCsv(text, "in.csv", {.required = not_tips}).ok());
}

TEST(Csv, MissingFileIsNotFoundAndNamesPath) {
  absl::StatusOr<std::vector<Frame3D>> r = ReadJoints3DCsv("/nonexistent/dir/j.csv");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("/nonexistent/dir/j.csv"));
  EXPECT_FALSE(ReadKeypoints2DCsv("/").ok());  // a directory
}

TEST(Csv, WriteToMissingDirectoryFails) {
  const absl::Status s = WriteJoints3DCsv("/nonexistent/dir/out.csv", Random3D(1, 1));
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()), HasSubstr("/nonexistent/dir/out.csv"));
}

TEST(Csv, DescribeJoints) {
  EXPECT_EQ(DescribeJoints(0), "");
  EXPECT_EQ(DescribeJoints((1u << 0) | (1u << 12)), "wrist (0), middle_tip (12)");
}

// 100k frames x 21 joints, 3D and 2D, through files. The bound is loose so
// that a loaded machine does not fail it, yet an iostream-per-field reader
// (several seconds here) would.
TEST(Csv, HundredThousandFramesReadAndWriteFast) {
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP() << "timing is meaningless under the sanitizers";
#else
  ScopedTempDir dir("handlift_io_test");
  const std::vector<Frame3D> frames3 = Random3D(100000, 9);
  std::vector<Frame2D> frames2(frames3.size());
  for (size_t i = 0; i < frames3.size(); ++i) {
    frames2[i].frame = frames3[i].frame;
    for (int j = 0; j < kNumJoints; ++j) {
      frames2[i].keypoints.Set(j, 1000 * frames3[i].keypoints.xyz[j].head<2>());
    }
  }
  using Clock = std::chrono::steady_clock;
  const std::clock_t c0 = std::clock();
  const auto t0 = Clock::now();
  ASSERT_TRUE(WriteJoints3DCsv(dir.File("j.csv"), frames3).ok());
  ASSERT_TRUE(WriteKeypoints2DCsv(dir.File("k.csv"), frames2).ok());
  const auto t1 = Clock::now();
  const std::clock_t c1 = std::clock();
  absl::StatusOr<std::vector<Frame3D>> r3 = ReadJoints3DCsv(dir.File("j.csv"));
  absl::StatusOr<std::vector<Frame2D>> r2 = ReadKeypoints2DCsv(dir.File("k.csv"));
  const auto t2 = Clock::now();
  const std::clock_t c2 = std::clock();
  ASSERT_TRUE(r3.ok() && r2.ok());
  EXPECT_EQ(r3->size(), 100000u);
  EXPECT_EQ(r2->size(), 100000u);
  const double write_s = std::chrono::duration<double>(t1 - t0).count();
  const double read_s = std::chrono::duration<double>(t2 - t1).count();
  const auto cpu = [](std::clock_t a, std::clock_t b) {
    return static_cast<double>(b - a) / CLOCKS_PER_SEC;
  };
  std::printf(
      "100k frames x 21 joints, 3D (72 MB) + 2D (55 MB) files: write %.3f s (CPU %.3f s), "
      "read %.3f s (CPU %.3f s)\n",
      write_s, cpu(c0, c1), read_s, cpu(c1, c2));
  EXPECT_LT(write_s + read_s, 4.0);
#endif
}

}  // namespace
}  // namespace handlift::io
