#include "tool_files.h"

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <numbers>
#include <optional>
#include <sstream>
#include <string_view>

#include <nlohmann/json.hpp>

namespace handlift::client::tool {
namespace {

using Json = nlohmann::json;

grpc::Status Invalid(const std::string& message) {
  return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, message);
}
grpc::Status LineError(const std::string& source, int line, const std::string& reason) {
  return Invalid(source + ":" + std::to_string(line) + ": " + reason);
}

grpc::Status ReadWholeFile(const std::string& path, std::string* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return grpc::Status(
        errno == ENOENT ? grpc::StatusCode::NOT_FOUND : grpc::StatusCode::INVALID_ARGUMENT,
        path + ": cannot open: " + std::strerror(errno));
  }
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return Invalid(path + ": read error");
  *out = ss.str();
  return grpc::Status::OK;
}

std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) {
    s.remove_suffix(1);
  }
  return s;
}

// A JSON integer, or a number with no fractional part (640.0), as io's
// JsonDoc::Integer reads it: the tool and `handlift` accept the same files.
std::optional<int64_t> JsonInteger(const Json& v) {
  if (v.is_number_unsigned()) {
    if (v.get<uint64_t>() > static_cast<uint64_t>(INT64_MAX)) return std::nullopt;
    return static_cast<int64_t>(v.get<uint64_t>());
  }
  if (v.is_number_integer()) return v.get<int64_t>();
  if (v.is_number_float()) {
    const double d = v.get<double>();
    if (std::isfinite(d) && d == std::floor(d) && std::abs(d) < 9e15) {
      return static_cast<int64_t>(d);
    }
  }
  return std::nullopt;
}

bool ParseInt(std::string_view s, int64_t* out) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), *out);
  return ec == std::errc() && ptr == s.data() + s.size();
}

// std::from_chars rounds correctly, so this reads the same doubles as
// handlift_io (whose fast path is bit-identical to from_chars).
bool ParseDouble(std::string_view s, double* out) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), *out);
  return ec == std::errc() && ptr == s.data() + s.size();
}

std::vector<std::string_view> Split(std::string_view line) {
  std::vector<std::string_view> fields;
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    fields.push_back(Trim(line.substr(
        start, comma == std::string_view::npos ? std::string_view::npos : comma - start)));
    if (comma == std::string_view::npos) return fields;
    start = comma + 1;
  }
}

std::string JointList(uint32_t missing) {
  std::string s;
  for (int j = 0; j < kNumJoints; ++j) {
    if (!((missing >> j) & 1u)) continue;
    if (!s.empty()) s.append(", ");
    s.append(std::to_string(j));
  }
  return s;
}

// Walks the rows of a keypoint CSV: `row(line_no, fields)` for each data row
// after the header has been checked against `headers` (index of the match
// in *header_index).
template <typename RowFn>
grpc::Status ForEachRow(const std::string& content, const std::string& source,
                        const std::vector<std::string>& headers, const std::string& expected,
                        size_t* header_index, RowFn row) {
  std::string_view text(content);
  if (text.size() >= 3 && text.substr(0, 3) == "\xEF\xBB\xBF") text.remove_prefix(3);
  size_t pos = 0;
  int line_no = 0;
  bool header = true;
  while (pos < text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    const std::string_view line = Trim(text.substr(pos, end - pos));
    pos = end + 1;
    ++line_no;
    if (line.empty()) continue;
    std::vector<std::string_view> fields = Split(line);
    if (header) {
      header = false;
      std::string normalized;
      for (size_t i = 0; i < fields.size(); ++i) {
        if (i > 0) normalized.push_back(',');
        normalized.append(fields[i]);
      }
      const auto it = std::find(headers.begin(), headers.end(), normalized);
      if (it == headers.end()) {
        return LineError(source, line_no,
                         "expected the header '" + expected + "', got '" + std::string(line) + "'");
      }
      *header_index = static_cast<size_t>(it - headers.begin());
      continue;
    }
    if (grpc::Status s = row(line_no, fields); !s.ok()) return s;
  }
  if (header) return LineError(source, 1, "empty file (expected the header '" + expected + "')");
  return grpc::Status::OK;
}

// Frame id, joint and `n` finite numbers from a row.
grpc::Status ParseRow(const std::string& source, int line_no,
                      const std::vector<std::string_view>& f, size_t n, int64_t* frame, int* joint,
                      const char* const* names, double* values) {
  if (f.size() != 2 + n) {
    return LineError(
        source, line_no,
        "expected " + std::to_string(2 + n) + " fields, got " + std::to_string(f.size()));
  }
  if (!ParseInt(f[0], frame)) {
    return LineError(source, line_no, "frame '" + std::string(f[0]) + "' is not an integer");
  }
  int64_t j = 0;
  if (!ParseInt(f[1], &j) || j < 0 || j >= kNumJoints) {
    return LineError(source, line_no,
                     "joint '" + std::string(f[1]) + "' is not a MediaPipe joint index 0..20");
  }
  *joint = static_cast<int>(j);
  for (size_t i = 0; i < n; ++i) {
    if (!ParseDouble(f[2 + i], &values[i]) || !std::isfinite(values[i])) {
      return LineError(
          source, line_no,
          std::string(names[i]) + " '" + std::string(f[2 + i]) + "' is not a finite number");
    }
  }
  return grpc::Status::OK;
}

// Fixed-point with `4` decimals the way handlift_io prints: one rounding of
// v * 1e4 to an integer, and |v| below half a unit printed as 0.
void AppendFixed4(double v, std::string* out) {
  if (std::abs(v) < 0.5e-4) v = 0;
  const double scaled = v * 1e4;
  char buf[64];
  if (std::abs(scaled) < 9e15) {
    int64_t q = std::llround(scaled);
    const bool neg = q < 0;
    if (neg) q = -q;
    std::snprintf(buf, sizeof(buf), "%s%lld.%04lld", neg ? "-" : "",
                  static_cast<long long>(q / 10000), static_cast<long long>(q % 10000));
  } else {
    std::snprintf(buf, sizeof(buf), "%.4f", v);
  }
  out->append(buf);
}

// The 1-based line of byte `byte` of `content`.
int LineOfByte(const std::string& content, size_t byte) {
  byte = std::min(byte, content.size());
  return 1 + static_cast<int>(
                 std::count(content.begin(), content.begin() + static_cast<long>(byte), '\n'));
}

// The 1-based line of the first occurrence of "key" in a JSON text (for
// messages about a field; 1 if it does not occur).
int LineOfKey(const std::string& content, const std::string& key) {
  const size_t at = content.find("\"" + key + "\"");
  return at == std::string::npos ? 1 : LineOfByte(content, at);
}

// A SAX pass that only records where parsing fails: nlohmann's out_of_range
// (406, a number beyond double's range) carries no position, the SAX
// interface's parse_error() does.
class FailurePosition final : public nlohmann::json_sax<Json> {
 public:
  bool null() override { return true; }
  bool boolean(bool) override { return true; }
  bool number_integer(number_integer_t) override { return true; }
  bool number_unsigned(number_unsigned_t) override { return true; }
  bool number_float(number_float_t, const string_t&) override { return true; }
  bool string(string_t&) override { return true; }
  bool binary(binary_t&) override { return true; }
  bool start_object(std::size_t) override { return true; }
  bool key(string_t&) override { return true; }
  bool end_object() override { return true; }
  bool start_array(std::size_t) override { return true; }
  bool end_array() override { return true; }
  bool parse_error(std::size_t position, const std::string&,
                   const nlohmann::detail::exception&) override {
    position_ = position;
    return false;
  }
  std::optional<size_t> position() const { return position_; }

 private:
  std::optional<size_t> position_;
};

grpc::Status ParseJson(const std::string& content, const std::string& source, Json* out) {
  try {
    *out = Json::parse(content);
  } catch (const Json::parse_error& e) {
    return LineError(source, LineOfByte(content, e.byte), std::string("invalid JSON: ") + e.what());
  } catch (const std::exception& e) {
    // Not a syntax error: e.g. out_of_range (a number beyond double's
    // range). Nothing may escape: the line, if a SAX pass finds it.
    std::optional<size_t> position;
    try {
      FailurePosition sax;
      Json::sax_parse(content, &sax);
      position = sax.position();
    } catch (const std::exception&) {
    }
    const std::string why = std::string("invalid JSON: ") + e.what();
    if (position.has_value()) return LineError(source, LineOfByte(content, *position), why);
    return Invalid(source + ": " + why);
  }
  if (!out->is_object()) return LineError(source, 1, "expected a JSON object");
  return grpc::Status::OK;
}

// Field access with "file:line: field 'a.b' ..." messages.
class Fields {
 public:
  Fields(const std::string& content, const std::string& source)
      : content_(content), source_(source) {}

  grpc::Status Error(const std::string& path, const std::string& leaf,
                     const std::string& why) const {
    return LineError(source_, LineOfKey(content_, leaf), "field '" + path + "' " + why);
  }

  grpc::Status Member(const Json& obj, const std::string& parent, const std::string& key,
                      const Json** out) const {
    const std::string path = parent.empty() ? key : parent + "." + key;
    const auto it = obj.find(key);
    if (it == obj.end()) {
      return LineError(source_, 1, "field '" + path + "' is required");
    }
    *out = &*it;
    return grpc::Status::OK;
  }

  grpc::Status Number(const Json& obj, const std::string& parent, const std::string& key,
                      double* out) const {
    const Json* v = nullptr;
    if (grpc::Status s = Member(obj, parent, key, &v); !s.ok()) return s;
    const std::string path = parent.empty() ? key : parent + "." + key;
    if (!v->is_number()) return Error(path, key, "must be a number");
    *out = v->get<double>();
    if (!std::isfinite(*out)) return Error(path, key, "must be finite");
    return grpc::Status::OK;
  }

  grpc::Status NumberArray(const Json& obj, const std::string& parent, const std::string& key,
                           size_t n, std::vector<double>* out) const {
    const Json* v = nullptr;
    if (grpc::Status s = Member(obj, parent, key, &v); !s.ok()) return s;
    const std::string path = parent.empty() ? key : parent + "." + key;
    if (!v->is_array() || v->size() != n) {
      return Error(path, key, "must be an array of " + std::to_string(n) + " numbers");
    }
    out->clear();
    for (const Json& e : *v) {
      if (!e.is_number() || !std::isfinite(e.get<double>())) {
        return Error(path, key, "must hold finite numbers only");
      }
      out->push_back(e.get<double>());
    }
    return grpc::Status::OK;
  }

  grpc::Status OnlyKeys(const Json& obj, const std::string& path,
                        const std::vector<std::string>& allowed) const {
    if (!obj.is_object()) {
      return LineError(source_, 1, "field '" + path + "' must be an object");
    }
    for (auto it = obj.begin(); it != obj.end(); ++it) {
      if (std::find(allowed.begin(), allowed.end(), it.key()) == allowed.end()) {
        const std::string p = path.empty() ? it.key() : path + "." + it.key();
        return LineError(source_, LineOfKey(content_, it.key()), "unknown field '" + p + "'");
      }
    }
    return grpc::Status::OK;
  }

 private:
  const std::string& content_;
  const std::string& source_;
};

constexpr std::array<const char*, 5> kFingers = {"thumb", "index", "middle", "ring", "pinky"};
constexpr double kMm = 1000.0;                     // as handlift_io divides
constexpr double kDeg = 180.0 / std::numbers::pi;  // as handlift_io divides
int NumBones(int finger) { return finger == 0 ? 2 : 3; }

// {"thumb": [2], "index": [3], ...} -> 15 values (3 * finger + k, thumb's
// third 0), each divided by `scale`.
grpc::Status PerFinger(const Fields& fields, const Json& parent, const std::string& parent_path,
                       const std::string& key, double scale, bool positive,
                       google::protobuf::RepeatedField<double>* out) {
  const Json* node = nullptr;
  if (grpc::Status s = fields.Member(parent, parent_path, key, &node); !s.ok()) return s;
  const std::string path = parent_path.empty() ? key : parent_path + "." + key;
  if (grpc::Status s = fields.OnlyKeys(*node, path, {"thumb", "index", "middle", "ring", "pinky"});
      !s.ok()) {
    return s;
  }
  out->Clear();
  for (int f = 0; f < 5; ++f) {
    std::vector<double> v;
    if (grpc::Status s = fields.NumberArray(*node, path, kFingers[f], NumBones(f), &v); !s.ok()) {
      return s;
    }
    for (int k = 0; k < 3; ++k) {
      if (k < NumBones(f) && positive && !(v[k] > 0)) {
        return fields.Error(path + "." + kFingers[f] + "[" + std::to_string(k) + "]", kFingers[f],
                            "must be > 0, got " + std::to_string(v[k]));
      }
      out->Add(k < NumBones(f) ? v[k] / scale : 0.0);
    }
  }
  return grpc::Status::OK;
}

}  // namespace

grpc::Status ParseKeypoints2DCsv(const std::string& content, const std::string& source,
                                 bool require_11, std::vector<KeypointFrame>* out) {
  static const char* const kNames[] = {"u_px", "v_px", "confidence"};
  std::map<int64_t, KeypointFrame> frames;
  std::map<int64_t, uint32_t> masks;
  size_t header = 0;
  grpc::Status s = ForEachRow(
      content, source, {"frame,joint,u_px,v_px", "frame,joint,u_px,v_px,confidence"},
      "frame,joint,u_px,v_px[,confidence]", &header,
      [&](int line_no, const std::vector<std::string_view>& f) -> grpc::Status {
        const size_t n = header == 0 ? 2 : 3;
        int64_t frame = 0;
        int joint = 0;
        double v[3] = {0, 0, 1};
        if (grpc::Status e = ParseRow(source, line_no, f, n, &frame, &joint, kNames, v); !e.ok()) {
          return e;
        }
        if (n == 3 && !(v[2] >= 0 && v[2] <= 1)) {
          return LineError(source, line_no,
                           "confidence " + std::string(f[4]) + " is not in [0, 1]");
        }
        uint32_t& mask = masks[frame];
        if ((mask >> joint) & 1u) {
          return LineError(source, line_no,
                           "frame " + std::to_string(frame) + " lists joint " +
                               std::to_string(joint) + " twice");
        }
        mask |= 1u << joint;
        KeypointFrame& kf = frames[frame];
        if (kf.keypoints.empty()) {
          kf.frame = frame;
          kf.line = line_no;
        }
        Keypoint k;
        k.joint = static_cast<uint32_t>(joint);
        k.u_px = v[0];
        k.v_px = v[1];
        if (n == 3) k.confidence = static_cast<float>(v[2]);
        kf.keypoints.push_back(k);
        return grpc::Status::OK;
      });
  if (!s.ok()) return s;
  out->clear();
  out->reserve(frames.size());
  for (auto& [id, kf] : frames) {
    if (require_11) {
      uint32_t missing = 0;
      for (int j : kRequiredJoints) {
        if (!((masks[id] >> j) & 1u)) missing |= 1u << j;
      }
      if (missing != 0) {
        return LineError(
            source, kf.line,
            "frame " + std::to_string(id) + " lacks required joint(s) " + JointList(missing));
      }
    }
    std::sort(kf.keypoints.begin(), kf.keypoints.end(),
              [](const Keypoint& a, const Keypoint& b) { return a.joint < b.joint; });
    out->push_back(std::move(kf));
  }
  return grpc::Status::OK;
}

grpc::Status ReadKeypoints2DCsv(const std::string& path, bool require_11,
                                std::vector<KeypointFrame>* out) {
  std::string content;
  if (grpc::Status s = ReadWholeFile(path, &content); !s.ok()) return s;
  return ParseKeypoints2DCsv(content, path, require_11, out);
}

grpc::Status ParseJoints3DCsv(const std::string& content, const std::string& source,
                              bool require_all, std::vector<JointFrame>* out) {
  static const char* const kNames[] = {"x_mm", "y_mm", "z_mm"};
  std::map<int64_t, JointFrame> frames;
  size_t header = 0;
  grpc::Status s = ForEachRow(
      content, source, {"frame,joint,x_mm,y_mm,z_mm"}, "frame,joint,x_mm,y_mm,z_mm", &header,
      [&](int line_no, const std::vector<std::string_view>& f) -> grpc::Status {
        int64_t frame = 0;
        int joint = 0;
        double v[3];
        if (grpc::Status e = ParseRow(source, line_no, f, 3, &frame, &joint, kNames, v); !e.ok()) {
          return e;
        }
        JointFrame& jf = frames[frame];
        if (jf.mask == 0) {
          jf.frame = frame;
          jf.line = line_no;
        }
        if ((jf.mask >> joint) & 1u) {
          return LineError(source, line_no,
                           "frame " + std::to_string(frame) + " lists joint " +
                               std::to_string(joint) + " twice");
        }
        jf.mask |= 1u << joint;
        // Division, as handlift_io does, so both read the same metres.
        jf.joints_m[joint] = {v[0] / kMm, v[1] / kMm, v[2] / kMm};
        return grpc::Status::OK;
      });
  if (!s.ok()) return s;
  out->clear();
  out->reserve(frames.size());
  constexpr uint32_t kAll = (1u << kNumJoints) - 1;
  for (auto& [id, jf] : frames) {
    if (require_all && jf.mask != kAll) {
      return LineError(source, jf.line,
                       "frame " + std::to_string(id) + " lacks joint(s) " +
                           JointList(kAll & ~jf.mask) + " (all 21 are needed)");
    }
    out->push_back(jf);
  }
  return grpc::Status::OK;
}

grpc::Status ReadJoints3DCsv(const std::string& path, bool require_all,
                             std::vector<JointFrame>* out) {
  std::string content;
  if (grpc::Status s = ReadWholeFile(path, &content); !s.ok()) return s;
  return ParseJoints3DCsv(content, path, require_all, out);
}

std::string FormatJoints3DCsv(const std::vector<JointFrame>& frames) {
  std::string out = "frame,joint,x_mm,y_mm,z_mm\n";
  out.reserve(out.size() + frames.size() * kNumJoints * 40);
  for (const JointFrame& f : frames) {
    for (int j = 0; j < kNumJoints; ++j) {
      if (!((f.mask >> j) & 1u)) continue;
      out += std::to_string(f.frame);
      out += ',';
      out += std::to_string(j);
      for (double v : {f.joints_m[j].x, f.joints_m[j].y, f.joints_m[j].z}) {
        out += ',';
        AppendFixed4(v * kMm, &out);
      }
      out += '\n';
    }
  }
  return out;
}

grpc::Status WriteFile(const std::string& path, const std::string& content) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) return Invalid(path + ": cannot write: " + std::strerror(errno));
    f.write(content.data(), static_cast<std::streamsize>(content.size()));
    f.flush();
    if (!f) {
      std::remove(tmp.c_str());
      return Invalid(path + ": write failed: " + std::strerror(errno));
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    std::remove(tmp.c_str());
    return Invalid(path + ": cannot replace: " + why);
  }
  return grpc::Status::OK;
}

grpc::Status ParseCameraJson(const std::string& content, const std::string& source,
                             CameraIntrinsics* out) {
  Json j;
  if (grpc::Status s = ParseJson(content, source, &j); !s.ok()) return s;
  const Fields fields(content, source);
  CameraIntrinsics c;
  for (auto [key, dst] : {std::pair{"fx", &c.fx}, std::pair{"fy", &c.fy}, std::pair{"cx", &c.cx},
                          std::pair{"cy", &c.cy}}) {
    if (grpc::Status s = fields.Number(j, "", key, dst); !s.ok()) return s;
  }
  if (!(c.fx > 0)) return fields.Error("fx", "fx", "must be > 0 pixels");
  if (!(c.fy > 0)) return fields.Error("fy", "fy", "must be > 0 pixels");
  for (auto [key, dst] : {std::pair{"width", &c.width}, std::pair{"height", &c.height}}) {
    const auto it = j.find(key);
    if (it == j.end()) continue;
    const std::optional<int64_t> n = JsonInteger(*it);
    if (!n || *n < 0 || *n > 1000000) {
      return fields.Error(key, key, "must be an integer in [0, 1000000]");
    }
    *dst = static_cast<uint32_t>(*n);
  }
  *out = c;
  return grpc::Status::OK;
}

grpc::Status ReadCameraJson(const std::string& path, CameraIntrinsics* out) {
  std::string content;
  if (grpc::Status s = ReadWholeFile(path, &content); !s.ok()) return s;
  return ParseCameraJson(content, path, out);
}

grpc::Status ParseProfileJson(const std::string& content, const std::string& source,
                              v1::Profile* out) {
  Json j;
  if (grpc::Status s = ParseJson(content, source, &j); !s.ok()) return s;
  const Fields fields(content, source);
  const Json* v = nullptr;
  if (grpc::Status s = fields.Member(j, "", "format", &v); !s.ok()) return s;
  if (!v->is_string() || v->get<std::string>() != "handlift.profile") {
    return fields.Error("format", "format", "must be \"handlift.profile\"");
  }
  if (grpc::Status s = fields.Member(j, "", "version", &v); !s.ok()) return s;
  if (JsonInteger(*v) != 1) {
    return fields.Error("version", "version", "must be 1 (this build reads version 1)");
  }
  if (grpc::Status s = fields.OnlyKeys(
          j, "",
          {"format", "version", "comment", "handedness", "kappa_thumb_mm", "kappa_index_mm",
           "kappa_little_mm", "lambda", "rho", "middle_mcp_offset_mm", "ring_mcp_offset_mm",
           "palm_angle_deg", "bone_length_mm", "thumb_cmc_mm", "rest_direction_deg",
           "thumb_rest_tau_deg", "thumb_rest_spread_deg", "limits"});
      !s.ok()) {
    return s;
  }
  v1::Profile p;
  p.set_schema_version(1);
  if (grpc::Status s = fields.Member(j, "", "handedness", &v); !s.ok()) return s;
  if (v->is_string() && v->get<std::string>() == "right") {
    p.set_handedness(v1::HANDEDNESS_RIGHT);
  } else if (v->is_string() && v->get<std::string>() == "left") {
    p.set_handedness(v1::HANDEDNESS_LEFT);
  } else {
    return fields.Error("handedness", "handedness", "must be \"right\" or \"left\"");
  }
  double x = 0;
  const auto positive = [&](const char* key, double scale, void (v1::Profile::*set)(double)) {
    if (grpc::Status s = fields.Number(j, "", key, &x); !s.ok()) return s;
    if (!(x > 0)) return fields.Error(key, key, "must be > 0");
    (p.*set)(x / scale);
    return grpc::Status::OK;
  };
  if (auto s = positive("kappa_thumb_mm", kMm, &v1::Profile::set_kappa_thumb_m); !s.ok()) return s;
  if (auto s = positive("kappa_index_mm", kMm, &v1::Profile::set_kappa_index_m); !s.ok()) return s;
  if (auto s = positive("kappa_little_mm", kMm, &v1::Profile::set_kappa_little_m); !s.ok())
    return s;
  if (auto s = fields.Number(j, "", "lambda", &x); !s.ok()) return s;
  p.set_lambda(x);
  if (auto s = fields.Number(j, "", "rho", &x); !s.ok()) return s;
  p.set_rho(x);
  for (auto [key, field] : {std::pair{"middle_mcp_offset_mm", p.mutable_middle_mcp_offset_m()},
                            std::pair{"ring_mcp_offset_mm", p.mutable_ring_mcp_offset_m()}}) {
    std::vector<double> offset;
    if (auto s = fields.NumberArray(j, "", key, 2, &offset); !s.ok()) return s;
    for (double o : offset) field->Add(o / kMm);
  }
  if (auto s = positive("palm_angle_deg", kDeg, &v1::Profile::set_palm_angle_rad); !s.ok())
    return s;
  if (auto s = PerFinger(fields, j, "", "bone_length_mm", kMm, true, p.mutable_bone_length_m());
      !s.ok()) {
    return s;
  }
  std::vector<double> cmc;
  if (auto s = fields.NumberArray(j, "", "thumb_cmc_mm", 3, &cmc); !s.ok()) return s;
  p.mutable_thumb_cmc_m()->set_x(cmc[0] / kMm);
  p.mutable_thumb_cmc_m()->set_y(cmc[1] / kMm);
  p.mutable_thumb_cmc_m()->set_z(cmc[2] / kMm);
  {
    const Json* rest = nullptr;
    if (auto s = fields.Member(j, "", "rest_direction_deg", &rest); !s.ok()) return s;
    if (auto s = fields.OnlyKeys(*rest, "rest_direction_deg",
                                 {"thumb", "index", "middle", "ring", "pinky"});
        !s.ok()) {
      return s;
    }
    for (const char* finger : kFingers) {
      if (auto s = fields.Number(*rest, "rest_direction_deg", finger, &x); !s.ok()) return s;
      p.add_rest_direction_rad(x / kDeg);
    }
  }
  if (auto s = fields.Number(j, "", "thumb_rest_tau_deg", &x); !s.ok()) return s;
  p.set_thumb_rest_tau_rad(x / kDeg);
  if (auto s = fields.Number(j, "", "thumb_rest_spread_deg", &x); !s.ok()) return s;
  p.set_thumb_rest_spread_rad(x / kDeg);

  const Json* lim = nullptr;
  if (auto s = fields.Member(j, "", "limits", &lim); !s.ok()) return s;
  if (auto s = fields.OnlyKeys(
          *lim, "limits",
          {"theta_min_deg", "theta_max_deg", "gamma_min_deg", "gamma_max_deg", "tau_min_deg",
           "tau_max_deg", "thumb_spread_min_deg", "thumb_spread_max_deg", "thumb_plane_tilt_deg"});
      !s.ok()) {
    return s;
  }
  v1::ModelLimits* l = p.mutable_limits();
  if (auto s = PerFinger(fields, *lim, "limits", "theta_min_deg", kDeg, false,
                         l->mutable_theta_min_rad());
      !s.ok()) {
    return s;
  }
  if (auto s = PerFinger(fields, *lim, "limits", "theta_max_deg", kDeg, false,
                         l->mutable_theta_max_rad());
      !s.ok()) {
    return s;
  }
  const std::array<std::pair<const char*, void (v1::ModelLimits::*)(double)>, 7> scalars = {{
      {"gamma_min_deg", &v1::ModelLimits::set_gamma_min_rad},
      {"gamma_max_deg", &v1::ModelLimits::set_gamma_max_rad},
      {"tau_min_deg", &v1::ModelLimits::set_tau_min_rad},
      {"tau_max_deg", &v1::ModelLimits::set_tau_max_rad},
      {"thumb_spread_min_deg", &v1::ModelLimits::set_thumb_spread_min_rad},
      {"thumb_spread_max_deg", &v1::ModelLimits::set_thumb_spread_max_rad},
      {"thumb_plane_tilt_deg", &v1::ModelLimits::set_thumb_plane_tilt_rad},
  }};
  for (const auto& [key, set] : scalars) {
    if (auto s = fields.Number(*lim, "limits", key, &x); !s.ok()) return s;
    (l->*set)(x / kDeg);
  }
  for (int i = 0; i < 15; ++i) {
    if (l->theta_min_rad(i) > l->theta_max_rad(i)) {
      return fields.Error("limits.theta_min_deg." + std::string(kFingers[i / 3]) + "[" +
                              std::to_string(i % 3) + "]",
                          "theta_min_deg", "exceeds the matching limits.theta_max_deg entry");
    }
  }
  *out = std::move(p);
  return grpc::Status::OK;
}

grpc::Status ReadProfileJson(const std::string& path, v1::Profile* out) {
  std::string content;
  if (grpc::Status s = ReadWholeFile(path, &content); !s.ok()) return s;
  return ParseProfileJson(content, path, out);
}

}  // namespace handlift::client::tool
