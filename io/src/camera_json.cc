#include "handlift/io/camera_json.h"

#include "absl/strings/str_cat.h"
#include "handlift/io/file.h"
#include "json_doc.h"

namespace handlift::io {

using internal::JsonDoc;
using internal::JsonNode;

absl::StatusOr<CameraIntrinsics> ParseCameraJson(absl::string_view content,
                                                 absl::string_view source) {
  HANDLIFT_IO_ASSIGN_OR_RETURN(const JsonDoc doc, JsonDoc::Parse(content, source));
  const JsonNode root = doc.Root();
  HANDLIFT_IO_RETURN_IF_ERROR(doc.ExpectObject(root));
  CameraIntrinsics cam;
  HANDLIFT_IO_ASSIGN_OR_RETURN(cam.fx, doc.Number(root, "fx"));
  HANDLIFT_IO_ASSIGN_OR_RETURN(cam.fy, doc.Number(root, "fy"));
  HANDLIFT_IO_ASSIGN_OR_RETURN(cam.cx, doc.Number(root, "cx"));
  HANDLIFT_IO_ASSIGN_OR_RETURN(cam.cy, doc.Number(root, "cy"));
  if (cam.fx <= 0) return doc.Error("fx", absl::StrCat("fx must be > 0 pixels, got ", cam.fx));
  if (cam.fy <= 0) return doc.Error("fy", absl::StrCat("fy must be > 0 pixels, got ", cam.fy));
  for (const char* key : {"width", "height"}) {
    if (!JsonDoc::Has(root, key)) continue;
    HANDLIFT_IO_ASSIGN_OR_RETURN(const int64_t v, doc.Integer(root, key));
    if (v < 0 || v > 1000000) {
      return doc.Error(key, absl::StrCat(key, " must be an integer in [0, 1000000], got ", v));
    }
    (key[0] == 'w' ? cam.width : cam.height) = static_cast<int>(v);
  }
  if (absl::Status s = cam.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": ", s.message()));
  }
  return cam;
}

absl::StatusOr<CameraIntrinsics> ReadCameraJson(const std::string& path) {
  HANDLIFT_IO_ASSIGN_OR_RETURN(const std::string content, ReadFile(path));
  return ParseCameraJson(content, path);
}

std::string FormatCameraJson(const CameraIntrinsics& camera) {
  nlohmann::ordered_json j;
  j["fx"] = camera.fx;
  j["fy"] = camera.fy;
  j["cx"] = camera.cx;
  j["cy"] = camera.cy;
  j["width"] = camera.width;
  j["height"] = camera.height;
  return internal::FormatJson(j, /*significant_digits=*/0);
}

absl::Status WriteCameraJson(const std::string& path, const CameraIntrinsics& camera) {
  return WriteFile(path, FormatCameraJson(camera));
}

}  // namespace handlift::io
