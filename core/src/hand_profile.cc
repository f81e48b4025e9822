#include "handlift/core/hand_profile.h"

#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"

namespace handlift {
namespace {

constexpr double kDeg = std::numbers::pi / 180;

bool Finite(double v) { return std::isfinite(v); }

absl::Status CheckRange(absl::string_view name, double lo, double hi) {
  if (!Finite(lo) || !Finite(hi) || lo > hi) {
    return absl::InvalidArgumentError(
        absl::StrCat("limits.", name, ": need finite min <= max, got [", lo, ", ", hi, "]"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status CheckProfileLength(absl::string_view field, double v) {
  if (!Finite(v) || v <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be finite and > 0, got ", v));
  }
  if (v > kMaxProfileLengthM) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be at most ", kMaxProfileLengthM, " m, got ", v,
                     " (millimetres? profile lengths are in metres)"));
  }
  if (v < kMinProfileLengthM) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be at least ", kMinProfileLengthM, " m (1 mm), got ", v));
  }
  return absl::OkStatus();
}

absl::Status CheckProfileOffset(absl::string_view field, double v) {
  if (!Finite(v)) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be finite, got ", v));
  }
  if (std::abs(v) > kMaxProfileLengthM) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be within +-", kMaxProfileLengthM, " m, got ", v,
                     " (millimetres? profile lengths are in metres)"));
  }
  return absl::OkStatus();
}

absl::Status ModelLimits::Validate() const {
  static constexpr const char* kFinger[] = {"thumb", "index", "middle", "ring", "pinky"};
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < NumBones(f); ++k) {
      if (auto s = CheckRange(absl::StrCat("theta[", kFinger[f], "][", k, "]"), theta_min[f][k],
                              theta_max[f][k]);
          !s.ok()) {
        return s;
      }
      if (theta_min[f][k] < -std::numbers::pi / 2 || theta_max[f][k] > std::numbers::pi) {
        return absl::InvalidArgumentError(absl::StrCat(
            "limits.theta[", kFinger[f], "][", k, "] must lie within [-90, 180] degrees"));
      }
    }
  }
  if (auto s = CheckRange("gamma", gamma_min, gamma_max); !s.ok()) return s;
  if (gamma_min < -std::numbers::pi / 2 || gamma_max > std::numbers::pi / 2) {
    return absl::InvalidArgumentError("limits.gamma must lie within [-90, 90] degrees");
  }
  if (auto s = CheckRange("tau", tau_min, tau_max); !s.ok()) return s;
  if (tau_min < -std::numbers::pi / 2 || tau_max > std::numbers::pi) {
    return absl::InvalidArgumentError("limits.tau must lie within [-90, 180] degrees");
  }
  if (auto s = CheckRange("thumb_spread", thumb_spread_min, thumb_spread_max); !s.ok()) return s;
  if (thumb_spread_min <= 0 || thumb_spread_max >= std::numbers::pi) {
    return absl::InvalidArgumentError("limits.thumb_spread must lie within (0, 180) degrees");
  }
  if (!Finite(thumb_plane_tilt) || std::abs(thumb_plane_tilt) >= std::numbers::pi / 2) {
    return absl::InvalidArgumentError("limits.thumb_plane_tilt must be finite and within (-90, 90) degrees");
  }
  return absl::OkStatus();
}

// Anthropometry: phalanx lengths are Buchholz, Armstrong & Goldstein (1992),
// "Anthropometric data for describing the kinematics of the human hand",
// Ergonomics 35(3), segment length / hand length ratios, scaled to a hand
// length of 185 mm (between the adult female and male means). Palm distances
// between joint centres are derived in docs/profile.md.
HandProfile HandProfile::DefaultAdult(Handedness h) {
  constexpr double kHandLength = 0.185;
  HandProfile p;
  p.handedness = h;
  p.kappa_thumb = 0.251 * kHandLength;  // thumb metacarpal
  p.kappa_index = 0.086;
  p.kappa_little = 0.075;
  p.lambda = 0.67;
  p.rho = 0.35;
  p.palm_angle = 41.5 * kDeg;
  p.bone_length = {{{0.196 * kHandLength, 0.158 * kHandLength, 0.0},
                    {0.265 * kHandLength, 0.143 * kHandLength, 0.097 * kHandLength},
                    {0.277 * kHandLength, 0.170 * kHandLength, 0.108 * kHandLength},
                    {0.259 * kHandLength, 0.165 * kHandLength, 0.107 * kHandLength},
                    {0.206 * kHandLength, 0.117 * kHandLength, 0.093 * kHandLength}}};
  // CMC: 28 mm from the wrist centre, radial and distal, slightly palmar.
  p.thumb_cmc = Eigen::Vector3d(0.020, 0.019, 0.006);
  p.middle_mcp_offset = Eigen::Vector2d(0.004, 0.0);
  p.ring_mcp_offset = Eigen::Vector2d(0.004, 0.0);
  // Relaxed fingers point closer to parallel than the radial directions
  // wrist->MCP do: index and middle turn toward the ulnar side, ring and
  // pinky toward the radial side (rotation about v_P, right-hand rule).
  p.rest_direction = {0.0, 8 * kDeg, 3 * kDeg, -3 * kDeg, -8 * kDeg};
  p.thumb_rest_tau = 0.6;
  p.thumb_rest_spread = 0.55;
  return p;
}

absl::Status HandProfile::Validate() const {
  auto length = [](absl::string_view name, double v) {
    return CheckProfileLength(absl::StrCat("profile.", name), v);
  };
  if (auto s = length("kappa_thumb", kappa_thumb); !s.ok()) return s;
  if (auto s = length("kappa_index", kappa_index); !s.ok()) return s;
  if (auto s = length("kappa_little", kappa_little); !s.ok()) return s;
  if (!Finite(lambda) || !Finite(rho) || !(1 > lambda && lambda > rho && rho > 0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("profile.lambda/rho must satisfy 1 > lambda > rho > 0, got lambda=", lambda,
                     " rho=", rho));
  }
  if (!Finite(palm_angle) || palm_angle <= 0 || palm_angle >= std::numbers::pi) {
    return absl::InvalidArgumentError(
        absl::StrCat("profile.palm_angle must be within (0, 180) degrees, got ", palm_angle / kDeg));
  }
  static constexpr const char* kFinger[] = {"thumb", "index", "middle", "ring", "pinky"};
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < 3; ++k) {
      const std::string name = absl::StrCat("bone_length[", kFinger[f], "][", k, "]");
      if (k < NumBones(f)) {
        if (auto s = length(name, bone_length[f][k]); !s.ok()) return s;
      } else if (bone_length[f][k] != 0) {
        return absl::InvalidArgumentError(absl::StrCat("profile.", name, " must be 0 (the thumb has 2 bones)"));
      }
    }
    if (!Finite(rest_direction[f]) || std::abs(rest_direction[f]) > std::numbers::pi / 2) {
      return absl::InvalidArgumentError(
          absl::StrCat("profile.rest_direction[", kFinger[f], "] must be within [-90, 90] degrees"));
    }
  }
  if (!thumb_cmc.allFinite()) return absl::InvalidArgumentError("profile.thumb_cmc must be finite");
  for (auto [name, offset] : {std::pair{"middle_mcp_offset", &middle_mcp_offset},
                              std::pair{"ring_mcp_offset", &ring_mcp_offset}}) {
    for (int i = 0; i < 2; ++i) {
      if (auto s = CheckProfileOffset(absl::StrCat("profile.", name, "[", i, "]"), (*offset)[i]);
          !s.ok()) {
        return s;
      }
    }
  }
  if (thumb_cmc.norm() > 0.8 * kappa_index) {
    return absl::InvalidArgumentError("profile.thumb_cmc must lie within 0.8 kappa_index of the wrist");
  }
  if (!Finite(thumb_rest_tau) || !Finite(thumb_rest_spread) || thumb_rest_spread <= 0 ||
      thumb_rest_spread >= std::numbers::pi) {
    return absl::InvalidArgumentError("profile.thumb_rest_tau/spread must be finite, spread within (0, 180) degrees");
  }
  return limits.Validate();
}

double HandProfile::FingerLength(int f) const {
  double sum = 0;
  for (int k = 0; k < NumBones(f); ++k) sum += bone_length[f][k];
  return sum;
}

}  // namespace handlift
