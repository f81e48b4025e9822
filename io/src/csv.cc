#include "handlift/io/csv.h"

#include <sys/mman.h>

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstring>
#include <functional>
#include <memory>
#include <numeric>
#include <system_error>
#include <utility>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "handlift/io/file.h"

namespace handlift::io {
namespace {

constexpr absl::string_view kHeader2D = "frame,joint,u_px,v_px[,confidence]";
constexpr absl::string_view kHeader3D = "frame,joint,x_mm,y_mm,z_mm";

absl::string_view Trim(absl::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) {
    s.remove_suffix(1);
  }
  return s;
}

// std::from_chars for doubles, with a fast path for plain decimals
// "[-]ddd[.ddd]" of at most 15 significant digits: mantissa and 10^k are then
// exact doubles and one IEEE division rounds correctly (Clinger's fast path),
// so the result is bit-identical to from_chars, at a fraction of its cost.
std::from_chars_result FromChars(const char* p, const char* end, double* out) {
  static constexpr double kPow10[] = {1e0, 1e1, 1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                      1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15};
  const char* q = p;
  const bool neg = q < end && *q == '-';
  if (neg) ++q;
  uint64_t mantissa = 0;
  int digits = 0, frac = 0;
  const char* int_start = q;
  while (q < end && *q >= '0' && *q <= '9') {
    mantissa = mantissa * 10 + static_cast<uint64_t>(*q - '0');
    ++digits;
    ++q;
  }
  if (q == int_start) return std::from_chars(p, end, *out);
  if (q < end && *q == '.') {
    ++q;
    while (q < end && *q >= '0' && *q <= '9') {
      mantissa = mantissa * 10 + static_cast<uint64_t>(*q - '0');
      ++digits;
      ++frac;
      ++q;
    }
  }
  if (digits > 15 || (q < end && (*q == 'e' || *q == 'E'))) return std::from_chars(p, end, *out);
  const double v = static_cast<double>(mantissa) / kPow10[frac];
  *out = neg ? -v : v;
  return {q, std::errc()};
}

bool ParseInt(absl::string_view s, int64_t* out) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), *out);
  return ec == std::errc() && ptr == s.data() + s.size();
}

bool ParseDouble(absl::string_view s, double* out) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto [ptr, ec] = FromChars(s.data(), s.data() + s.size(), out);
  return ec == std::errc() && ptr == s.data() + s.size();
}

// Splits `line` at commas into at most `max` trimmed fields; returns the
// number of fields found (which may exceed `max`: the rest are not stored).
int SplitFields(absl::string_view line, absl::string_view* fields, int max) {
  int n = 0;
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    const absl::string_view f = line.substr(
        start, comma == absl::string_view::npos ? absl::string_view::npos : comma - start);
    if (n < max) fields[n] = Trim(f);
    ++n;
    if (comma == absl::string_view::npos) return n;
    start = comma + 1;
  }
}

absl::Status LineError(absl::string_view source, int line, absl::string_view reason) {
  return absl::InvalidArgumentError(absl::StrCat(source, ":", line, ": ", reason));
}

// Asks for transparent huge pages on a large fresh buffer: filling 50 MB of
// frames otherwise costs ~13k page faults, which on a VM take longer than the
// parsing itself. Harmless where THP is off.
void AdviseHugePages(const void* data, size_t bytes) {
  constexpr uintptr_t kHuge = 2u << 20;
  if (bytes < 4 * kHuge) return;
  const uintptr_t begin = (reinterpret_cast<uintptr_t>(data) + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t end = (reinterpret_cast<uintptr_t>(data) + bytes) & ~(kHuge - 1);
  if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
}

// The line of the first row of (frame, joint) in `content`, for the
// duplicate-row message (rare, so a second pass beats per-row bookkeeping).
int FirstRowLine(absl::string_view content, int64_t frame, int joint) {
  int line_no = 0;
  size_t pos = 0;
  bool header = true;
  absl::string_view f[2];
  while (pos < content.size()) {
    size_t end = content.find('\n', pos);
    if (end == absl::string_view::npos) end = content.size();
    const absl::string_view line = Trim(content.substr(pos, end - pos));
    pos = end + 1;
    ++line_no;
    if (line.empty()) continue;
    if (header) {
      header = false;
      continue;
    }
    int64_t fr = 0, j = 0;
    if (SplitFields(line, f, 2) >= 2 && ParseInt(f[0], &fr) && ParseInt(f[1], &j) && fr == frame &&
        j == joint) {
      return line_no;
    }
  }
  return 0;
}

// What differs between the 2D and 3D formats.
struct Format2D {
  using Frame = Frame2D;
  static constexpr absl::string_view kHeader = kHeader2D;
  static constexpr int kValues = 2;  // u, v
  static constexpr bool kOptionalConf = true;
  static constexpr const char* kNames[] = {"frame", "joint", "u_px", "v_px", "confidence"};
  static void Store(const double* v, int joint, float conf, Frame* f) {
    f->keypoints.Set(joint, Eigen::Vector2d(v[0], v[1]), conf);
  }
  static JointMask Present(const Frame& f) { return f.keypoints.present; }
};

struct Format3D {
  using Frame = Frame3D;
  static constexpr absl::string_view kHeader = kHeader3D;
  static constexpr int kValues = 3;
  static constexpr bool kOptionalConf = false;
  static constexpr const char* kNames[] = {"frame", "joint", "x_mm", "y_mm", "z_mm"};
  static void Store(const double* v, int joint, float /*conf*/, Frame* f) {
    // Division, not * 1e-3, so that values written in mm with few decimals
    // come back as the nearest double to the intended metres.
    f->keypoints.Set(joint, Eigen::Vector3d(v[0] / 1000.0, v[1] / 1000.0, v[2] / 1000.0));
  }
  static JointMask Present(const Frame& f) { return f.keypoints.present; }
};

template <typename Fmt>
absl::StatusOr<std::vector<typename Fmt::Frame>> ParseCsv(absl::string_view content,
                                                          absl::string_view source,
                                                          const CsvReadOptions& options) {
  using Frame = typename Fmt::Frame;
  constexpr int kMinFields = 2 + Fmt::kValues;
  constexpr int kMaxFields = kMinFields + (Fmt::kOptionalConf ? 1 : 0);

  if (content.size() >= 3 && content.substr(0, 3) == "\xEF\xBB\xBF") content.remove_prefix(3);

  std::vector<Frame> frames;
  // One allocation for the usual file: rows are >= 16 bytes, so this
  // over-estimates the frame count, and pages never touched cost nothing.
  frames.reserve(content.size() / (16 * kNumJoints) + 1);
  AdviseHugePages(frames.data(), frames.capacity() * sizeof(Frame));
  absl::flat_hash_map<int64_t, uint32_t> index;
  int64_t last_id = 0;
  auto last_index = static_cast<size_t>(-1);

  int fields_per_row = 0;  // from the header
  int line_no = 0;
  size_t pos = 0;
  absl::string_view f[kMaxFields];
  const char* const text_end = content.data() + content.size();
  while (pos < content.size()) {
    int64_t frame_id = 0, joint = 0;
    double v[Fmt::kValues];
    float conf = 1.0f;

    // Fast path for the common well-formed row "int,int,num,num[,num]\n":
    // no trimming, no splitting. Anything unusual (spaces, '+', CRLF, errors)
    // goes through the careful path below, which also words the errors.
    bool fast = false;
    if (fields_per_row != 0) {
      const char* p = content.data() + pos;
      auto r = std::from_chars(p, text_end, frame_id);
      fast = r.ec == std::errc() && r.ptr < text_end && *r.ptr == ',';
      if (fast) {
        r = std::from_chars(r.ptr + 1, text_end, joint);
        fast = r.ec == std::errc() && r.ptr < text_end && *r.ptr == ',' && joint >= 0 &&
               joint < kNumJoints;
      }
      for (int i = 0; fast && i < Fmt::kValues; ++i) {
        const auto d = FromChars(r.ptr + 1, text_end, &v[i]);
        fast = d.ec == std::errc() && std::isfinite(v[i]);
        r.ptr = d.ptr;
        if (fast && i + 1 < Fmt::kValues) fast = r.ptr < text_end && *r.ptr == ',';
      }
      if (fast && Fmt::kOptionalConf && fields_per_row == kMaxFields) {
        double c = 0;
        fast = r.ptr < text_end && *r.ptr == ',';
        if (fast) {
          const auto d = FromChars(r.ptr + 1, text_end, &c);
          fast = d.ec == std::errc() && c >= 0 && c <= 1;
          r.ptr = d.ptr;
          conf = static_cast<float>(c);
        }
      }
      if (fast && r.ptr < text_end) fast = *r.ptr == '\n';
      if (fast) {
        pos = static_cast<size_t>(r.ptr - content.data()) + 1;
        ++line_no;
      }
    }

    if (!fast) {
      size_t end = content.find('\n', pos);
      if (end == absl::string_view::npos) end = content.size();
      const absl::string_view line = Trim(content.substr(pos, end - pos));
      pos = end + 1;
      ++line_no;
      if (line.empty()) continue;

      const int n = SplitFields(line, f, kMaxFields);
      if (fields_per_row == 0) {  // the header
        bool ok = n >= kMinFields && n <= kMaxFields;
        for (int i = 0; ok && i < n; ++i) ok = f[i] == Fmt::kNames[i];
        if (!ok) {
          return LineError(source, line_no,
                           absl::StrCat("expected the header '", Fmt::kHeader, "', got '",
                                        line.substr(0, 200), "'"));
        }
        fields_per_row = n;
        continue;
      }
      if (n != fields_per_row) {
        return LineError(
            source, line_no,
            absl::StrCat("expected ", fields_per_row, " comma-separated fields, got ", n));
      }
      if (!ParseInt(f[0], &frame_id)) {
        return LineError(source, line_no,
                         absl::StrCat("frame '", f[0].substr(0, 40), "' is not an integer"));
      }
      if (!ParseInt(f[1], &joint)) {
        return LineError(source, line_no,
                         absl::StrCat("joint '", f[1].substr(0, 40), "' is not an integer"));
      }
      if (joint < 0 || joint >= kNumJoints) {
        return LineError(
            source, line_no,
            absl::StrCat("unknown joint index ", joint, " (expected 0..", kNumJoints - 1, ")"));
      }
      for (int i = 0; i < Fmt::kValues; ++i) {
        if (!ParseDouble(f[2 + i], &v[i])) {
          return LineError(
              source, line_no,
              absl::StrCat(Fmt::kNames[2 + i], " '", f[2 + i].substr(0, 40), "' is not a number"));
        }
        if (!std::isfinite(v[i])) {
          return LineError(source, line_no,
                           absl::StrCat(Fmt::kNames[2 + i], " is not finite (", f[2 + i], ")"));
        }
      }
      if (Fmt::kOptionalConf && fields_per_row == kMaxFields) {
        double c = 0;
        if (!ParseDouble(f[kMaxFields - 1], &c) || !(c >= 0 && c <= 1)) {
          return LineError(source, line_no,
                           absl::StrCat("confidence '", f[kMaxFields - 1].substr(0, 40),
                                        "' is not a number in [0, 1]"));
        }
        conf = static_cast<float>(c);
      }
    }  // !fast

    size_t k;
    if (last_index != static_cast<size_t>(-1) && frame_id == last_id) {
      k = last_index;
    } else {
      const auto [it, inserted] = index.try_emplace(frame_id, static_cast<uint32_t>(frames.size()));
      if (inserted) {
        frames.emplace_back();
        frames.back().frame = frame_id;
        frames.back().line = line_no;
      }
      k = it->second;
      last_id = frame_id;
      last_index = k;
    }
    Frame& fr = frames[k];
    const int j = static_cast<int>(joint);
    if ((Fmt::Present(fr) >> j) & 1u) {
      return LineError(
          source, line_no,
          absl::StrCat("duplicate row for frame ", frame_id, " joint ", j, " (", JointName(j),
                       "); first at line ", FirstRowLine(content, frame_id, j)));
    }
    Fmt::Store(v, j, conf, &fr);
  }
  if (fields_per_row == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(source, ":1: empty file (expected the header '", Fmt::kHeader, "')"));
  }

  if (options.required != 0) {
    for (const Frame& fr : frames) {
      const JointMask missing = options.required & ~Fmt::Present(fr);
      if (missing != 0) {
        return LineError(
            source, fr.line,
            absl::StrCat("frame ", fr.frame, " lacks required joint(s) ", DescribeJoints(missing)));
      }
    }
  }

  const auto by_id = [](const Frame& a, const Frame& b) { return a.frame < b.frame; };
  if (!std::is_sorted(frames.begin(), frames.end(), by_id)) {
    std::sort(frames.begin(), frames.end(), by_id);
  }
  return frames;
}

// Formats rows into a fixed buffer and hands full buffers to `flush`, so
// that writing a large file touches no fresh memory (page faults dominate
// otherwise on this kind of VM).
class RowWriter {
 public:
  explicit RowWriter(std::function<bool(const char*, size_t)> flush) : flush_(std::move(flush)) {}
  // Room for one row of at most kMaxRow characters.
  void BeginRow() {
    if (static_cast<size_t>(end_ - p_) < kMaxRow) Flush();
  }
  void Char(char c) { *p_++ = c; }
  void Str(absl::string_view s) {
    std::memcpy(p_, s.data(), s.size());
    p_ += s.size();
  }
  void Int(int64_t v) { p_ = std::to_chars(p_, end_, v).ptr; }
  // `zero` is half a unit in the last decimal: values below it print as 0,
  // not "-0.0000". Huge values use the shortest exact form so that a row
  // stays under kMaxRow.
  // The common case goes through integers: to_chars' exact fixed-point
  // printing is the slowest part of writing otherwise. The product is
  // rounded once, so the last digit can differ from exact decimal rounding
  // only for values within an ulp of a tie.
  void Fixed(double v, int decimals, double zero) {
    if (std::abs(v) < zero) v = 0;
    const double scaled = v * kPow10[decimals];
    if (std::abs(scaled) < 9e15) {
      int64_t q = std::llround(scaled);
      if (q < 0) {
        *p_++ = '-';
        q = -q;
      }
      const auto unit = static_cast<int64_t>(kPow10[decimals]);
      p_ = std::to_chars(p_, end_, q / unit).ptr;
      if (decimals > 0) {
        *p_++ = '.';
        int64_t r = q % unit;
        for (int d = decimals - 1; d >= 0; --d) {
          p_[d] = static_cast<char>('0' + r % 10);
          r /= 10;
        }
        p_ += decimals;
      }
    } else if (std::abs(v) < 1e15) {
      p_ = std::to_chars(p_, end_, v, std::chars_format::fixed, decimals).ptr;
    } else {
      p_ = std::to_chars(p_, end_, v).ptr;
    }
  }
  void Float(float v) { p_ = std::to_chars(p_, end_, v).ptr; }
  bool Flush() {
    ok_ = ok_ && flush_(buf_.data(), static_cast<size_t>(p_ - buf_.data()));
    p_ = buf_.data();
    return ok_;
  }
  bool ok() const { return ok_; }

  // frame + joint + 4 numbers of at most 15 + 1 + 12 digits and signs.
  static constexpr size_t kMaxRow = 256;

 private:
  static constexpr double kPow10[] = {1e0, 1e1, 1e2, 1e3,  1e4,  1e5, 1e6,
                                      1e7, 1e8, 1e9, 1e10, 1e11, 1e12};
  std::function<bool(const char*, size_t)> flush_;
  std::vector<char> buf_ = std::vector<char>(1 << 20);
  char* p_ = buf_.data();
  char* end_ = buf_.data() + buf_.size();
  bool ok_ = true;
};

int Decimals(const CsvWriteOptions& o) { return std::clamp(o.decimals, 0, 12); }

bool WantConfidence(absl::Span<const Frame2D> frames, const CsvWriteOptions& options) {
  if (options.confidence != CsvWriteOptions::Confidence::kAuto) {
    return options.confidence == CsvWriteOptions::Confidence::kAlways;
  }
  for (const Frame2D& fr : frames) {
    for (int j = 0; j < kNumJoints; ++j) {
      if (fr.keypoints.Has(j) && fr.keypoints.confidence[j] != 1.0f) return true;
    }
  }
  return false;
}

bool Write2D(absl::Span<const Frame2D> frames, const CsvWriteOptions& options, RowWriter* w) {
  const bool conf = WantConfidence(frames, options);
  const int dec = Decimals(options);
  const double zero = 0.5 * std::pow(10.0, -dec);
  w->BeginRow();
  w->Str(conf ? "frame,joint,u_px,v_px,confidence\n" : "frame,joint,u_px,v_px\n");
  for (const Frame2D& fr : frames) {
    for (int j = 0; j < kNumJoints; ++j) {
      if (!fr.keypoints.Has(j)) continue;
      w->BeginRow();
      w->Int(fr.frame);
      w->Char(',');
      w->Int(j);
      w->Char(',');
      w->Fixed(fr.keypoints.px[j].x(), dec, zero);
      w->Char(',');
      w->Fixed(fr.keypoints.px[j].y(), dec, zero);
      if (conf) {
        w->Char(',');
        w->Float(fr.keypoints.confidence[j]);
      }
      w->Char('\n');
    }
  }
  return w->Flush();
}

bool Write3D(absl::Span<const Frame3D> frames, const CsvWriteOptions& options, RowWriter* w) {
  const int dec = Decimals(options);
  const double zero = 0.5 * std::pow(10.0, -dec);
  w->BeginRow();
  w->Str("frame,joint,x_mm,y_mm,z_mm\n");
  for (const Frame3D& fr : frames) {
    for (int j = 0; j < kNumJoints; ++j) {
      if (!fr.keypoints.Has(j)) continue;
      w->BeginRow();
      w->Int(fr.frame);
      w->Char(',');
      w->Int(j);
      for (int i = 0; i < 3; ++i) {
        w->Char(',');
        w->Fixed(fr.keypoints.xyz[j][i] * 1000.0, dec, zero);
      }
      w->Char('\n');
    }
  }
  return w->Flush();
}

template <typename Frame>
absl::Status WriteCsvFile(const std::string& path, absl::Span<const Frame> frames,
                          const CsvWriteOptions& options,
                          bool (*write)(absl::Span<const Frame>, const CsvWriteOptions&,
                                        RowWriter*)) {
  absl::StatusOr<std::unique_ptr<FileWriter>> file = FileWriter::Create(path);
  if (!file.ok()) return file.status();
  RowWriter w(
      [&](const char* data, size_t n) { return (*file)->Append(absl::string_view(data, n)).ok(); });
  write(frames, options, &w);
  return (*file)->Commit();
}

}  // namespace

std::string DescribeJoints(JointMask mask) {
  std::vector<std::string> parts;
  for (int j = 0; j < kNumJoints; ++j) {
    if ((mask >> j) & 1u) parts.push_back(absl::StrCat(JointName(j), " (", j, ")"));
  }
  return absl::StrJoin(parts, ", ");
}

absl::StatusOr<std::vector<Frame2D>> ParseKeypoints2DCsv(absl::string_view content,
                                                         absl::string_view source,
                                                         const CsvReadOptions& options) {
  return ParseCsv<Format2D>(content, source, options);
}

absl::StatusOr<std::vector<Frame3D>> ParseJoints3DCsv(absl::string_view content,
                                                      absl::string_view source,
                                                      const CsvReadOptions& options) {
  return ParseCsv<Format3D>(content, source, options);
}

absl::StatusOr<std::vector<Frame2D>> ReadKeypoints2DCsv(const std::string& path,
                                                        const CsvReadOptions& options) {
  absl::StatusOr<FileContents> content = FileContents::Open(path);
  if (!content.ok()) return content.status();
  return ParseKeypoints2DCsv(content->data(), path, options);
}

absl::StatusOr<std::vector<Frame3D>> ReadJoints3DCsv(const std::string& path,
                                                     const CsvReadOptions& options) {
  absl::StatusOr<FileContents> content = FileContents::Open(path);
  if (!content.ok()) return content.status();
  return ParseJoints3DCsv(content->data(), path, options);
}

std::string FormatKeypoints2DCsv(absl::Span<const Frame2D> frames, const CsvWriteOptions& options) {
  std::string out;
  RowWriter w([&out](const char* data, size_t n) {
    out.append(data, n);
    return true;
  });
  Write2D(frames, options, &w);
  return out;
}

std::string FormatJoints3DCsv(absl::Span<const Frame3D> frames, const CsvWriteOptions& options) {
  std::string out;
  RowWriter w([&out](const char* data, size_t n) {
    out.append(data, n);
    return true;
  });
  Write3D(frames, options, &w);
  return out;
}

absl::Status WriteKeypoints2DCsv(const std::string& path, absl::Span<const Frame2D> frames,
                                 const CsvWriteOptions& options) {
  return WriteCsvFile<Frame2D>(path, frames, options, &Write2D);
}

absl::Status WriteJoints3DCsv(const std::string& path, absl::Span<const Frame3D> frames,
                              const CsvWriteOptions& options) {
  return WriteCsvFile<Frame3D>(path, frames, options, &Write3D);
}

}  // namespace handlift::io
