// Auto-calibration (paper §2.3): a user's profile from 2D keypoints alone.
//
// Frames are fed one at a time (AddFrame is cheap and keeps a diverse
// subset); Solve() alternates quadratic programs for the lengths with the
// lift (Algorithm 1) until sum_n M_n stops improving. Monocular 2D fixes the
// hand's shape, not its size: the scale comes from a known wrist->index MCP
// length (kappa_I) or, failing that, the default profile's.
#ifndef HANDLIFT_CORE_CALIBRATOR_H_
#define HANDLIFT_CORE_CALIBRATOR_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "handlift/core/camera.h"
#include "handlift/core/hand_profile.h"
#include "handlift/core/lifter.h"

namespace handlift {

struct CalibratorOptions {
  // Known kappa_I (wrist -> index MCP) in metres; <= 0: use the initial
  // profile's and say so in the result.
  double known_kappa_index_m = 0;
  int max_frames = 120;        // frames kept for Solve() (most diverse)
  int min_frames = 20;         // fewer usable frames: Solve() fails
  float min_confidence = 0.3f; // joints below are treated as missing
  int max_rounds = 8;          // QP <-> lift alternations
};

struct CalibrationProgress {
  int frames_seen = 0;
  int frames_used = 0;      // kept for the solve
  int frames_rejected = 0;  // missing joints, ambiguous, outliers
  double diversity = 0;     // 0..1, how varied the kept poses are
  double confidence = 0;    // 0..1, how far a Solve() now is to be trusted
};

struct CalibrationResult {
  HandProfile profile;
  double confidence = 0;        // 0..1
  bool scale_from_default = false;
  int frames_used = 0;
  // Of the fit over the used frames (the maximum-likelihood fit, before the
  // size-bias correction of docs/calibration.md scales the lengths).
  double rms_residual_px = 0;
  std::string summary;          // human-readable: what was estimated, doubts
};

// Not thread-safe: one owner feeds frames and calls Solve() (the service
// runs it off the hot path).
class Calibrator {
 public:
  // `initial` gives the starting shape (and the scale if none is known).
  static absl::StatusOr<std::unique_ptr<Calibrator>> Create(
      const CameraIntrinsics& camera, Handedness handedness,
      const HandProfile& initial, const CalibratorOptions& options = {});
  virtual ~Calibrator() = default;

  // Offers one frame. InvalidArgument (frame dropped, state unchanged) for a
  // frame with non-finite coordinates; frames missing required joints or
  // ambiguous are counted as rejected, not errors.
  virtual absl::Status AddFrame(const Keypoints2D& frame) = 0;
  virtual CalibrationProgress Progress() const = 0;
  // The best profile so far (cheap estimate, no full solve).
  virtual HandProfile CurrentEstimate() const = 0;
  // Full estimate. FailedPrecondition naming the reason if the frames do not
  // allow one (too few usable frames, all ambiguous, ...).
  virtual absl::StatusOr<CalibrationResult> Solve() = 0;
};

// Convenience for a batch: Create(), AddFrame() for every frame in order,
// Solve(). Errors: those of Create() and Solve(); InvalidArgument naming the
// frame index for a frame AddFrame() refuses.
absl::StatusOr<CalibrationResult> CalibrateFrom2D(absl::Span<const Keypoints2D> frames,
                                                  const CameraIntrinsics& camera,
                                                  Handedness handedness,
                                                  const HandProfile& initial,
                                                  const CalibratorOptions& options = {});

}  // namespace handlift

#endif  // HANDLIFT_CORE_CALIBRATOR_H_
