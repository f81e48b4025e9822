#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "handlift/io/camera_json.h"
#include "handlift/io/profile_json.h"

namespace handlift::io {
namespace {

using ::testing::HasSubstr;

void ExpectError(const absl::Status& s, const std::string& where, const std::string& reason) {
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
  EXPECT_THAT(std::string(s.message()), HasSubstr(where)) << s;
  EXPECT_THAT(std::string(s.message()), HasSubstr(reason)) << s;
}

// ---- camera ----

TEST(CameraJson, RoundTripIsExact) {
  CameraIntrinsics c;
  c.fx = 822.79041;
  c.fy = 822.79041 + 1e-9;
  c.cx = 318.47345;
  c.cy = 250.31296;
  c.width = 640;
  c.height = 480;
  absl::StatusOr<CameraIntrinsics> back = ParseCameraJson(FormatCameraJson(c), "cam.json");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->fx, c.fx);
  EXPECT_EQ(back->fy, c.fy);
  EXPECT_EQ(back->cx, c.cx);
  EXPECT_EQ(back->cy, c.cy);
  EXPECT_EQ(back->width, 640);
  EXPECT_EQ(back->height, 480);
}

TEST(CameraJson, SizeIsOptionalAndExtraFieldsAreIgnored) {
  absl::StatusOr<CameraIntrinsics> c =
      ParseCameraJson(R"({"fx": 500, "fy": 501, "cx": 320, "cy": 240, "k1": 0.1})", "c.json");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->fx, 500);
  EXPECT_EQ(c->width, 0);
  EXPECT_EQ(c->height, 0);
}

TEST(CameraJson, EveryBadInputNamesFileLineAndReason) {
  struct Case {
    const char* name;
    std::string text;
    std::string where;
    std::string reason;
  };
  const std::vector<Case> cases = {
      {"broken", "{\n  \"fx\": 500,\n  \"fy\" 500\n}", "cam.json:3:", "invalid JSON"},
      {"truncated", "{\"fx\": 500,", "cam.json:1:", "invalid JSON"},
      {"empty", "", "cam.json:1:", "invalid JSON"},
      {"not object", "[1, 2]", "cam.json:1:", "the top level must be an object"},
      {"missing fx", "{\n\"fy\": 1, \"cx\": 1, \"cy\": 1}", "cam.json:1:", "missing field 'fx'"},
      {"missing cy", "{\"fx\": 1, \"fy\": 1, \"cx\": 1}", "cam.json:1:", "missing field 'cy'"},
      {"fx string", "{\"fx\": \"500\", \"fy\": 1, \"cx\": 1, \"cy\": 1}",
       "cam.json:1:", "field 'fx' must be a number, got a string"},
      {"fx zero", "{\n \"fx\": 0,\n \"fy\": 1, \"cx\": 1, \"cy\": 1}",
       "cam.json:2:", "fx must be > 0 pixels, got 0"},
      {"fy negative", "{\"fx\": 1,\n\n \"fy\": -3, \"cx\": 1, \"cy\": 1}",
       "cam.json:3:", "fy must be > 0 pixels, got -3"},
      {"width negative", "{\"fx\": 1, \"fy\": 1, \"cx\": 1, \"cy\": 1,\n \"width\": -640}",
       "cam.json:2:", "width must be an integer in [0, 1000000]"},
      {"height fractional", "{\"fx\": 1, \"fy\": 1, \"cx\": 1, \"cy\": 1, \"height\": 2.5}",
       "cam.json:1:", "field 'height' must be an integer"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    absl::StatusOr<CameraIntrinsics> r = ParseCameraJson(c.text, "cam.json");
    ASSERT_FALSE(r.ok());
    ExpectError(r.status(), c.where, c.reason);
  }
}

TEST(CameraJson, MissingFileIsNotFound) {
  absl::StatusOr<CameraIntrinsics> r = ReadCameraJson("/nonexistent/cam.json");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("/nonexistent/cam.json"));
}

// ---- profile ----

void ExpectProfilesNear(const HandProfile& a, const HandProfile& b) {
  constexpr double kTol = 1e-12;
  EXPECT_EQ(a.handedness, b.handedness);
  EXPECT_NEAR(a.kappa_thumb, b.kappa_thumb, kTol);
  EXPECT_NEAR(a.kappa_index, b.kappa_index, kTol);
  EXPECT_NEAR(a.kappa_little, b.kappa_little, kTol);
  EXPECT_NEAR(a.lambda, b.lambda, kTol);
  EXPECT_NEAR(a.rho, b.rho, kTol);
  EXPECT_NEAR(a.palm_angle, b.palm_angle, kTol);
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < 3; ++k) {
      EXPECT_NEAR(a.bone_length[f][k], b.bone_length[f][k], kTol) << f << "," << k;
      EXPECT_NEAR(a.limits.theta_min[f][k], b.limits.theta_min[f][k], kTol) << f << "," << k;
      EXPECT_NEAR(a.limits.theta_max[f][k], b.limits.theta_max[f][k], kTol) << f << "," << k;
    }
    EXPECT_NEAR(a.rest_direction[f], b.rest_direction[f], kTol);
  }
  EXPECT_LT((a.thumb_cmc - b.thumb_cmc).norm(), kTol);
  EXPECT_LT((a.middle_mcp_offset - b.middle_mcp_offset).norm(), kTol);
  EXPECT_LT((a.ring_mcp_offset - b.ring_mcp_offset).norm(), kTol);
  EXPECT_NEAR(a.thumb_rest_tau, b.thumb_rest_tau, kTol);
  EXPECT_NEAR(a.thumb_rest_spread, b.thumb_rest_spread, kTol);
  EXPECT_NEAR(a.limits.gamma_min, b.limits.gamma_min, kTol);
  EXPECT_NEAR(a.limits.gamma_max, b.limits.gamma_max, kTol);
  EXPECT_NEAR(a.limits.tau_min, b.limits.tau_min, kTol);
  EXPECT_NEAR(a.limits.tau_max, b.limits.tau_max, kTol);
  EXPECT_NEAR(a.limits.thumb_spread_min, b.limits.thumb_spread_min, kTol);
  EXPECT_NEAR(a.limits.thumb_spread_max, b.limits.thumb_spread_max, kTol);
  EXPECT_NEAR(a.limits.thumb_plane_tilt, b.limits.thumb_plane_tilt, kTol);
}

// A profile with every field moved away from the default, so that a field
// the writer or reader forgot cannot pass unnoticed.
HandProfile Unusual(Handedness h) {
  HandProfile p = HandProfile::DefaultAdult(h);
  p.kappa_thumb *= 1.07;
  p.kappa_index *= 0.93;
  p.kappa_little *= 1.11;
  p.lambda = 0.71;
  p.rho = 0.31;
  p.palm_angle *= 1.05;
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < NumBones(f); ++k) {
      p.bone_length[f][k] *= 1 + 0.01 * (3 * f + k + 1);
      p.limits.theta_min[f][k] = -0.01 * (f + k + 1);
      p.limits.theta_max[f][k] = 1.4 + 0.02 * (f + k);
    }
    p.rest_direction[f] = 0.02 * (f - 2);
  }
  p.thumb_cmc = Eigen::Vector3d(0.021, -0.0071, 0.0033);
  p.middle_mcp_offset = Eigen::Vector2d(0.0031, -0.0007);
  p.ring_mcp_offset = Eigen::Vector2d(0.0027, 0.0011);
  p.thumb_rest_tau = 0.51;
  p.thumb_rest_spread = 0.49;
  p.limits.gamma_min = -0.25;
  p.limits.gamma_max = 0.27;
  p.limits.tau_min = -0.05;
  p.limits.tau_max = 1.4;
  p.limits.thumb_spread_min = 0.1;
  p.limits.thumb_spread_max = 1.6;
  p.limits.thumb_plane_tilt = 0.4;
  return p;
}

TEST(ProfileJson, RoundTripKeepsEveryField) {
  for (Handedness h : {Handedness::kRight, Handedness::kLeft}) {
    for (const HandProfile& p : {HandProfile::DefaultAdult(h), Unusual(h)}) {
      ASSERT_TRUE(p.Validate().ok()) << p.Validate();
      const std::string text = FormatProfileJson(p, "made by a test");
      absl::StatusOr<HandProfile> back = ParseProfileJson(text, "p.json");
      ASSERT_TRUE(back.ok()) << back.status() << "\n" << text;
      ExpectProfilesNear(p, *back);
    }
  }
}

// The comment carries an input path (`handlift calibrate`), which need not be
// UTF-8: nlohmann's dump() throws type_error 316 on invalid UTF-8, so the
// writer replaces bad bytes (U+FFFD) and the file still parses back.
TEST(ProfileJson, CommentThatIsNotUtf8IsReplacedNotThrown) {
  const HandProfile p = HandProfile::DefaultAdult(Handedness::kRight);
  std::string text;
  EXPECT_NO_THROW(text = FormatProfileJson(p, "x\xff"));
  absl::StatusOr<HandProfile> back = ParseProfileJson(text, "p.json");
  ASSERT_TRUE(back.ok()) << back.status() << "\n" << text;
  ExpectProfilesNear(p, *back);
  const nlohmann::json j = nlohmann::json::parse(text);
  EXPECT_EQ(j["comment"], "x\xEF\xBF\xBD");  // U+FFFD in UTF-8
}

// A new HandProfile field must reach the file format: this trips when the
// struct changes so that profile_json.cc, docs/formats.md and Unusual() above
// are updated with it.
TEST(ProfileJson, FormatCoversEveryHandProfileField) {
  EXPECT_EQ(sizeof(HandProfile), 592u)
      << "HandProfile changed: serialise the new field in io/src/profile_json.cc, document it "
         "in docs/formats.md, set it in Unusual() here, then update this size";
}

TEST(ProfileJson, FileIsInMillimetresAndDegrees) {
  const HandProfile p = HandProfile::DefaultAdult(Handedness::kLeft);
  const nlohmann::json j = nlohmann::json::parse(FormatProfileJson(p));
  EXPECT_EQ(j["format"], "handlift.profile");
  EXPECT_EQ(j["version"], 1);
  EXPECT_EQ(j["handedness"], "left");
  EXPECT_DOUBLE_EQ(j["kappa_index_mm"].get<double>(), 86);
  EXPECT_DOUBLE_EQ(j["palm_angle_deg"].get<double>(), 41.5);
  EXPECT_DOUBLE_EQ(j["limits"]["theta_max_deg"]["index"][0].get<double>(), 90);
  EXPECT_DOUBLE_EQ(j["limits"]["gamma_max_deg"].get<double>(), 12);
  EXPECT_EQ(j["bone_length_mm"]["thumb"].size(), 2u);
  EXPECT_EQ(j["bone_length_mm"]["index"].size(), 3u);
  EXPECT_NEAR(j["bone_length_mm"]["index"][0].get<double>(), 0.265 * 185, 1e-9);
}

// Edits the default profile's JSON and expects the reader to name the
// problem.
struct EditCase {
  const char* name;
  std::function<void(nlohmann::ordered_json*)> edit;
  std::string where;
  std::string reason;
};

TEST(ProfileJson, EveryBadInputNamesFileLineAndReason) {
  using OJ = nlohmann::ordered_json;
  const std::vector<EditCase> cases = {
      {"wrong format", [](OJ* j) { (*j)["format"] = "other"; },
       "p.json:2:", "format must be \"handlift.profile\""},
      {"version 2", [](OJ* j) { (*j)["version"] = 2; },
       "p.json:3:", "unsupported profile version 2"},
      {"unknown field", [](OJ* j) { (*j)["kapa_index_mm"] = 80; },
       "p.json:", "unknown field 'kapa_index_mm'"},
      {"unknown limit", [](OJ* j) { (*j)["limits"]["gamma_deg"] = 1; },
       "p.json:", "unknown field 'limits.gamma_deg'"},
      {"bad handedness", [](OJ* j) { (*j)["handedness"] = "both"; },
       "p.json:4:", "handedness must be \"right\" or \"left\""},
      {"negative kappa", [](OJ* j) { (*j)["kappa_index_mm"] = -86; },
       "p.json:6:", "field 'kappa_index_mm' must be > 0, got -86"},
      {"zero bone", [](OJ* j) { (*j)["bone_length_mm"]["ring"][1] = 0; },
       "p.json:", "field 'bone_length_mm.ring[1]' must be > 0"},
      {"thumb with 3 bones", [](OJ* j) { (*j)["bone_length_mm"]["thumb"].push_back(10); },
       "p.json:", "field 'bone_length_mm.thumb' must be an array of 2 numbers"},
      {"string bone", [](OJ* j) { (*j)["bone_length_mm"]["index"][2] = "20"; },
       "p.json:", "field 'bone_length_mm.index[2]' must be a finite number, got a string"},
      {"cmc 2 values",
       [](OJ* j) {
         (*j)["thumb_cmc_mm"] = {1, 2};
       },
       "p.json:", "field 'thumb_cmc_mm' must be an array of 3 numbers"},
      {"lambda < rho", [](OJ* j) { (*j)["lambda"] = 0.2; }, "p.json: ", "lambda"},
      {"theta min > max", [](OJ* j) { (*j)["limits"]["theta_min_deg"]["middle"][0] = 100; },
       "p.json:", "field 'limits.theta_min_deg.middle[0]' exceeds"},
      {"gamma out of range", [](OJ* j) { (*j)["limits"]["gamma_max_deg"] = 120; },
       "p.json: ", "gamma"},
  };
  const std::string base = FormatProfileJson(HandProfile::DefaultAdult(Handedness::kRight));
  for (const EditCase& c : cases) {
    SCOPED_TRACE(c.name);
    OJ j = OJ::parse(base);
    c.edit(&j);
    absl::StatusOr<HandProfile> r = ParseProfileJson(j.dump(2), "p.json");
    ASSERT_FALSE(r.ok());
    ExpectError(r.status(), c.where, c.reason);
  }
}

TEST(ProfileJson, EveryMissingFieldIsNamed) {
  using OJ = nlohmann::ordered_json;
  const OJ base = OJ::parse(FormatProfileJson(HandProfile::DefaultAdult(Handedness::kRight)));
  for (auto it = base.begin(); it != base.end(); ++it) {
    SCOPED_TRACE(it.key());
    OJ j = base;
    j.erase(it.key());
    absl::StatusOr<HandProfile> r = ParseProfileJson(j.dump(2), "p.json");
    ASSERT_FALSE(r.ok());
    ExpectError(r.status(), "p.json:1:", absl::StrCat("missing field '", it.key(), "'"));
  }
  for (auto it = base["limits"].begin(); it != base["limits"].end(); ++it) {
    SCOPED_TRACE(it.key());
    OJ j = base;
    j["limits"].erase(it.key());
    absl::StatusOr<HandProfile> r = ParseProfileJson(j.dump(2), "p.json");
    ASSERT_FALSE(r.ok());
    ExpectError(r.status(), "p.json:", absl::StrCat("missing field 'limits.", it.key(), "'"));
  }
  for (const char* finger : {"thumb", "index", "middle", "ring", "pinky"}) {
    OJ j = base;
    j["bone_length_mm"].erase(finger);
    absl::StatusOr<HandProfile> r = ParseProfileJson(j.dump(2), "p.json");
    ASSERT_FALSE(r.ok());
    ExpectError(r.status(), "p.json:", absl::StrCat("missing field 'bone_length_mm.", finger, "'"));
  }
}

TEST(ProfileJson, BrokenJsonGivesLineAndColumn) {
  const std::string text =
      "{\n  \"format\": \"handlift.profile\",\n  \"version\": 1,\n  \"handedness\": right\n}";
  absl::StatusOr<HandProfile> r = ParseProfileJson(text, "p.json");
  ASSERT_FALSE(r.ok());
  ExpectError(r.status(), "p.json:4:", "invalid JSON");
  // Deep nesting must not crash the line scanner.
  const std::string deep = std::string(5000, '[') + std::string(5000, ']');
  EXPECT_FALSE(ParseProfileJson(deep, "deep.json").ok());
}

}  // namespace
}  // namespace handlift::io
