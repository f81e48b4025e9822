#include "handlift/io/profile_json.h"

#include <array>
#include <numbers>

#include "absl/strings/str_cat.h"
#include "handlift/io/file.h"
#include "json_doc.h"

namespace handlift::io {
namespace {

using internal::JsonDoc;
using internal::JsonNode;
using OJson = nlohmann::ordered_json;

constexpr double kMm = 1000.0;                     // metres -> millimetres
constexpr double kDeg = 180.0 / std::numbers::pi;  // radians -> degrees
constexpr std::array<const char*, kNumFingers> kFingerKeys = {"thumb", "index", "middle", "ring",
                                                              "pinky"};

OJson PerFinger(const std::array<std::array<double, 3>, kNumFingers>& v, double scale) {
  OJson j = OJson::object();
  for (int f = 0; f < kNumFingers; ++f) {
    OJson a = OJson::array();
    for (int k = 0; k < NumBones(f); ++k) a.push_back(v[f][k] * scale);
    j[kFingerKeys[f]] = a;
  }
  return j;
}

// Reads {"thumb": [2 numbers], "index": [3 numbers], ...} into `out` (scaled
// by 1/scale); entries past a finger's bone count keep their value.
absl::Status ReadPerFinger(const JsonDoc& doc, const JsonNode& parent, const char* key,
                           double scale, bool positive,
                           std::array<std::array<double, 3>, kNumFingers>* out) {
  HANDLIFT_IO_ASSIGN_OR_RETURN(const JsonNode node, doc.Member(parent, key));
  HANDLIFT_IO_RETURN_IF_ERROR(doc.OnlyKeys(node, {"thumb", "index", "middle", "ring", "pinky"}));
  for (int f = 0; f < kNumFingers; ++f) {
    const auto n = static_cast<size_t>(NumBones(f));
    HANDLIFT_IO_ASSIGN_OR_RETURN(const std::vector<double> v,
                                 doc.NumberArray(node, kFingerKeys[f], n, n));
    for (size_t k = 0; k < n; ++k) {
      if (positive && !(v[k] > 0)) {
        const std::string path = absl::StrCat(node.path, ".", kFingerKeys[f], "[", k, "]");
        return doc.Error(path, absl::StrCat("field '", path, "' must be > 0, got ", v[k]));
      }
      (*out)[f][k] = v[k] / scale;
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<double> PositiveNumber(const JsonDoc& doc, const JsonNode& obj, const char* key) {
  HANDLIFT_IO_ASSIGN_OR_RETURN(const double v, doc.Number(obj, key));
  if (!(v > 0)) {
    const std::string path = obj.path.empty() ? key : absl::StrCat(obj.path, ".", key);
    return doc.Error(path, absl::StrCat("field '", path, "' must be > 0, got ", v));
  }
  return v;
}

}  // namespace

absl::StatusOr<HandProfile> ParseProfileJson(absl::string_view content, absl::string_view source) {
  HANDLIFT_IO_ASSIGN_OR_RETURN(const JsonDoc doc, JsonDoc::Parse(content, source));
  const JsonNode root = doc.Root();
  HANDLIFT_IO_RETURN_IF_ERROR(doc.ExpectObject(root));

  // Format and version first, so that a wrong file gets the right message.
  HANDLIFT_IO_ASSIGN_OR_RETURN(const std::string format, doc.String(root, "format"));
  if (format != kProfileFormat) {
    return doc.Error("format",
                     absl::StrCat("format must be \"", kProfileFormat, "\", got \"", format, "\""));
  }
  HANDLIFT_IO_ASSIGN_OR_RETURN(const int64_t version, doc.Integer(root, "version"));
  if (version != kProfileVersion) {
    return doc.Error("version", absl::StrCat("unsupported profile version ", version,
                                             " (this build reads version ", kProfileVersion, ")"));
  }
  HANDLIFT_IO_RETURN_IF_ERROR(doc.OnlyKeys(
      root, {"format", "version", "comment", "handedness", "kappa_thumb_mm", "kappa_index_mm",
             "kappa_little_mm", "lambda", "rho", "middle_mcp_offset_mm", "ring_mcp_offset_mm",
             "palm_angle_deg", "bone_length_mm", "thumb_cmc_mm", "rest_direction_deg",
             "thumb_rest_tau_deg", "thumb_rest_spread_deg", "limits"}));
  if (JsonDoc::Has(root, "comment")) {
    HANDLIFT_IO_ASSIGN_OR_RETURN(const std::string comment, doc.String(root, "comment"));
    (void)comment;
  }

  HandProfile p;
  HANDLIFT_IO_ASSIGN_OR_RETURN(const std::string hand, doc.String(root, "handedness"));
  if (!ParseHandedness(hand, &p.handedness)) {
    return doc.Error("handedness",
                     absl::StrCat(R"(handedness must be "right" or "left", got ")", hand, "\""));
  }
  HANDLIFT_IO_ASSIGN_OR_RETURN(p.kappa_thumb, PositiveNumber(doc, root, "kappa_thumb_mm"));
  HANDLIFT_IO_ASSIGN_OR_RETURN(p.kappa_index, PositiveNumber(doc, root, "kappa_index_mm"));
  HANDLIFT_IO_ASSIGN_OR_RETURN(p.kappa_little, PositiveNumber(doc, root, "kappa_little_mm"));
  p.kappa_thumb /= kMm;
  p.kappa_index /= kMm;
  p.kappa_little /= kMm;
  HANDLIFT_IO_ASSIGN_OR_RETURN(p.lambda, doc.Number(root, "lambda"));
  HANDLIFT_IO_ASSIGN_OR_RETURN(p.rho, doc.Number(root, "rho"));
  for (const auto& [key, dst] : {std::pair{"middle_mcp_offset_mm", &p.middle_mcp_offset},
                                 std::pair{"ring_mcp_offset_mm", &p.ring_mcp_offset}}) {
    HANDLIFT_IO_ASSIGN_OR_RETURN(const std::vector<double> v, doc.NumberArray(root, key, 2, 2));
    *dst = Eigen::Vector2d(v[0], v[1]) / kMm;
  }
  HANDLIFT_IO_ASSIGN_OR_RETURN(p.palm_angle, PositiveNumber(doc, root, "palm_angle_deg"));
  p.palm_angle /= kDeg;
  p.bone_length = {};
  HANDLIFT_IO_RETURN_IF_ERROR(
      ReadPerFinger(doc, root, "bone_length_mm", kMm, /*positive=*/true, &p.bone_length));
  HANDLIFT_IO_ASSIGN_OR_RETURN(const std::vector<double> cmc,
                               doc.NumberArray(root, "thumb_cmc_mm", 3, 3));
  p.thumb_cmc = Eigen::Vector3d(cmc[0], cmc[1], cmc[2]) / kMm;
  {
    HANDLIFT_IO_ASSIGN_OR_RETURN(const JsonNode rest, doc.Member(root, "rest_direction_deg"));
    HANDLIFT_IO_RETURN_IF_ERROR(doc.OnlyKeys(rest, {"thumb", "index", "middle", "ring", "pinky"}));
    for (int f = 0; f < kNumFingers; ++f) {
      HANDLIFT_IO_ASSIGN_OR_RETURN(p.rest_direction[f], doc.Number(rest, kFingerKeys[f]));
      p.rest_direction[f] /= kDeg;
    }
  }
  HANDLIFT_IO_ASSIGN_OR_RETURN(p.thumb_rest_tau, doc.Number(root, "thumb_rest_tau_deg"));
  HANDLIFT_IO_ASSIGN_OR_RETURN(p.thumb_rest_spread, doc.Number(root, "thumb_rest_spread_deg"));
  p.thumb_rest_tau /= kDeg;
  p.thumb_rest_spread /= kDeg;

  HANDLIFT_IO_ASSIGN_OR_RETURN(const JsonNode lim, doc.Member(root, "limits"));
  HANDLIFT_IO_RETURN_IF_ERROR(doc.OnlyKeys(
      lim,
      {"theta_min_deg", "theta_max_deg", "gamma_min_deg", "gamma_max_deg", "tau_min_deg",
       "tau_max_deg", "thumb_spread_min_deg", "thumb_spread_max_deg", "thumb_plane_tilt_deg"}));
  ModelLimits& l = p.limits;
  HANDLIFT_IO_RETURN_IF_ERROR(
      ReadPerFinger(doc, lim, "theta_min_deg", kDeg, /*positive=*/false, &l.theta_min));
  HANDLIFT_IO_RETURN_IF_ERROR(
      ReadPerFinger(doc, lim, "theta_max_deg", kDeg, /*positive=*/false, &l.theta_max));
  const std::array<std::pair<const char*, double*>, 7> scalars = {{
      {"gamma_min_deg", &l.gamma_min},
      {"gamma_max_deg", &l.gamma_max},
      {"tau_min_deg", &l.tau_min},
      {"tau_max_deg", &l.tau_max},
      {"thumb_spread_min_deg", &l.thumb_spread_min},
      {"thumb_spread_max_deg", &l.thumb_spread_max},
      {"thumb_plane_tilt_deg", &l.thumb_plane_tilt},
  }};
  for (const auto& [key, dst] : scalars) {
    HANDLIFT_IO_ASSIGN_OR_RETURN(*dst, doc.Number(lim, key));
    *dst /= kDeg;
  }
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < NumBones(f); ++k) {
      if (l.theta_min[f][k] > l.theta_max[f][k]) {
        const std::string path = absl::StrCat("limits.theta_min_deg.", kFingerKeys[f], "[", k, "]");
        return doc.Error(path, absl::StrCat("field '", path,
                                            "' exceeds the matching limits.theta_max_deg entry"));
      }
    }
  }

  if (absl::Status s = p.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": ", s.message()));
  }
  return p;
}

absl::StatusOr<HandProfile> ReadProfileJson(const std::string& path) {
  HANDLIFT_IO_ASSIGN_OR_RETURN(const std::string content, ReadFile(path));
  return ParseProfileJson(content, path);
}

std::string FormatProfileJson(const HandProfile& p, absl::string_view comment) {
  OJson j;
  j["format"] = std::string(kProfileFormat);
  j["version"] = kProfileVersion;
  if (!comment.empty()) j["comment"] = std::string(comment);
  j["handedness"] = std::string(HandednessName(p.handedness));
  j["kappa_thumb_mm"] = p.kappa_thumb * kMm;
  j["kappa_index_mm"] = p.kappa_index * kMm;
  j["kappa_little_mm"] = p.kappa_little * kMm;
  j["lambda"] = p.lambda;
  j["rho"] = p.rho;
  j["middle_mcp_offset_mm"] = {p.middle_mcp_offset.x() * kMm, p.middle_mcp_offset.y() * kMm};
  j["ring_mcp_offset_mm"] = {p.ring_mcp_offset.x() * kMm, p.ring_mcp_offset.y() * kMm};
  j["palm_angle_deg"] = p.palm_angle * kDeg;
  j["bone_length_mm"] = PerFinger(p.bone_length, kMm);
  j["thumb_cmc_mm"] = {p.thumb_cmc.x() * kMm, p.thumb_cmc.y() * kMm, p.thumb_cmc.z() * kMm};
  OJson rest = OJson::object();
  for (int f = 0; f < kNumFingers; ++f) rest[kFingerKeys[f]] = p.rest_direction[f] * kDeg;
  j["rest_direction_deg"] = rest;
  j["thumb_rest_tau_deg"] = p.thumb_rest_tau * kDeg;
  j["thumb_rest_spread_deg"] = p.thumb_rest_spread * kDeg;
  const ModelLimits& l = p.limits;
  OJson lim;
  lim["theta_min_deg"] = PerFinger(l.theta_min, kDeg);
  lim["theta_max_deg"] = PerFinger(l.theta_max, kDeg);
  lim["gamma_min_deg"] = l.gamma_min * kDeg;
  lim["gamma_max_deg"] = l.gamma_max * kDeg;
  lim["tau_min_deg"] = l.tau_min * kDeg;
  lim["tau_max_deg"] = l.tau_max * kDeg;
  lim["thumb_spread_min_deg"] = l.thumb_spread_min * kDeg;
  lim["thumb_spread_max_deg"] = l.thumb_spread_max * kDeg;
  lim["thumb_plane_tilt_deg"] = l.thumb_plane_tilt * kDeg;
  j["limits"] = lim;
  return internal::FormatJson(j, /*significant_digits=*/12);
}

absl::Status WriteProfileJson(const std::string& path, const HandProfile& profile,
                              absl::string_view comment) {
  return WriteFile(path, FormatProfileJson(profile, comment));
}

}  // namespace handlift::io
