#include "convert.h"

#include <algorithm>

namespace handlift::client::internal {
namespace {

Vec3 FromProto(const v1::Vec3& v) { return {v.x(), v.y(), v.z()}; }
Quaternion FromProto(const v1::Quaternion& q) {
  // An unset quaternion is all zeros on the wire; keep our identity default.
  if (q.w() == 0 && q.x() == 0 && q.y() == 0 && q.z() == 0) return {};
  return {q.w(), q.x(), q.y(), q.z()};
}

template <typename Repeated, size_t N>
void CopyUpTo(const Repeated& in, std::array<double, N>* out) {
  out->fill(0);
  const size_t n = std::min(N, static_cast<size_t>(in.size()));
  for (size_t i = 0; i < n; ++i) (*out)[i] = in.Get(static_cast<int>(i));
}

}  // namespace

void FrameToProto(const Frame& frame, v1::FrameIn* out) {
  out->set_capture_time_ns(frame.capture_time_ns);
  auto* kps = out->mutable_keypoints();
  kps->Reserve(static_cast<int>(frame.keypoints.size()));
  for (const Keypoint& k : frame.keypoints) {
    v1::Keypoint* p = kps->Add();
    p->set_joint(k.joint);
    p->set_u_px(k.u_px);
    p->set_v_px(k.v_px);
    if (k.confidence) p->set_confidence(*k.confidence);
  }
}

void PoseFromProto(const v1::PoseOut& in, Pose* out) {
  out->seq = in.seq();
  out->capture_time_ns = in.capture_time_ns();
  out->server_receive_time_ns = in.server_receive_time_ns();
  out->server_send_time_ns = in.server_send_time_ns();
  out->status_code = in.has_status() ? in.status().code() : 0;
  out->status_message = in.has_status() ? in.status().message() : std::string();
  out->calibration_state = static_cast<CalibrationState>(in.calibration_state());
  out->calibration_progress = in.calibration_progress();
  out->profile_source = static_cast<ProfileSource>(in.profile_source());
  out->profile_generation = in.profile_generation();
  out->server_frames_dropped = in.frames_dropped();
  out->lift_time_us = in.lift_time_us();

  const v1::Pose& p = in.pose();
  for (int j = 0; j < kNumJoints; ++j) {
    out->joints_m[j] = j < p.joints_size() ? FromProto(p.joints(j)) : Vec3{};
  }
  out->hand_rotation = FromProto(p.hand_rotation());
  out->relative_rotation = FromProto(p.relative_rotation());
  CopyUpTo(p.theta_rad(), &out->theta_rad);
  CopyUpTo(p.gamma_rad(), &out->gamma_rad);
  out->thumb_tau_rad = p.thumb_tau_rad();
  out->thumb_spread_rad = p.thumb_spread_rad();
  out->flags = p.flags();
  out->iterations = p.iterations();
  out->residual_px = p.residual_px();
  // A reply without a pose but with an OK status would be a server bug;
  // surface it as a failed frame rather than 21 zero joints.
  if (out->status_code == 0 && p.joints_size() != kNumJoints) {
    out->status_code = static_cast<int>(grpc::StatusCode::INTERNAL);
    out->status_message =
        "server reply has " + std::to_string(p.joints_size()) + " joints, expected 21";
  }
}

grpc::Status OpenRequestFromOptions(const SessionOptions& o, v1::OpenSessionRequest* out) {
  v1::CameraIntrinsics* cam = out->mutable_camera();
  cam->set_fx(o.camera.fx);
  cam->set_fy(o.camera.fy);
  cam->set_cx(o.camera.cx);
  cam->set_cy(o.camera.cy);
  cam->set_width(o.camera.width);
  cam->set_height(o.camera.height);
  out->set_handedness(static_cast<v1::Handedness>(o.hand));
  out->set_layout(v1::KEYPOINT_LAYOUT_MEDIAPIPE_21);
  out->set_user_id(o.user_id);
  if (!o.profile_pb.empty() && !out->mutable_profile()->ParseFromString(o.profile_pb)) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        "profile_pb: not a serialized handlift.v1.Profile");
  }
  v1::CalibrationSettings* cal = out->mutable_calibration();
  cal->set_mode(static_cast<v1::CalibrationMode>(o.calibration.mode));
  cal->set_frames(o.calibration.frames);
  cal->set_duration_s(o.calibration.duration_s);
  cal->set_known_kappa_index_m(o.calibration.known_kappa_index_m);
  return grpc::Status::OK;
}

SessionInfo InfoFromProto(const v1::OpenSessionResponse& in) {
  SessionInfo info;
  info.session_id = in.session_id();
  info.profile_source = static_cast<ProfileSource>(in.profile_source());
  info.calibration_state = static_cast<CalibrationState>(in.calibration_state());
  info.calibration_frames = in.calibration_frames();
  info.idle_timeout_ms = in.idle_timeout_ms();
  info.profile_pb = in.profile().SerializeAsString();
  return info;
}

}  // namespace handlift::client::internal
