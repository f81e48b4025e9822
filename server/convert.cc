#include "server/convert.h"

#include <cmath>
#include <tuple>

#include <Eigen/Geometry>

#include "absl/strings/str_cat.h"

namespace handlift::server {
namespace {

absl::Status Prefixed(absl::string_view field, const absl::Status& s) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(field, ": ", s.message()));
}

absl::Status Invalid(absl::string_view field, absl::string_view what) {
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", what));
}

bool Finite(double v) { return std::isfinite(v); }

constexpr const char* kFingerNames[kNumFingers] = {"thumb", "index", "middle", "ring", "pinky"};

// Copies exactly `n` values of a repeated field into `out` (stride 1).
absl::Status CopyExact(const google::protobuf::RepeatedField<double>& in, int n,
                       absl::string_view field, double* out) {
  if (in.size() != n) {
    return Invalid(field, absl::StrCat("expected ", n, " values, got ", in.size()));
  }
  for (int i = 0; i < n; ++i) {
    if (!Finite(in.Get(i))) return Invalid(field, absl::StrCat("value ", i, " is not finite"));
    out[i] = in.Get(i);
  }
  return absl::OkStatus();
}

}  // namespace

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), std::string(status.message()));
}

void ToFrameStatus(const absl::Status& status, v1::FrameStatus* out) {
  out->set_code(static_cast<int32_t>(status.code()));
  out->set_message(std::string(status.message()));
}

absl::StatusOr<Handedness> HandednessFromProto(int value, absl::string_view field) {
  switch (value) {
    case v1::HANDEDNESS_RIGHT:
      return Handedness::kRight;
    case v1::HANDEDNESS_LEFT:
      return Handedness::kLeft;
    case v1::HANDEDNESS_UNSPECIFIED:
      return Invalid(field, "required: HANDEDNESS_RIGHT or HANDEDNESS_LEFT");
    default:
      return Invalid(field, absl::StrCat("unknown value ", value));
  }
}

v1::Handedness HandednessToProto(Handedness h) {
  return h == Handedness::kLeft ? v1::HANDEDNESS_LEFT : v1::HANDEDNESS_RIGHT;
}

absl::Status CheckLayout(int value, absl::string_view field) {
  if (value == v1::KEYPOINT_LAYOUT_UNSPECIFIED || value == v1::KEYPOINT_LAYOUT_MEDIAPIPE_21) {
    return absl::OkStatus();
  }
  return Invalid(field, absl::StrCat("layout ", value, " is not supported (only MEDIAPIPE_21)"));
}

absl::StatusOr<CameraIntrinsics> CameraFromProto(const v1::CameraIntrinsics& in,
                                                 absl::string_view field) {
  auto check_focal = [&](double v, absl::string_view name) -> absl::Status {
    if (!Finite(v) || v <= 0) {
      return Invalid(absl::StrCat(field, ".", name),
                     absl::StrCat("must be finite and > 0, got ", v));
    }
    return absl::OkStatus();
  };
  if (auto s = check_focal(in.fx(), "fx"); !s.ok()) return s;
  if (auto s = check_focal(in.fy(), "fy"); !s.ok()) return s;
  if (!Finite(in.cx())) return Invalid(absl::StrCat(field, ".cx"), "must be finite");
  if (!Finite(in.cy())) return Invalid(absl::StrCat(field, ".cy"), "must be finite");
  // Keeps int conversion safe and catches garbage sizes.
  constexpr uint32_t kMaxSide = 1u << 16;
  if (in.width() > kMaxSide)
    return Invalid(absl::StrCat(field, ".width"), absl::StrCat("must be <= ", kMaxSide));
  if (in.height() > kMaxSide)
    return Invalid(absl::StrCat(field, ".height"), absl::StrCat("must be <= ", kMaxSide));
  CameraIntrinsics c;
  c.fx = in.fx();
  c.fy = in.fy();
  c.cx = in.cx();
  c.cy = in.cy();
  c.width = static_cast<int>(in.width());
  c.height = static_cast<int>(in.height());
  if (auto s = c.Validate(); !s.ok()) return Prefixed(field, s);
  return c;
}

void CameraToProto(const CameraIntrinsics& in, v1::CameraIntrinsics* out) {
  out->set_fx(in.fx);
  out->set_fy(in.fy);
  out->set_cx(in.cx);
  out->set_cy(in.cy);
  out->set_width(static_cast<uint32_t>(std::max(0, in.width)));
  out->set_height(static_cast<uint32_t>(std::max(0, in.height)));
}

absl::StatusOr<HandProfile> ProfileFromProto(const v1::Profile& in, Handedness default_handedness,
                                             absl::string_view field) {
  if (in.schema_version() > 1) {
    return Invalid(absl::StrCat(field, ".schema_version"),
                   absl::StrCat("version ", in.schema_version(), " is newer than this server (1)"));
  }
  HandProfile p;
  if (in.handedness() == v1::HANDEDNESS_UNSPECIFIED) {
    p.handedness = default_handedness;
  } else {
    auto h = HandednessFromProto(in.handedness(), absl::StrCat(field, ".handedness"));
    if (!h.ok()) return h.status();
    p.handedness = *h;
  }
  // The plausibility bounds of every length (HandProfile::Validate's), here
  // so that the message names the wire field: "profile.kappa_index_m: must
  // be at most 0.5 m, got 86 (millimetres? ...)".
  for (auto [value, name, target] :
       {std::tuple{in.kappa_thumb_m(), "kappa_thumb_m", &p.kappa_thumb},
        std::tuple{in.kappa_index_m(), "kappa_index_m", &p.kappa_index},
        std::tuple{in.kappa_little_m(), "kappa_little_m", &p.kappa_little}}) {
    if (auto s = CheckProfileLength(absl::StrCat(field, ".", name, ":"), value); !s.ok()) {
      return s;
    }
    *target = value;
  }
  p.lambda = in.lambda();
  p.rho = in.rho();
  p.palm_angle = in.palm_angle_rad();
  // Empty offsets: the paper's straight MCP line.
  for (auto [values, name, target] :
       {std::tuple{&in.middle_mcp_offset_m(), "middle_mcp_offset_m", &p.middle_mcp_offset},
        std::tuple{&in.ring_mcp_offset_m(), "ring_mcp_offset_m", &p.ring_mcp_offset}}) {
    if (values->empty()) {
      target->setZero();
    } else if (auto s = CopyExact(*values, 2, absl::StrCat(field, ".", name), target->data());
               !s.ok()) {
      return s;
    }
    for (int i = 0; i < 2; ++i) {
      if (auto s = CheckProfileOffset(absl::StrCat(field, ".", name, "[", i, "]:"), (*target)[i]);
          !s.ok()) {
        return s;
      }
    }
  }
  double bones[15];
  if (auto s = CopyExact(in.bone_length_m(), 15, absl::StrCat(field, ".bone_length_m"), bones);
      !s.ok()) {
    return s;
  }
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < 3; ++k) {
      if (k < NumBones(f)) {
        if (auto s = CheckProfileLength(absl::StrCat(field, ".bone_length_m[", 3 * f + k, "] (",
                                                     kFingerNames[f], " bone ", k, "):"),
                                        bones[3 * f + k]);
            !s.ok()) {
          return s;
        }
      }
      p.bone_length[f][k] = bones[3 * f + k];
    }
  }
  if (!in.has_thumb_cmc_m()) return Invalid(absl::StrCat(field, ".thumb_cmc_m"), "required");
  p.thumb_cmc = {in.thumb_cmc_m().x(), in.thumb_cmc_m().y(), in.thumb_cmc_m().z()};
  if (!p.thumb_cmc.allFinite()) return Invalid(absl::StrCat(field, ".thumb_cmc_m"), "not finite");
  if (auto s = CopyExact(in.rest_direction_rad(), kNumFingers,
                         absl::StrCat(field, ".rest_direction_rad"), p.rest_direction.data());
      !s.ok()) {
    return s;
  }
  p.thumb_rest_tau = in.thumb_rest_tau_rad();
  p.thumb_rest_spread = in.thumb_rest_spread_rad();
  if (in.has_limits()) {
    const v1::ModelLimits& l = in.limits();
    double tmin[15], tmax[15];
    if (auto s =
            CopyExact(l.theta_min_rad(), 15, absl::StrCat(field, ".limits.theta_min_rad"), tmin);
        !s.ok()) {
      return s;
    }
    if (auto s =
            CopyExact(l.theta_max_rad(), 15, absl::StrCat(field, ".limits.theta_max_rad"), tmax);
        !s.ok()) {
      return s;
    }
    for (int f = 0; f < kNumFingers; ++f) {
      for (int k = 0; k < 3; ++k) {
        p.limits.theta_min[f][k] = tmin[3 * f + k];
        p.limits.theta_max[f][k] = tmax[3 * f + k];
      }
    }
    p.limits.gamma_min = l.gamma_min_rad();
    p.limits.gamma_max = l.gamma_max_rad();
    p.limits.tau_min = l.tau_min_rad();
    p.limits.tau_max = l.tau_max_rad();
    p.limits.thumb_spread_min = l.thumb_spread_min_rad();
    p.limits.thumb_spread_max = l.thumb_spread_max_rad();
    p.limits.thumb_plane_tilt = l.thumb_plane_tilt_rad();
  }
  if (auto s = p.Validate(); !s.ok()) return Prefixed(field, s);
  return p;
}

void ProfileToProto(const HandProfile& in, v1::Profile* out) {
  out->Clear();
  out->set_schema_version(1);
  out->set_handedness(HandednessToProto(in.handedness));
  out->set_kappa_thumb_m(in.kappa_thumb);
  out->set_kappa_index_m(in.kappa_index);
  out->set_kappa_little_m(in.kappa_little);
  out->set_lambda(in.lambda);
  out->set_rho(in.rho);
  out->set_palm_angle_rad(in.palm_angle);
  out->add_middle_mcp_offset_m(in.middle_mcp_offset.x());
  out->add_middle_mcp_offset_m(in.middle_mcp_offset.y());
  out->add_ring_mcp_offset_m(in.ring_mcp_offset.x());
  out->add_ring_mcp_offset_m(in.ring_mcp_offset.y());
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < 3; ++k) out->add_bone_length_m(in.bone_length[f][k]);
  }
  out->mutable_thumb_cmc_m()->set_x(in.thumb_cmc.x());
  out->mutable_thumb_cmc_m()->set_y(in.thumb_cmc.y());
  out->mutable_thumb_cmc_m()->set_z(in.thumb_cmc.z());
  for (double r : in.rest_direction) out->add_rest_direction_rad(r);
  out->set_thumb_rest_tau_rad(in.thumb_rest_tau);
  out->set_thumb_rest_spread_rad(in.thumb_rest_spread);
  v1::ModelLimits* l = out->mutable_limits();
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < 3; ++k) {
      l->add_theta_min_rad(in.limits.theta_min[f][k]);
      l->add_theta_max_rad(in.limits.theta_max[f][k]);
    }
  }
  l->set_gamma_min_rad(in.limits.gamma_min);
  l->set_gamma_max_rad(in.limits.gamma_max);
  l->set_tau_min_rad(in.limits.tau_min);
  l->set_tau_max_rad(in.limits.tau_max);
  l->set_thumb_spread_min_rad(in.limits.thumb_spread_min);
  l->set_thumb_spread_max_rad(in.limits.thumb_spread_max);
  l->set_thumb_plane_tilt_rad(in.limits.thumb_plane_tilt);
}

absl::StatusOr<Keypoints2D> KeypointsFromProto(const v1::FrameIn& frame) {
  Keypoints2D kp;
  JointMask listed = 0;
  for (int i = 0; i < frame.keypoints_size(); ++i) {
    const v1::Keypoint& k = frame.keypoints(i);
    if (k.joint() >= static_cast<uint32_t>(kNumJoints)) {
      return Invalid(absl::StrCat("keypoints[", i, "].joint"),
                     absl::StrCat(k.joint(), " is not a MediaPipe joint (0..20)"));
    }
    const int j = static_cast<int>(k.joint());
    if ((listed >> j) & 1u) {
      return Invalid(absl::StrCat("keypoints[", i, "].joint"),
                     absl::StrCat("joint ", j, " (", JointName(j), ") listed twice"));
    }
    listed |= 1u << j;
    if (!Finite(k.u_px())) {
      return Invalid(absl::StrCat("keypoints[", i, "].u_px"),
                     absl::StrCat("not finite (", JointName(j), ")"));
    }
    if (!Finite(k.v_px())) {
      return Invalid(absl::StrCat("keypoints[", i, "].v_px"),
                     absl::StrCat("not finite (", JointName(j), ")"));
    }
    float conf = 1.0f;
    if (k.has_confidence()) {
      conf = k.confidence();
      if (!(conf >= 0.0f && conf <= 1.0f)) {
        return Invalid(absl::StrCat("keypoints[", i, "].confidence"),
                       absl::StrCat(conf, " not in [0, 1] (", JointName(j), ")"));
      }
      if (conf == 0.0f) continue;  // a detector's "not seen"
    }
    kp.Set(j, Eigen::Vector2d(k.u_px(), k.v_px()), conf);
  }
  for (int j : kRequiredJoints) {
    if (!kp.Has(j)) {
      return Invalid("keypoints", absl::StrCat("missing required joint ", j, " (", JointName(j),
                                               "); need wrist, thumb MCP, the four finger MCPs "
                                               "and the five tips"));
    }
  }
  return kp;
}

void RotationToProto(const Eigen::Matrix3d& r, v1::Quaternion* out) {
  Eigen::Quaterniond q(r);
  q.normalize();
  if (q.w() < 0) q.coeffs() = -q.coeffs();  // one canonical sign
  out->set_w(q.w());
  out->set_x(q.x());
  out->set_y(q.y());
  out->set_z(q.z());
}

void LiftResultToProto(const LiftResult& in, v1::Pose* out) {
  out->Clear();
  auto* joints = out->mutable_joints();
  joints->Reserve(kNumJoints);
  for (const Eigen::Vector3d& p : in.joints) {
    v1::Vec3* v = joints->Add();
    v->set_x(p.x());
    v->set_y(p.y());
    v->set_z(p.z());
  }
  RotationToProto(in.hand_rotation, out->mutable_hand_rotation());
  RotationToProto(in.relative_rotation, out->mutable_relative_rotation());
  out->mutable_wrist()->set_x(in.wrist.x());
  out->mutable_wrist()->set_y(in.wrist.y());
  out->mutable_wrist()->set_z(in.wrist.z());
  out->mutable_theta_rad()->Reserve(15);
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < 3; ++k) {
      out->add_theta_rad(k < NumBones(f) ? in.pose.theta[f][k] : 0.0);
    }
  }
  for (double g : in.pose.gamma) out->add_gamma_rad(g);
  out->set_thumb_tau_rad(in.pose.thumb_tau);
  out->set_thumb_spread_rad(in.pose.thumb_spread);
  out->set_flags(in.flags);
  out->set_iterations(in.iterations);
  out->set_residual_px(in.residual_px);
}

void EchoPoseToProto(const Keypoints2D& keypoints, const CameraIntrinsics& camera, v1::Pose* out) {
  // Written by LiftResultToProto itself, so the echo sends every field a
  // lift sends, with stand-ins none of which is a proto default: proto3
  // leaves defaults off the wire, and identity rotations, zero thumb angles,
  // no flags, no iterations and no residual made the echo's Pose 87 bytes
  // (10 %) smaller than a lifted one.
  LiftResult r;
  for (int j = 0; j < kNumJoints; ++j) r.joints[j] = 0.5 * camera.Ray(keypoints.px[j]);
  // A 120-degree turn about (1, 1, 1), whose quaternion components are all
  // 0.5.
  r.hand_rotation = Eigen::Quaterniond(0.5, 0.5, 0.5, 0.5).toRotationMatrix();
  r.relative_rotation = r.hand_rotation;
  r.wrist = r.joints[0];
  r.pose.thumb_tau = 0.5;
  r.pose.thumb_spread = 0.5;
  // A bit no PoseFlag uses (the highest is bit 18, TRACKED), of the same
  // varint length as a tracked frame's flags: an echo reply claims nothing.
  r.flags = 1u << 20;
  r.iterations = 3;
  r.residual_px = 1.0;
  LiftResultToProto(r, out);
}

}  // namespace handlift::server
