// Keypoint CSV files (docs/formats.md).
//
//   2D: header `frame,joint,u_px,v_px[,confidence]`, pixels.
//   3D: header `frame,joint,x_mm,y_mm,z_mm`, camera frame (OpenCV axes),
//       MILLIMETRES in the file; the in-memory types hold METRES. This is the
//       only place the two meet.
//
// Rows may come in any order; readers group them by frame id and return the
// frames sorted by it. Every reader error is InvalidArgument (NotFound for a
// missing file) with a message "<source>:<line>: <reason>". Nothing throws.
//
// The readers take the whole file at once and parse it with std::from_chars:
// 100k frames x 21 joints read in a fraction of a second.
#ifndef HANDLIFT_IO_CSV_H_
#define HANDLIFT_IO_CSV_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/types/span.h"
#include "handlift/core/joints.h"
#include "handlift/core/lifter.h"
#include "handlift/core/skeleton_fit.h"

namespace handlift::io {

// One frame of a 2D keypoint file.
struct Frame2D {
  int64_t frame = 0;  // the file's frame id
  int line = 0;       // 1-based line of the frame's first row (0: not from a file)
  Keypoints2D keypoints;
};

// One frame of a 3D joint file (metres in memory).
struct Frame3D {
  int64_t frame = 0;
  int line = 0;
  Keypoints3D keypoints;
};

struct CsvReadOptions {
  // Joints every frame must hold; a frame without one of them is an error
  // naming the frame, its first line and the missing joints. Default: none.
  JointMask required = 0;
};

// Parses the text of a 2D keypoint CSV. `source` names it in messages
// (usually the path). Errors: wrong header, wrong field count, a field that
// is not a number, frame ids that are not integers, joint index outside
// 0..20, non-finite coordinates, confidence outside [0, 1], a repeated
// (frame, joint) pair, a required joint missing.
absl::StatusOr<std::vector<Frame2D>> ParseKeypoints2DCsv(absl::string_view content,
                                                         absl::string_view source,
                                                         const CsvReadOptions& options = {});
// The same for 3D files; coordinates are converted from mm to metres.
absl::StatusOr<std::vector<Frame3D>> ParseJoints3DCsv(absl::string_view content,
                                                      absl::string_view source,
                                                      const CsvReadOptions& options = {});

// ReadFile() + Parse*Csv() with `path` as the source.
absl::StatusOr<std::vector<Frame2D>> ReadKeypoints2DCsv(const std::string& path,
                                                        const CsvReadOptions& options = {});
absl::StatusOr<std::vector<Frame3D>> ReadJoints3DCsv(const std::string& path,
                                                     const CsvReadOptions& options = {});

struct CsvWriteOptions {
  // Digits after the decimal point (pixels for 2D, millimetres for 3D). The
  // default, 4, keeps 0.1 um / 1e-4 px: far below any measurement error.
  int decimals = 4;
  // 2D only: whether to write the confidence column. kAuto writes it iff some
  // present joint's confidence is not 1.
  enum class Confidence { kAuto, kAlways, kNever };
  Confidence confidence = Confidence::kAuto;
};

// The CSV text of `frames`, in the given order, each frame's present joints
// in joint order. Coordinates must be finite (non-finite values are written
// as "nan"/"inf", which the readers then reject).
std::string FormatKeypoints2DCsv(absl::Span<const Frame2D> frames,
                                 const CsvWriteOptions& options = {});
std::string FormatJoints3DCsv(absl::Span<const Frame3D> frames,
                              const CsvWriteOptions& options = {});

// Format*Csv() + WriteFile() (atomic replace).
absl::Status WriteKeypoints2DCsv(const std::string& path, absl::Span<const Frame2D> frames,
                                 const CsvWriteOptions& options = {});
absl::Status WriteJoints3DCsv(const std::string& path, absl::Span<const Frame3D> frames,
                              const CsvWriteOptions& options = {});

// "thumb_tip (4), index_tip (8)": the joints of `mask`, for messages.
std::string DescribeJoints(JointMask mask);

}  // namespace handlift::io

#endif  // HANDLIFT_IO_CSV_H_
