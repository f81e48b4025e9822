#include "handlift/core/synth.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

#include <Eigen/Geometry>

#include "absl/strings/str_cat.h"

namespace handlift {
namespace {

constexpr double kDeg = std::numbers::pi / 180;

// SplitMix64 with our own uniform mapping: the standard distributions are
// implementation-defined, and sequences must be identical wherever the
// library is built.
class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}
  uint64_t Next() {
    uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  int Index(int n) { return std::min(n - 1, static_cast<int>(Uniform() * n)); }

 private:
  uint64_t state_;
};

// Independent streams per purpose, so e.g. the profile of a seed does not
// depend on how much randomness the motion consumed.
uint64_t StreamSeed(uint64_t seed, uint64_t stream) {
  Rng r(seed ^ (0xD1B54A32D192ED03ull * (stream + 1)));
  return r.Next();
}
constexpr uint64_t kProfileStream = 1;
constexpr uint64_t kMotionStream = 2;

double Lerp(double a, double b, double t) { return a + (b - a) * t; }

// Quintic smootherstep: zero velocity and acceleration at both ends, so
// consecutive segments join with continuous acceleration.
double Ease(double t) {
  t = std::clamp(t, 0.0, 1.0);
  return t * t * t * (t * (6 * t - 15) + 10);
}

// ---------------------------------------------------------------------------
// Articulation in normalised units: every entry is in [0, 1] and maps
// affinely onto its ModelLimits range, so blends of valid articulations are
// valid for any limits.
struct Articulation {
  std::array<std::array<double, 3>, kNumFingers> flex{};  // theta
  std::array<double, kNumFingers> spread{};               // gamma
  double tau = 0;                                         // thumb_tau
  double thumb_spread = 0;                                // thumb_spread
};

Articulation Blend(const Articulation& a, const Articulation& b, double w) {
  Articulation r;
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < 3; ++k) r.flex[f][k] = Lerp(a.flex[f][k], b.flex[f][k], w);
    r.spread[f] = Lerp(a.spread[f], b.spread[f], w);
  }
  r.tau = Lerp(a.tau, b.tau, w);
  r.thumb_spread = Lerp(a.thumb_spread, b.thumb_spread, w);
  return r;
}

// Gesture keyframes. flex: fraction of [theta_min, theta_max] per joint
// (thumb: MCP, IP). spread: -1 = gamma_min .. +1 = gamma_max; positive gamma
// turns a finger toward the ulnar side (rotation about v_P), so -1 on the
// index and +1 on the pinky fan the hand open. tau, thumb_spread: fraction of
// their ranges (tau 0 = thumb in the palm plane, 1 = perpendicular to it).
struct Gesture {
  const char* name;
  std::array<std::array<double, 3>, kNumFingers> flex;
  std::array<double, kNumFingers> spread;
  double tau, thumb_spread;
};

constexpr std::array<double, 3> kStraight = {0.03, 0.03, 0.03};
constexpr std::array<double, 3> kCurled = {0.88, 0.95, 0.7};
constexpr std::array<double, 3> kThumbFolded = {0.5, 0.55, 0};
constexpr std::array<double, 3> kThumbOut = {0.03, 0.05, 0};

constexpr std::array<Gesture, 13> kGestures = {{
    {"open",
     {{kThumbOut, kStraight, kStraight, kStraight, kStraight}},
     {0, -0.8, -0.2, 0.4, 0.9},
     0.1,
     0.55},
    {"relaxed",
     {{{0.15, 0.2, 0}, {0.2, 0.3, 0.2}, {0.25, 0.3, 0.2}, {0.3, 0.35, 0.25}, {0.35, 0.4, 0.3}}},
     {0, 0, 0, 0, 0},
     0.4,
     0.3},
    {"fist", {{{0.45, 0.5, 0}, kCurled, kCurled, kCurled, kCurled}}, {0, 0, 0, 0, 0}, 0.75, 0.15},
    {"point", {{{0.4, 0.4, 0}, kStraight, kCurled, kCurled, kCurled}}, {0, 0, 0, 0, 0}, 0.7, 0.15},
    {"pinch",
     {{{0.25, 0.3, 0}, {0.45, 0.5, 0.35}, {0.25, 0.3, 0.2}, {0.3, 0.35, 0.25}, {0.35, 0.4, 0.3}}},
     {0, 0, 0, 0, 0},
     0.85,
     0.4},
    {"ok",
     {{{0.3, 0.35, 0}, {0.55, 0.6, 0.4}, kStraight, kStraight, kStraight}},
     {0, 0, -0.2, 0.3, 0.7},
     0.85,
     0.4},
    {"count1",
     {{kThumbFolded, kStraight, kCurled, kCurled, kCurled}},
     {0, -0.2, 0, 0, 0},
     0.8,
     0.1},
    {"count2",
     {{kThumbFolded, kStraight, kStraight, kCurled, kCurled}},
     {0, -0.6, 0.5, 0, 0},
     0.8,
     0.1},
    {"count3",
     {{kThumbFolded, kStraight, kStraight, kStraight, kCurled}},
     {0, -0.6, 0, 0.6, 0},
     0.8,
     0.1},
    {"count4",
     {{{0.5, 0.6, 0}, kStraight, kStraight, kStraight, kStraight}},
     {0, -0.6, -0.1, 0.3, 0.7},
     0.95,
     0.1},
    {"count5",
     {{kThumbOut, kStraight, kStraight, kStraight, kStraight}},
     {0, -0.6, -0.1, 0.3, 0.7},
     0.15,
     0.6},
    {"thumbs_up",
     {{{0.0, 0.02, 0}, kCurled, kCurled, kCurled, kCurled}},
     {0, 0, 0, 0, 0},
     0.15,
     0.45},
    {"claw",
     {{{0.2, 0.4, 0}, {0.1, 0.8, 0.7}, {0.1, 0.8, 0.7}, {0.1, 0.8, 0.7}, {0.1, 0.8, 0.7}}},
     {0, -0.4, 0, 0.3, 0.6},
     0.45,
     0.45},
}};

Articulation FromGesture(const Gesture& g) {
  Articulation a;
  a.flex = g.flex;
  for (int f = 0; f < kNumFingers; ++f) a.spread[f] = 0.5 * (1 + g.spread[f]);
  a.tau = g.tau;
  a.thumb_spread = g.thumb_spread;
  return a;
}

// A keyframe near gesture `g`: blended a little toward another gesture and
// jittered, so repeats of a gesture are never identical.
Articulation Keyframe(int g, Rng& rng) {
  const Articulation base = FromGesture(kGestures[g]);
  const Articulation other = FromGesture(kGestures[rng.Index(kGestures.size())]);
  Articulation a = Blend(base, other, rng.Uniform(0, 0.3));
  auto jitter = [&rng](double* v) { *v = std::clamp(*v + rng.Uniform(-0.06, 0.06), 0.0, 1.0); };
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < NumBones(f); ++k) jitter(&a.flex[f][k]);
    jitter(&a.spread[f]);
  }
  jitter(&a.tau);
  jitter(&a.thumb_spread);
  return a;
}

void ApplyArticulation(const ModelLimits& l, const Articulation& a, HandPose* pose) {
  auto map = [](double lo, double hi, double t) { return std::clamp(Lerp(lo, hi, t), lo, hi); };
  for (int f = 0; f < kNumFingers; ++f) {
    pose->theta[f] = {0, 0, 0};
    for (int k = 0; k < NumBones(f); ++k) {
      pose->theta[f][k] = map(l.theta_min[f][k], l.theta_max[f][k], a.flex[f][k]);
    }
    pose->gamma[f] = map(l.gamma_min, l.gamma_max, a.spread[f]);
  }
  pose->thumb_tau = map(l.tau_min, l.tau_max, a.tau);
  pose->thumb_spread = map(l.thumb_spread_min, l.thumb_spread_max, a.thumb_spread);
}

// ---------------------------------------------------------------------------
// Rigid part: the wrist as normalised image position (x/z, y/z) and depth,
// and the hand orientation as yaw (about the camera's z) of a canonical view
// pitched about the hand's e1 and rolled about its e2. Interpolating these
// numbers keeps every frame inside the ranges below.
struct Rigid {
  double u = 0, v = 0, z = 0.5;
  double yaw = 0, pitch = 0, roll = 0;
};

Rigid Blend(const Rigid& a, const Rigid& b, double w) {
  return {Lerp(a.u, b.u, w),     Lerp(a.v, b.v, w),         Lerp(a.z, b.z, w),
          Lerp(a.yaw, b.yaw, w), Lerp(a.pitch, b.pitch, w), Lerp(a.roll, b.roll, w)};
}

struct Range {
  double lo, hi;
  double Clamp(double x) const { return std::clamp(x, lo, hi); }
};

// Where a camera sees the hand. `canonical` maps the hand frame (e1 radial,
// e2 distal, e3 palm normal) to the camera frame with the fingers pointing up
// in the image.
struct View {
  Eigen::Matrix3d canonical;
  Range u, v, z, yaw, pitch, roll;
};

View MakeView(SynthCamera camera, Rng& rng) {
  View view;
  Eigen::Matrix3d back;  // back of the hand toward the camera: e3 -> +z
  back.col(0) = Eigen::Vector3d(-1, 0, 0);
  back.col(1) = Eigen::Vector3d(0, -1, 0);
  back.col(2) = Eigen::Vector3d(0, 0, 1);
  Eigen::Matrix3d palm;  // palm toward the camera: e3 -> -z
  palm.col(0) = Eigen::Vector3d(1, 0, 0);
  palm.col(1) = Eigen::Vector3d(0, -1, 0);
  palm.col(2) = Eigen::Vector3d(0, 0, -1);
  if (camera == SynthCamera::kEgocentric) {
    // Head-mounted: the hand rises from the lower part of the image, the
    // user's own back of the hand toward the camera, fingers pointing up and
    // away (positive pitch tips e2 toward +z), on the right hand's side.
    view.canonical = back;
    view.u = {-0.2, 0.4};
    view.v = {0.0, 0.36};
    view.z = {0.25, 0.55};
    view.yaw = {-40 * kDeg, 40 * kDeg};
    view.pitch = {5 * kDeg, 50 * kDeg};
    view.roll = {-55 * kDeg, 55 * kDeg};
  } else {
    // Facing the user: palm or back toward the camera for the whole
    // sequence (turning it over would pass through edge-on views).
    view.canonical = rng.Uniform() < 0.5 ? palm : back;
    view.u = {-0.35, 0.35};
    view.v = {-0.05, 0.35};
    view.z = {0.4, 0.8};
    view.yaw = {-35 * kDeg, 35 * kDeg};
    view.pitch = {-30 * kDeg, 30 * kDeg};
    view.roll = {-60 * kDeg, 60 * kDeg};
  }
  return view;
}

Rigid RandomRigid(const View& view, Rng& rng) {
  return {rng.Uniform(view.u.lo, view.u.hi),         rng.Uniform(view.v.lo, view.v.hi),
          rng.Uniform(view.z.lo, view.z.hi),         rng.Uniform(view.yaw.lo, view.yaw.hi),
          rng.Uniform(view.pitch.lo, view.pitch.hi), rng.Uniform(view.roll.lo, view.roll.hi)};
}

// A slow random walk step: the next keyframe is near the current one.
Rigid StepRigid(const Rigid& r, const View& view, Rng& rng) {
  return {view.u.Clamp(r.u + rng.Uniform(-0.12, 0.12)),
          view.v.Clamp(r.v + rng.Uniform(-0.08, 0.08)),
          view.z.Clamp(r.z + rng.Uniform(-0.06, 0.06)),
          view.yaw.Clamp(r.yaw + rng.Uniform(-20, 20) * kDeg),
          view.pitch.Clamp(r.pitch + rng.Uniform(-15, 15) * kDeg),
          view.roll.Clamp(r.roll + rng.Uniform(-20, 20) * kDeg)};
}

void ApplyRigid(const View& view, const Rigid& r, HandPose* pose) {
  pose->hand_rotation = Eigen::AngleAxisd(r.yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() *
                        view.canonical *
                        Eigen::AngleAxisd(r.pitch, Eigen::Vector3d::UnitX()).toRotationMatrix() *
                        Eigen::AngleAxisd(r.roll, Eigen::Vector3d::UnitY()).toRotationMatrix();
  pose->wrist = Eigen::Vector3d(r.u * r.z, r.v * r.z, r.z);
}

struct State {
  int gesture = 0;
  Articulation art;
  Rigid rigid;
};

// ---------------------------------------------------------------------------

AmbiguityMeasures Measure(const HandProfile& profile, const HandPose& pose,
                          const CameraIntrinsics& camera, const Joints3& j) {
  AmbiguityMeasures m;
  constexpr int kPalmLine[] = {kIndexMcp, kMiddleMcp, kRingMcp, kPinkyMcp};
  for (int a : kPalmLine) {
    for (int b : kPalmLine) {
      m.palm_extent_px =
          std::max(m.palm_extent_px, (camera.Project(j[a]) - camera.Project(j[b])).norm());
    }
  }
  auto ray_plane_angle = [](const Eigen::Vector3d& ray, const Eigen::Vector3d& plane_normal) {
    return std::asin(std::min(1.0, std::abs(ray.normalized().dot(plane_normal.normalized()))));
  };
  m.wrist_plane_angle = ray_plane_angle(j[kWrist], j[kPinkyMcp] - j[kIndexMcp]);

  // v_j from the same pose with straight fingers (the first bone then runs
  // along v_j), so gamma's sign convention is the forward kinematics' own.
  HandPose straight = pose;
  for (auto& t : straight.theta) t = {0, 0, 0};
  const Joints3 s = ForwardKinematics(profile, straight);
  const PalmShape palm = PalmShape::FromProfile(profile);
  const Eigen::Vector3d thumb_dir =
      ThumbDirectionInHand(profile, pose.thumb_tau, pose.thumb_spread);
  for (int f = 0; f < kNumFingers; ++f) {
    Eigen::Vector3d rest, normal;
    FingerRestFrameInHand(profile, palm, f, thumb_dir, &rest, &normal);
    const Eigen::Vector3d v = s[ChainJoint(f, 1)] - s[BaseJoint(f)];
    const Eigen::Vector3d n = pose.hand_rotation * normal;
    m.finger_plane_angle[f] = ray_plane_angle(j[TipJoint(f)], v.cross(n));
  }
  return m;
}

absl::Status ValidateOptions(const SynthOptions& o) {
  auto bad = [](absl::string_view field, absl::string_view need, double got) {
    return absl::InvalidArgumentError(
        absl::StrCat("synth options: ", field, " must be ", need, ", got ", got));
  };
  if (o.frames <= 0) return bad("frames", "> 0", o.frames);
  if (!std::isfinite(o.fps) || o.fps <= 0) return bad("fps", "finite and > 0", o.fps);
  if (!std::isfinite(o.proportion_variation) || o.proportion_variation < 0 ||
      o.proportion_variation > 0.5) {
    return bad("proportion_variation", "within [0, 0.5]", o.proportion_variation);
  }
  // Sizes whose every length stays within HandProfile's plausibility
  // bounds (1 mm .. 0.5 m) at any proportion_variation.
  if (!std::isfinite(o.scale_min) || o.scale_min < 0.2) {
    return bad("scale_min", "finite and >= 0.2", o.scale_min);
  }
  if (!std::isfinite(o.scale_max) || o.scale_max < o.scale_min || o.scale_max > 3) {
    return bad("scale_max", "finite, >= scale_min and <= 3", o.scale_max);
  }
  if (o.handedness != Handedness::kRight && o.handedness != Handedness::kLeft) {
    return bad("handedness", "right or left", static_cast<int>(o.handedness));
  }
  if (o.camera != SynthCamera::kEgocentric && o.camera != SynthCamera::kFrontal) {
    return bad("camera", "egocentric or frontal", static_cast<int>(o.camera));
  }
  if (o.image_width <= 0) return bad("image_width", "> 0", o.image_width);
  if (o.image_height <= 0) return bad("image_height", "> 0", o.image_height);
  if (!std::isfinite(o.focal_px) || o.focal_px <= 0) {
    return bad("focal_px", "finite and > 0", o.focal_px);
  }
  if (!std::isfinite(o.min_depth_m) || o.min_depth_m <= 0) {
    return bad("min_depth_m", "finite and > 0", o.min_depth_m);
  }
  if (!std::isfinite(o.image_margin_px) || o.image_margin_px < 0 ||
      2 * o.image_margin_px >= std::min(o.image_width, o.image_height)) {
    return bad("image_margin_px", ">= 0 and less than half the image", o.image_margin_px);
  }
  if (!std::isfinite(o.max_joint_speed) || o.max_joint_speed <= 0) {
    return bad("max_joint_speed", "finite and > 0", o.max_joint_speed);
  }
  if (!std::isfinite(o.min_palm_extent_px) || o.min_palm_extent_px < 0) {
    return bad("min_palm_extent_px", "finite and >= 0", o.min_palm_extent_px);
  }
  if (!std::isfinite(o.min_wrist_plane_angle) || o.min_wrist_plane_angle < 0 ||
      o.min_wrist_plane_angle >= std::numbers::pi / 2) {
    return bad("min_wrist_plane_angle", "within [0, pi/2)", o.min_wrist_plane_angle);
  }
  if (!std::isfinite(o.min_finger_plane_angle) || o.min_finger_plane_angle < 0 ||
      o.min_finger_plane_angle >= std::numbers::pi / 2) {
    return bad("min_finger_plane_angle", "within [0, pi/2)", o.min_finger_plane_angle);
  }
  return absl::OkStatus();
}

// Per-frame acceptance: in front, inside the image, away from §2.4's cases.
// Checked on the right-hand model joints: with the principal point at the
// image centre the mirror maps u to width - u, so the left hand passes too.
class FrameCheck {
 public:
  FrameCheck(const HandProfile& profile, const CameraIntrinsics& camera,
             const SynthOptions& options)
      : profile_(profile), camera_(camera), options_(options) {}

  // Fills *joints (right-hand model) whatever the answer.
  bool Ok(const HandPose& pose, Joints3* joints) const {
    *joints = ForwardKinematics(profile_, pose);
    const double m = options_.image_margin_px;
    for (const Eigen::Vector3d& p : *joints) {
      if (!(p.z() >= options_.min_depth_m)) return false;
      const Eigen::Vector2d px = camera_.Project(p);
      if (!(px.x() >= m && px.x() <= camera_.width - m && px.y() >= m &&
            px.y() <= camera_.height - m)) {
        return false;
      }
    }
    if (!options_.avoid_ambiguous) return true;
    return !IsNearAmbiguous(Measure(profile_, pose, camera_, *joints), options_);
  }

 private:
  const HandProfile& profile_;
  const CameraIntrinsics& camera_;
  const SynthOptions& options_;
};

// One draw of every user proportion around the default adult: lengths get
// `scale` times a factor in [1 - v, 1 + v] each, shape ratios and the palm
// angle the factor alone. May break a profile constraint.
HandProfile DrawProfile(Rng& rng, double v, double scale, Handedness handedness) {
  HandProfile p = HandProfile::DefaultAdult(handedness);
  auto factor = [&rng, v]() { return rng.Uniform(1 - v, 1 + v); };
  auto length = [&](double* x) { *x *= scale * factor(); };
  length(&p.kappa_thumb);
  length(&p.kappa_index);
  length(&p.kappa_little);
  for (int f = 0; f < kNumFingers; ++f) {
    for (int k = 0; k < NumBones(f); ++k) length(&p.bone_length[f][k]);
  }
  for (int i = 0; i < 3; ++i) length(&p.thumb_cmc[i]);
  for (int i = 0; i < 2; ++i) {
    length(&p.middle_mcp_offset[i]);
    length(&p.ring_mcp_offset[i]);
  }
  p.palm_angle *= factor();
  p.lambda *= factor();
  p.rho *= factor();
  return p;
}

double MaxDisplacement(const Joints3& a, const Joints3& b) {
  double d = 0;
  for (int i = 0; i < kNumJoints; ++i) d = std::max(d, (a[i] - b[i]).norm());
  return d;
}

}  // namespace

HandProfile RandomProfile(uint64_t seed, double proportion_variation, double scale_min,
                          double scale_max, Handedness handedness) {
  Rng rng(StreamSeed(seed, kProfileStream));
  const double scale = rng.Uniform(scale_min, scale_max);
  // Redraw rather than clamp a draw that breaks a constraint (clamping would
  // pile values up at the bounds); the lambda/rho margins keep the MCPs apart.
  for (int tries = 0; tries < 100; ++tries) {
    HandProfile p = DrawProfile(rng, proportion_variation, scale, handedness);
    if (p.lambda < 0.97 && p.rho > 0.03 && p.lambda - p.rho > 0.05 && p.Validate().ok()) {
      return p;
    }
  }
  // Only reachable with extreme variation: the default hand at the drawn
  // size, valid because a uniform scale keeps every ratio.
  return DrawProfile(rng, 0, scale, handedness);
}

bool IsNearAmbiguous(const AmbiguityMeasures& m, const SynthOptions& o) {
  if (m.palm_extent_px < o.min_palm_extent_px) return true;
  if (m.wrist_plane_angle < o.min_wrist_plane_angle) return true;
  for (double a : m.finger_plane_angle) {
    if (a < o.min_finger_plane_angle) return true;
  }
  return false;
}

AmbiguityMeasures MeasureAmbiguity(const HandProfile& profile, const HandPose& pose,
                                   const CameraIntrinsics& camera) {
  return Measure(profile, pose, camera, ForwardKinematics(profile, pose));
}

absl::StatusOr<SynthSequence> MakeSequence(const SynthOptions& options) {
  if (absl::Status s = ValidateOptions(options); !s.ok()) return s;
  SynthSequence seq;
  seq.profile = RandomProfile(options.seed, options.proportion_variation, options.scale_min,
                              options.scale_max, options.handedness);
  if (absl::Status s = seq.profile.Validate(); !s.ok()) {
    return absl::InternalError(absl::StrCat("synth made an invalid profile: ", s.message()));
  }
  seq.camera.fx = seq.camera.fy = options.focal_px;
  seq.camera.cx = 0.5 * options.image_width;
  seq.camera.cy = 0.5 * options.image_height;
  seq.camera.width = options.image_width;
  seq.camera.height = options.image_height;

  const ModelLimits& limits = seq.profile.limits;
  Rng rng(StreamSeed(options.seed, kMotionStream));
  const View view = MakeView(options.camera, rng);
  const FrameCheck check(seq.profile, seq.camera, options);

  auto compose = [&](const Articulation& art, const Rigid& rigid) {
    HandPose pose;
    ApplyArticulation(limits, art, &pose);
    ApplyRigid(view, rigid, &pose);
    return pose;
  };

  // Starting pose: rejection sampling over the whole view.
  State cur;
  HandPose cur_pose;
  Joints3 cur_joints;
  bool found = false;
  constexpr int kStartTries = 2000;
  for (int t = 0; t < kStartTries && !found; ++t) {
    cur.gesture = rng.Index(kGestures.size());
    cur.art = Keyframe(cur.gesture, rng);
    cur.rigid = RandomRigid(view, rng);
    cur_pose = compose(cur.art, cur.rigid);
    found = check.Ok(cur_pose, &cur_joints);
  }
  if (!found) {
    return absl::InvalidArgumentError(
        absl::StrCat("synth options leave no valid starting pose in ", kStartTries,
                     " tries: the hand does not fit the image (image_width/height, focal_px, "
                     "image_margin_px) or the ambiguity thresholds are too strict"));
  }

  const auto frames = static_cast<size_t>(options.frames);
  seq.poses.reserve(frames);
  seq.joints.reserve(frames);
  seq.poses.push_back(cur_pose);
  seq.joints.push_back(cur_joints);

  const double max_step = options.max_joint_speed / options.fps;
  std::vector<HandPose> seg_poses;
  std::vector<Joints3> seg_joints;
  constexpr int kSegmentTries = 30;
  while (seq.poses.size() < frames) {
    const int n = std::max(1, static_cast<int>(std::lround(rng.Uniform(0.5, 1.3) * options.fps)));
    const int emit = static_cast<int>(std::min<size_t>(n, frames - seq.poses.size()));
    ++seq.stats.segments;
    bool accepted = false;
    for (int attempt = 0; attempt < kSegmentTries && !accepted; ++attempt) {
      State next;
      // Mostly a new gesture; sometimes the same one re-posed.
      next.gesture = cur.gesture;
      if (rng.Uniform() < 0.75) {
        next.gesture = (cur.gesture + 1 + rng.Index(kGestures.size() - 1)) % kGestures.size();
      }
      next.art = Keyframe(next.gesture, rng);
      next.rigid = StepRigid(cur.rigid, view, rng);
      // The fingers move within a sub-window of the segment so they do not
      // start and stop in lockstep with the wrist.
      const double a0 = rng.Uniform(0, 0.25), a1 = rng.Uniform(0.75, 1.0);
      seg_poses.clear();
      seg_joints.clear();
      const Joints3* prev = &seq.joints.back();
      bool ok = true;
      for (int i = 1; i <= emit && ok; ++i) {
        const double u = static_cast<double>(i) / n;
        const HandPose pose = compose(Blend(cur.art, next.art, Ease((u - a0) / (a1 - a0))),
                                      Blend(cur.rigid, next.rigid, Ease(u)));
        Joints3 joints;
        ok = check.Ok(pose, &joints) && MaxDisplacement(joints, *prev) <= max_step;
        seg_poses.push_back(pose);
        seg_joints.push_back(joints);
        prev = &seg_joints.back();
      }
      if (!ok) {
        ++seq.stats.rejected_candidates;
        continue;
      }
      accepted = true;
      cur = next;
    }
    if (!accepted) {
      // Holding the last frame always passes every check.
      ++seq.stats.held_segments;
      seg_poses.assign(emit, seq.poses.back());
      seg_joints.assign(emit, seq.joints.back());
    }
    seq.poses.insert(seq.poses.end(), seg_poses.begin(), seg_poses.end());
    seq.joints.insert(seq.joints.end(), seg_joints.begin(), seg_joints.end());
  }

  if (options.handedness == Handedness::kLeft) {
    for (Joints3& j : seq.joints) MirrorJoints(&j);
  }
  seq.timestamps_s.resize(frames);
  for (size_t i = 0; i < frames; ++i) seq.timestamps_s[i] = static_cast<double>(i) / options.fps;
  return seq;
}

absl::StatusOr<std::vector<SynthSequence>> MakeSequences(const SynthOptions& options, int users) {
  if (users < 0) {
    return absl::InvalidArgumentError(absl::StrCat("synth: users must be >= 0, got ", users));
  }
  std::vector<SynthSequence> out;
  out.reserve(users);
  for (int i = 0; i < users; ++i) {
    SynthOptions o = options;
    o.seed = options.seed + static_cast<uint64_t>(i);
    absl::StatusOr<SynthSequence> s = MakeSequence(o);
    if (!s.ok()) return s.status();
    out.push_back(*std::move(s));
  }
  return out;
}

}  // namespace handlift
