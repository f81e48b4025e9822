// The user-specific constants of the two-triangle hand model (paper §2.1) and
// the model's hyper-parameters.
//
// A HandProfile is a plain value type: cheap to copy, no invariants beyond
// what Validate() checks. Share it as std::shared_ptr<const HandProfile>.
#ifndef HANDLIFT_CORE_HAND_PROFILE_H_
#define HANDLIFT_CORE_HAND_PROFILE_H_

#include <array>
#include <numbers>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "handlift/core/joints.h"

namespace handlift {

// Plausibility bounds on a profile's lengths, metres: every kappa and bone
// lies within [kMinProfileLengthM, kMaxProfileLengthM], every MCP offset
// component within +-kMaxProfileLengthM. No human hand is outside them (the
// synthetic users and calibrated hands are many times inside), a profile in
// millimetres is above them, and within them every finger's bone ratios are
// at least 1e-3 / 1.5, far above the 1e-6 quantum of the lookup tables'
// cache key (finger_table.cc): a profile Validate() accepts always gets its
// tables, so a Lifter can always be created for it.
inline constexpr double kMinProfileLengthM = 0.001;
inline constexpr double kMaxProfileLengthM = 0.5;

// OK iff `v` is a plausible kappa or bone length in metres: finite, > 0,
// within the bounds above. The message names `field` and the value (and
// suggests millimetres when it is above the bound).
absl::Status CheckProfileLength(absl::string_view field, double v);
// The same for a component of an MCP offset: finite, within
// +-kMaxProfileLengthM.
absl::Status CheckProfileOffset(absl::string_view field, double v);

// Hyper-parameters of the model (paper: eq. 5-7 and constraint (v)). The
// defaults are the paper's values; every bound is in radians.
struct ModelLimits {
  // Bending limits Theta_{j,min/max} of eq. (5), per finger and joint
  // (thumb uses the first two entries).
  std::array<std::array<double, 3>, kNumFingers> theta_min{};
  std::array<std::array<double, 3>, kNumFingers> theta_max = {
      {{std::numbers::pi / 2, std::numbers::pi / 2, std::numbers::pi / 2},
       {std::numbers::pi / 2, std::numbers::pi / 2, std::numbers::pi / 2},
       {std::numbers::pi / 2, std::numbers::pi / 2, std::numbers::pi / 2},
       {std::numbers::pi / 2, std::numbers::pi / 2, std::numbers::pi / 2},
       {std::numbers::pi / 2, std::numbers::pi / 2, std::numbers::pi / 2}}};
  // Plane direction bounds Gamma_{j,min/max} of eq. (6), relative to the
  // finger's rest direction.
  double gamma_min = -std::numbers::pi / 15;
  double gamma_max = std::numbers::pi / 15;
  // Relative triangle pose, eq. (7): dihedral angle of T_T about the shared
  // edge wrist->index MCP, measured from T_P's normal toward the palm side.
  double tau_min = 0;
  double tau_max = std::numbers::pi / 2;
  // Angle at the wrist between wrist->thumb MCP and wrist->index MCP (the
  // free angle of T_T). Not bounded by the paper; these keep it anatomical.
  double thumb_spread_min = 5 * std::numbers::pi / 180;
  double thumb_spread_max = 100 * std::numbers::pi / 180;
  // Constraint (v): angle between T_T's normal and v_T. Positive tilts v_T
  // toward the index finger, so the thumb flexes across the palm.
  double thumb_plane_tilt = std::numbers::pi / 8;

  absl::Status Validate() const;
  friend bool operator==(const ModelLimits&, const ModelLimits&) = default;
};

// Every user-specific parameter the paper lists, plus the two this
// implementation adds (thumb CMC placement, per-finger rest direction).
// Lengths in metres, angles in radians.
struct HandProfile {
  Handedness handedness = Handedness::kRight;

  // Triangle sides of eq. (4): thumb root -> thumb MCP (the thumb
  // metacarpal, see thumb_cmc), wrist -> index MCP, wrist -> little MCP.
  double kappa_thumb = 0;
  double kappa_index = 0;
  double kappa_little = 0;
  // Positions of the middle and ring MCPs on the index->little edge, eq. (2):
  // x3 = lambda x2 + (1 - lambda) x5, x4 = rho x2 + (1 - rho) x5, 1 > lambda > rho > 0.
  double lambda = 0;
  double rho = 0;
  // Generalisation of eq. (2): real MCPs form an arch, not a line. Offsets of
  // x3 and x4 from the line, in metres: [0] in T_P's plane, perpendicular to
  // the line, toward the fingers; [1] along v_P. Zero is the paper's model.
  Eigen::Vector2d middle_mcp_offset = Eigen::Vector2d::Zero();
  Eigen::Vector2d ring_mcp_offset = Eigen::Vector2d::Zero();
  // The T_P angle: angle(u_I, u_L) at the wrist.
  double palm_angle = 0;

  // delta_{j,l}: bone lengths along each finger from its base joint x_j
  // (thumb: MCP->IP, IP->tip; others MCP->PIP, PIP->DIP, DIP->tip). The
  // thumb's third entry is unused and must be 0.
  std::array<std::array<double, 3>, kNumFingers> bone_length{};

  // The thumb CMC (MediaPipe joint 1, absent from the paper's 20 points) is
  // the apex of the thumb triangle T_T = (CMC, thumb MCP, index MCP): a point
  // rigid with T_P, given in the hand frame (see hand_model.h), metres. The
  // thumb metacarpal CMC -> MCP has the fixed length kappa_thumb, and T_T
  // turns about its edge CMC -> index MCP. thumb_cmc = 0 puts the apex at the
  // wrist: exactly the paper's T_T.
  Eigen::Vector3d thumb_cmc = Eigen::Vector3d::Zero();

  // Rest direction of each finger's plane inside its triangle, as an angle
  // from the radial direction wrist->x_j (thumb: from the metacarpal's
  // projection) about v_P / v_T; gamma of eq. (6) is measured from it.
  std::array<double, kNumFingers> rest_direction{};

  // Typical thumb pose, used only to break ties between the two thumb MCP
  // lifts and as the reference of R_rel.
  double thumb_rest_tau = 0.35;
  double thumb_rest_spread = 0.6;

  ModelLimits limits;

  // A default adult hand; sources and derivation in docs/profile.md.
  static HandProfile DefaultAdult(Handedness h = Handedness::kRight);

  // OK iff every kappa and bone is a plausible length (CheckProfileLength;
  // thumb's third bone == 0), the MCP offsets are within
  // +-kMaxProfileLengthM, 1 > lambda > rho > 0, 0 < palm_angle < pi, limits
  // valid. The message names the offending field and its value. Anything it
  // accepts can be lifted: Lifter::Create() succeeds for it (with valid
  // options).
  absl::Status Validate() const;

  // Sum of the bone lengths of finger f.
  double FingerLength(int f) const;

  friend bool operator==(const HandProfile&, const HandProfile&) = default;
};

}  // namespace handlift

#endif  // HANDLIFT_CORE_HAND_PROFILE_H_
