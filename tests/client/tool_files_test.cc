// handlift-client's own file readers: their rules, and that they read the
// same files to the same numbers as handlift_io + the server's conversion
// (the path `handlift lift` and the server take), so that the tool's output
// can equal `handlift lift`'s.
#include "tool_files.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>

#include "client_test_util.h"
#include "google/protobuf/util/message_differencer.h"
#include "handlift/io/camera_json.h"
#include "handlift/io/csv.h"
#include "handlift/io/profile_json.h"
#include "scoped_temp_dir.h"
#include "server/convert.h"

namespace handlift::client::tool {
namespace {

using testing::DataPath;
using ::testing::HasSubstr;

constexpr char kHeader2D[] = "frame,joint,u_px,v_px\n";

std::string Full2DFrame(int frame, double offset = 0) {
  std::string s;
  for (int j = 0; j < 21; ++j) {
    s += std::to_string(frame) + "," + std::to_string(j) + "," + std::to_string(100 + j + offset) +
         "," + std::to_string(200 - j) + "\n";
  }
  return s;
}

TEST(ToolFilesTest, Reads2DInAnyOrderSortedByFrameAndJoint) {
  const std::string csv = std::string("\xEF\xBB\xBF") + "frame , joint,u_px,v_px\r\n" +
                          Full2DFrame(7) + "\n" + Full2DFrame(-3, 0.5);
  std::vector<KeypointFrame> frames;
  ASSERT_TRUE(ParseKeypoints2DCsv(csv, "in.csv", true, &frames).ok());
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].frame, -3);
  EXPECT_EQ(frames[0].line, 24);  // header, 21 rows of frame 7, a blank line
  EXPECT_EQ(frames[1].frame, 7);
  ASSERT_EQ(frames[1].keypoints.size(), 21u);
  EXPECT_EQ(frames[1].keypoints[4].joint, 4u);
  EXPECT_DOUBLE_EQ(frames[1].keypoints[4].u_px, 104);
  EXPECT_FALSE(frames[1].keypoints[4].confidence.has_value());
  EXPECT_DOUBLE_EQ(frames[0].keypoints[0].u_px, 100.5);
}

TEST(ToolFilesTest, ConfidenceColumnIsKept) {
  const std::string csv = "frame,joint,u_px,v_px,confidence\n0,0,1,2,0.25\n";
  std::vector<KeypointFrame> frames;
  ASSERT_TRUE(ParseKeypoints2DCsv(csv, "c.csv", false, &frames).ok());
  ASSERT_EQ(frames[0].keypoints.size(), 1u);
  EXPECT_FLOAT_EQ(frames[0].keypoints[0].confidence.value_or(-1), 0.25f);
}

TEST(ToolFilesTest, BadRowsNameFileLineAndReason) {
  struct Case {
    std::string csv, message;
  } cases[] = {
      {"frame,joint,x,y\n", "in.csv:1: expected the header"},
      {"", "in.csv:1: empty file"},
      {std::string(kHeader2D) + "0,0,1\n", "in.csv:2: expected 4 fields, got 3"},
      {std::string(kHeader2D) + "0,21,1,2\n", "in.csv:2: joint '21' is not a MediaPipe joint"},
      {std::string(kHeader2D) + "x,0,1,2\n", "in.csv:2: frame 'x' is not an integer"},
      {std::string(kHeader2D) + "0,0,nan,2\n", "in.csv:2: u_px 'nan' is not a finite number"},
      {std::string(kHeader2D) + "0,0,1,inf\n", "in.csv:2: v_px 'inf' is not a finite number"},
      {std::string(kHeader2D) + "0,0,1,2\n0,0,3,4\n", "in.csv:3: frame 0 lists joint 0 twice"},
      {"frame,joint,u_px,v_px,confidence\n0,0,1,2,1.5\n",
       "in.csv:2: confidence 1.5 is not in [0, 1]"},
  };
  for (const Case& c : cases) {
    std::vector<KeypointFrame> frames;
    const grpc::Status s = ParseKeypoints2DCsv(c.csv, "in.csv", false, &frames);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << c.csv;
    EXPECT_THAT(s.error_message(), HasSubstr(c.message)) << c.csv;
  }
}

TEST(ToolFilesTest, RequiredJointsAreNamed) {
  std::string csv = kHeader2D;
  for (int j = 0; j < 21; ++j) {
    if (j == 8 || j == 17) continue;  // index tip, pinky MCP
    csv += "5," + std::to_string(j) + ",1,2\n";
  }
  std::vector<KeypointFrame> frames;
  const grpc::Status s = ParseKeypoints2DCsv(csv, "in.csv", true, &frames);
  EXPECT_THAT(s.error_message(), HasSubstr("in.csv:2: frame 5 lacks required joint(s) 8, 17"));
  EXPECT_TRUE(ParseKeypoints2DCsv(csv, "in.csv", false, &frames).ok());
}

TEST(ToolFilesTest, MissingFileIsNotFound) {
  std::vector<KeypointFrame> frames;
  const grpc::Status s = ReadKeypoints2DCsv("/nonexistent/in.csv", true, &frames);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(s.error_message(), HasSubstr("/nonexistent/in.csv"));
}

TEST(ToolFilesTest, Writes3DLikeHandliftIo) {
  JointFrame f;
  f.frame = 12;
  f.mask = (1u << 21) - 1;
  for (int j = 0; j < 21; ++j) f.joints_m[j] = {0.001 * j + 0.0000123456, -0.00000001, 0.25 + j};
  std::vector<JointFrame> frames = {f};
  io::Frame3D g;
  g.frame = 12;
  for (int j = 0; j < 21; ++j) {
    g.keypoints.Set(j, Eigen::Vector3d(f.joints_m[j].x, f.joints_m[j].y, f.joints_m[j].z));
  }
  std::vector<io::Frame3D> io_frames = {g};
  const std::string ours = FormatJoints3DCsv(frames);
  EXPECT_EQ(ours, io::FormatJoints3DCsv(io_frames));
  EXPECT_THAT(ours, HasSubstr("12,0,0.0123,0.0000,250.0000\n"));  // no "-0.0000"

  std::vector<JointFrame> back;
  ASSERT_TRUE(ParseJoints3DCsv(ours, "out.csv", true, &back).ok());
  ASSERT_EQ(back.size(), 1u);
  EXPECT_NEAR(back[0].joints_m[20].z, 20.25, 1e-12);
}

TEST(ToolFilesTest, Reads3DAndRequiresAllJoints) {
  std::vector<JointFrame> frames;
  const grpc::Status s =
      ParseJoints3DCsv("frame,joint,x_mm,y_mm,z_mm\n0,0,1,2,3\n", "t.csv", true, &frames);
  EXPECT_THAT(s.error_message(), HasSubstr("t.csv:2: frame 0 lacks joint(s) 1, 2"));
}

TEST(ToolFilesTest, Fixture2DReadsAsHandliftIoReadsIt) {
  std::vector<KeypointFrame> ours;
  ASSERT_TRUE(ReadKeypoints2DCsv(DataPath("keypoints2d.csv"), true, &ours).ok());
  absl::StatusOr<std::vector<io::Frame2D>> theirs =
      io::ReadKeypoints2DCsv(DataPath("keypoints2d.csv"));
  ASSERT_TRUE(theirs.ok()) << theirs.status();
  ASSERT_EQ(ours.size(), theirs->size());
  for (size_t i = 0; i < ours.size(); ++i) {
    EXPECT_EQ(ours[i].frame, (*theirs)[i].frame);
    EXPECT_EQ(ours[i].line, (*theirs)[i].line);
    for (const Keypoint& k : ours[i].keypoints) {
      ASSERT_TRUE((*theirs)[i].keypoints.Has(static_cast<int>(k.joint)));
      // Bit-identical: both round the decimal text correctly.
      EXPECT_EQ(k.u_px, (*theirs)[i].keypoints.px[k.joint].x());
      EXPECT_EQ(k.v_px, (*theirs)[i].keypoints.px[k.joint].y());
    }
  }
}

TEST(ToolFilesTest, Fixture3DReadsAsHandliftIoReadsIt) {
  std::vector<JointFrame> ours;
  ASSERT_TRUE(ReadJoints3DCsv(DataPath("joints3d.csv"), true, &ours).ok());
  absl::StatusOr<std::vector<io::Frame3D>> theirs = io::ReadJoints3DCsv(DataPath("joints3d.csv"));
  ASSERT_TRUE(theirs.ok()) << theirs.status();
  ASSERT_EQ(ours.size(), theirs->size());
  for (size_t i = 0; i < ours.size(); ++i) {
    for (int j = 0; j < 21; ++j) {
      EXPECT_EQ(ours[i].joints_m[j].x, (*theirs)[i].keypoints.xyz[j].x());
      EXPECT_EQ(ours[i].joints_m[j].z, (*theirs)[i].keypoints.xyz[j].z());
    }
  }
}

TEST(ToolFilesTest, CameraReadsAsHandliftIoReadsIt) {
  CameraIntrinsics ours;
  ASSERT_TRUE(ReadCameraJson(DataPath("camera.json"), &ours).ok());
  absl::StatusOr<handlift::CameraIntrinsics> theirs = io::ReadCameraJson(DataPath("camera.json"));
  ASSERT_TRUE(theirs.ok());
  EXPECT_EQ(ours.fx, theirs->fx);
  EXPECT_EQ(ours.fy, theirs->fy);
  EXPECT_EQ(ours.cx, theirs->cx);
  EXPECT_EQ(ours.cy, theirs->cy);
  EXPECT_EQ(static_cast<int>(ours.width), theirs->width);
  EXPECT_EQ(static_cast<int>(ours.height), theirs->height);
}

// The tool and `handlift` (io) accept the same camera files: an integral
// number written as 640.0 is an integer to both.
TEST(ToolFilesTest, CameraWidthsAreAcceptedOrRefusedAsHandliftIoDoes) {
  for (const char* width : {"640", "640.0", "6.4e2", "0", "1000000", "640.5", "-1", "1000001",
                            "1e20", "18446744073709551615", "\"640\"", "true", "null"}) {
    SCOPED_TRACE(width);
    const std::string json =
        std::string("{\"fx\": 500, \"fy\": 500, \"cx\": 320, \"cy\": 240, \"width\": ") + width +
        ", \"height\": 480}";
    CameraIntrinsics ours;
    const grpc::Status s = ParseCameraJson(json, "cam.json", &ours);
    const absl::StatusOr<handlift::CameraIntrinsics> theirs = io::ParseCameraJson(json, "cam.json");
    EXPECT_EQ(s.ok(), theirs.ok()) << s.error_message() << " / " << theirs.status();
    if (s.ok() && theirs.ok()) {
      EXPECT_EQ(static_cast<int>(ours.width), theirs->width);
    }
    if (!s.ok()) {
      EXPECT_THAT(s.error_message(), HasSubstr("width"));
    }
  }
}

TEST(ToolFilesTest, BadCameraIsNamed) {
  CameraIntrinsics c;
  grpc::Status s =
      ParseCameraJson("{\n \"fx\": 0,\n \"fy\": 1, \"cx\": 1, \"cy\": 1}", "cam.json", &c);
  EXPECT_THAT(s.error_message(), HasSubstr("cam.json:2: field 'fx' must be > 0"));
  s = ParseCameraJson("{\"fx\": 1, \"fy\": 1, \"cx\": 1}", "cam.json", &c);
  EXPECT_THAT(s.error_message(), HasSubstr("field 'cy' is required"));
  s = ParseCameraJson("{\"fx\": 1,,}", "cam.json", &c);
  EXPECT_THAT(s.error_message(), HasSubstr("cam.json:1: invalid JSON"));
}

// nlohmann reports a number beyond double's range as out_of_range (406), not
// parse_error: it must still be an error naming the file and line, not an
// exception.
TEST(ToolFilesTest, OutOfRangeNumberInCameraIsNamed) {
  CameraIntrinsics c;
  const grpc::Status s =
      ParseCameraJson("{\"fy\": 1, \"cx\": 1, \"cy\": 1,\n \"fx\": 1e400}", "cam.json", &c);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("cam.json:2: invalid JSON"));
  EXPECT_THAT(s.error_message(), HasSubstr("1e400"));
}

TEST(ToolFilesTest, ProfileIsTheProtoTheServerMakesOfHandliftIosProfile) {
  v1::Profile ours;
  ASSERT_TRUE(ReadProfileJson(DataPath("profile.json"), &ours).ok());
  absl::StatusOr<HandProfile> io_profile = io::ReadProfileJson(DataPath("profile.json"));
  ASSERT_TRUE(io_profile.ok()) << io_profile.status();
  v1::Profile theirs;
  server::ProfileToProto(*io_profile, &theirs);
  // The thumb's third bending limit is unused by the model (the .proto says
  // so); the file has no value for it.
  for (auto* p : {&ours, &theirs}) {
    p->mutable_limits()->set_theta_min_rad(2, 0);
    p->mutable_limits()->set_theta_max_rad(2, 0);
  }
  std::string diff;
  google::protobuf::util::MessageDifferencer differ;
  differ.ReportDifferencesToString(&diff);
  EXPECT_TRUE(differ.Compare(ours, theirs)) << diff;  // exact doubles

  // And the server accepts it as the same profile.
  absl::StatusOr<HandProfile> back = server::ProfileFromProto(ours, Handedness::kRight, "profile");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->kappa_index, io_profile->kappa_index);
  EXPECT_EQ(back->bone_length[3][1], io_profile->bone_length[3][1]);
}

TEST(ToolFilesTest, BadProfilesAreNamed) {
  std::string good;
  {
    std::ifstream f(DataPath("profile.json"));
    good.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  }
  v1::Profile p;
  auto replace = [&](const std::string& from, const std::string& to) {
    std::string s = good;
    const size_t at = s.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    return s.replace(at, from.size(), to);
  };
  grpc::Status s =
      ParseProfileJson(replace("\"kappa_index_mm\"", "\"kappa_indx_mm\""), "p.json", &p);
  EXPECT_THAT(s.error_message(), HasSubstr("unknown field 'kappa_indx_mm'"));
  s = ParseProfileJson(replace("\"handlift.profile\"", "\"other\""), "p.json", &p);
  EXPECT_THAT(s.error_message(), HasSubstr("field 'format' must be \"handlift.profile\""));
  s = ParseProfileJson(replace("\"version\": 1", "\"version\": 2"), "p.json", &p);
  EXPECT_THAT(s.error_message(), HasSubstr("p.json:3: field 'version' must be 1"));
  s = ParseProfileJson(replace("\"right\"", "\"middle\""), "p.json", &p);
  EXPECT_THAT(s.error_message(), HasSubstr("field 'handedness' must be \"right\" or \"left\""));
  s = ParseProfileJson(replace("\"thumb\": [37.7533617247, 35.6468396319]", "\"thumb\": [37.7]"),
                       "p.json", &p);
  EXPECT_THAT(s.error_message(), HasSubstr("field 'bone_length_mm.thumb' must be an array of 2"));
}

TEST(ToolFilesTest, OutOfRangeNumberInProfileIsNamed) {
  std::string text;
  {
    std::ifstream f(DataPath("profile.json"));
    text.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  }
  const std::string key = "\"kappa_index_mm\": ";
  const size_t at = text.find(key);
  ASSERT_NE(at, std::string::npos);
  const size_t end = text.find_first_of(",\n", at + key.size());
  text.replace(at + key.size(), end - at - key.size(), "1e400");
  const int line = 1 + static_cast<int>(std::count(text.begin(), text.begin() + at, '\n'));
  v1::Profile p;
  const grpc::Status s = ParseProfileJson(text, "p.json", &p);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("p.json:" + std::to_string(line) + ": invalid JSON"));

  // And through the file reader, as handlift-client --profile reads it.
  const ScopedTempDir tmp("handlift_tool_files_test");
  const std::string path = tmp.File("out_of_range_profile.json");
  {
    std::ofstream f(path, std::ios::binary);
    f << text;
  }
  const grpc::Status r = ReadProfileJson(path, &p);
  EXPECT_EQ(r.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(r.error_message(), HasSubstr(path + ":" + std::to_string(line) + ": invalid JSON"));
}

}  // namespace
}  // namespace handlift::client::tool
