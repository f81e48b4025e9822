// Fast Lifting (paper Algorithm 1, §2.4-2.5): 2D keypoints -> a 3D hand pose
// that obeys the skeleton exactly and re-projects onto the input.
#ifndef HANDLIFT_CORE_LIFTER_H_
#define HANDLIFT_CORE_LIFTER_H_

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "handlift/core/camera.h"
#include "handlift/core/finger_table.h"
#include "handlift/core/hand_model.h"
#include "handlift/core/hand_profile.h"
#include "handlift/core/joints.h"

namespace handlift {

// One frame of 2D keypoints. Joints not in `present` are ignored.
struct Keypoints2D {
  std::array<Eigen::Vector2d, kNumJoints> px;  // pixels
  // In [0, 1]; 1 if unknown. 0 is a detector's "not seen": the lifter
  // treats the joint as absent, as the service does.
  std::array<float, kNumJoints> confidence;
  JointMask present = 0;
  Keypoints2D() {
    px.fill(Eigen::Vector2d::Zero());
    confidence.fill(1.0f);
  }
  void Set(int joint, const Eigen::Vector2d& p, float conf = 1.0f) {
    px[joint] = p;
    confidence[joint] = conf;
    present |= 1u << joint;
  }
  bool Has(int joint) const { return (present >> joint) & 1u; }
};

// The ambiguous cases of §2.4, as bits of LiftResult::flags.
enum LiftFlag : uint32_t {
  // The palm's joints project (almost) to one image point (Fig. 6 i).
  kPalmCollapsed = 1u << 0,
  // The wrist's ray lies (almost) in the plane of its constraint circle
  // (Fig. 6 iii).
  kWristRayInCirclePlane = 1u << 1,
  // Two palm poses (the mirror pair of a planar triangle) fit about equally.
  kPalmFlipAmbiguous = 1u << 2,
  // Both intersections of the thumb MCP ray with its sphere are compliant.
  kThumbMcpAmbiguous = 1u << 3,
  // Finger f's plane (almost) contains its tip's ray (Fig. 6 v): bit 8 + f.
  kFingerPlaneContainsRayBase = 1u << 8,
  // A previous frame was used to pick among ambiguous solutions.
  kResolvedFromPrevious = 1u << 16,
  // The solution ran into a joint limit (the input is not compliant).
  kHitLimits = 1u << 17,
  // Tracked from the previous frame (Lifter::Track) without the full
  // search. kPalmFlipAmbiguous, which takes the search's second palm fit
  // to tell, is then set only with LiftOptions::track_tests_palm_flip; the
  // other bits are tested as the search tests them, and any of them set
  // kResolvedFromPrevious too.
  kTracked = 1u << 18,
};
constexpr uint32_t FingerPlaneFlag(int f) { return kFingerPlaneContainsRayBase << f; }

struct LiftOptions {
  int max_iterations = 10;           // Gauss-Newton cap (palm; joint refinement)
  double tolerance_px = 1e-3;        // palm: stop when the update moves < this
  // The joint refinement stops when an iteration lowers the cost by less
  // than this fraction of it, or the next one would by the ratio of the last
  // two decreases. Exact input keeps converging geometrically and runs to
  // max_iterations; on noisy input the last percent of the cost is well
  // inside the noise (on STB at 3 px, 1e-2 and 0 differ by 0.001 AUC) and
  // the iterations it took were half the lift's time.
  double refine_tolerance = 1e-2;
  // A tracked frame's refinement (it starts from the previous pose, near
  // the answer) also stops after a lightly damped step whose actual
  // decrease its Gauss-Newton model predicted to within this many
  // refine_tolerance x cost: the cost is then quadratic where the step
  // landed, so the step reached the minimum about as well as another would.
  // That saves the iteration which only finds out (21 keypoints,
  // scripts/lift_instructions.sh: -28/-19/-10 % instructions per frame at
  // 0.3/1/3 px; on 96 synthetic users the error moved by less than 2
  // standard errors, except +2 % at 0.3 px, scripts/lift_accuracy.py). Not for searched
  // frames: from a far start the model can agree on one step and the next
  // linearisation still find more (docs/performance.md, session 16). 0: off.
  double track_model_agreement = 1.0;
  // Levenberg-Marquardt steps per finger chain in the decomposed solve,
  // before the joint refinement, for chains with observed middle joints.
  // (A chain seen only at its tip is left to the joint refinement: the tip
  // search already fits its one point.)
  int chain_iterations = 2;
  // Whether those steps are taken for the four fingers too, or only for the
  // thumb, whose two MCP candidates are told apart by their refined chains.
  // Off by default: the joint refinement does as well from the tip search's
  // table pose, and better under noise (21 keypoints, `handlift eval` on
  // STB at 3 px: AUC 0.9629 / 0.7094 against 0.9615 / 0.6954; synthetic
  // hands at 5 px: 0.902 / 0.707 against 0.888 / 0.689), in fewer steps.
  bool refine_finger_chains = false;
  // The joint refinement holds an angle at its limit for a step when the
  // gradient pushes it outward (an active set), so the step it takes is the
  // one its quadratic model predicts; without it the step is clamped
  // afterwards, and is often rejected. On synthetic hands with noise it is
  // the more accurate (11 keypoints at 2 px: unaligned AUC 0.769 -> 0.809)
  // and takes 14% fewer instructions. The calibrator turns it off: on STB
  // its estimate from 2D is better without (aligned AUC 0.949 against
  // 0.938).
  bool hold_bounds = true;
  bool use_all_joints = true;        // use PIP/DIP/CMC when present
  // Weight of the "least bent" prior (the paper's l1 choice) against the
  // reprojection error, for what the keypoints leave undetermined (a tip's
  // depth along its ray, with 11 keypoints): a bend of 1 rad from straight
  // (in a sequence: from the previous frame) costs as much as prior_px times
  // sigma pixels, sigma being the frame's pixel noise estimated from the
  // palm's residual (at least 0.1 px).
  double prior_px = 0.3;
  // Strength of the "least tilted palm" prior. Near a fronto-parallel view
  // the 2D of a small planar palm hardly tells its tilt (foreshortening is
  // second order in the angle), and image noise biases the fit toward
  // tilted, too-near palms. A palm normal at angle t from its viewing ray
  // costs (tilt_prior * sigma * sin t)^2 px^2, where sigma is the pixel noise
  // estimated from the palm's own residual: the MAP weight of a prior
  // exp(-tilt_prior^2 sin^2 t / 2), so exact input is not biased at all and
  // noisy input is steadied. 0 disables it.
  double tilt_prior = 7.0;
  // Thresholds for the ambiguity flags.
  double collapse_px = 4.0;            // palm extent below which it collapsed
  double ray_plane_angle_deg = 8.0;    // ray-in-plane angle
  double flip_ratio = 1.5;             // residual ratio below which flips tie
  // SequenceLifter: whether a frame is first tracked from the previous one
  // (Lifter::Track), falling back to the full search when the tracked pose
  // does not fit. Tracking skips the palm candidates and the table
  // searches, most of a lift's time.
  bool track = true;
  // Tracking's gate: the palm's and every finger's RMS re-projection error
  // must be within this many times the stream's noise (estimated from the
  // palm's residual on the last searched frame, as for the priors; at least
  // 0.1 px).
  double track_gate_sigmas = 5.0;
  // SequenceLifter: at least every this many frames the full search runs
  // (warm-started), which can leave a basin tracking would keep; so at most
  // track_search_every - 1 frames in a row are tracked. 0: no limit.
  int track_search_every = 30;
  // Whether a tracked frame also tests the palm's mirror pose, as the
  // search does, so that kPalmFlipAmbiguous is set on tracked frames too.
  // It takes the search's two palm fits on every tracked frame, and the
  // whole mirror solution wherever its palm cost cannot rule it out: about
  // twice the instructions per lift (scripts/lift_instructions.sh, 21
  // keypoints: +83 %, +92 %, +114 % at 0.3, 1, 3 px). Off: tracked frames
  // leave the flag clear, and the searched ones (at least one in
  // track_search_every) set it.
  bool track_tests_palm_flip = false;
  // SequenceLifter: a frame due for the periodic search (track_search_every)
  // is tracked like the others, and its search is left pending
  // (SequenceLifter::pending_search()) for the caller to run on another
  // thread; the next Lift() adopts its result, or runs it first if it has
  // not run. Only that frame's answer changes (the tracked pose instead of
  // the searched one): every later frame is lifted bit for bit as without
  // deferral, except that the next frame carries the search's
  // kPalmFlipAmbiguous (with kResolvedFromPrevious) when it is tracked.
  // The server runs the pending search at nice 19 after the reply, so that
  // the ~5x longer lift holds up neither the frame's reply nor the frames
  // queued behind it. A due frame that does not track is searched at once,
  // as without deferral.
  bool defer_periodic_search = false;
  FingerTableOptions tables;
};

struct LiftResult {
  Joints3 joints;         // camera frame, metres, MediaPipe order
  HandPose pose;          // the model's parameters (see hand_model.h)
  Eigen::Matrix3d hand_rotation;      // R_hand (mirrored for a left hand)
  Eigen::Matrix3d relative_rotation;  // R_rel
  Eigen::Vector3d wrist;              // o
  // Gauss-Newton iterations of the palm fit (searched frames) plus those of
  // the joint refinement that ends every lift (tracked frames: only those).
  int iterations = 0;
  double residual_px = 0;  // RMS reprojection error over the used joints
  // The frame's pixel noise as estimated from the palm's residual (clamped
  // to [0.1, 10]); it weighs the priors. A tracked frame (kTracked) reports
  // the stream's noise it was tracked with.
  double noise_px = 0;
  uint32_t flags = 0;      // LiftFlag bits
};

class PendingSearch;

// Lifts single frames. Immutable after Create(); Lift() is const and
// thread-safe.
class Lifter {
 public:
  // Validates the profile and the options (InvalidArgument naming the
  // field) and builds (or fetches cached) lookup tables.
  static absl::StatusOr<Lifter> Create(std::shared_ptr<const HandProfile> profile,
                                       const LiftOptions& options = {});

  // Lifts one frame. `warm_start`, if given, is the previous frame's pose
  // (right-hand model coordinates, as in LiftResult::pose) and is used to
  // initialise the iteration and to resolve ambiguities; a rotation off by
  // up to 1e-3 (a pose stored in floats) is first made the nearest rotation,
  // and angles beyond the profile's limits are clamped. Every joint of a
  // result is in front of the camera (z > 1 mm).
  // Errors: InvalidArgument naming the joint when a required joint is
  // missing or a coordinate is not finite or beyond
  // CameraIntrinsics::kMaxPixelCoordinate; naming the camera's field when
  // it is invalid; naming warm_start's field when it is not finite, its
  // wrist is not in front of the camera or its hand_rotation is not a
  // rotation; and when no hand in front of the camera fits the keypoints
  // (the palm's keypoints nearly coincide, or the best fit would put a
  // joint behind the camera).
  absl::StatusOr<LiftResult> Lift(const Keypoints2D& keypoints,
                                  const CameraIntrinsics& camera,
                                  const HandPose* warm_start = nullptr) const;

  // Lifts one frame of a stream by refining `previous` (the previous
  // frame's pose) instead of searching; the result has kTracked set. When
  // the refined pose does not fit within LiftOptions::track_gate_sigmas
  // times `stream_noise_px` (the stream's pixel noise: a recent searched
  // frame's LiftResult::noise_px) the frame is lifted exactly as
  // Lift(keypoints, camera, &previous) would, without kTracked.
  // Errors: as Lift(), `previous` checked as Lift()'s warm_start is;
  // InvalidArgument if stream_noise_px is negative or not finite.
  absl::StatusOr<LiftResult> Track(const Keypoints2D& keypoints, const CameraIntrinsics& camera,
                                   const HandPose& previous, double stream_noise_px) const;

  const HandProfile& profile() const { return *profile_; }
  const std::shared_ptr<const HandProfile>& shared_profile() const {
    return profile_;
  }
  const LiftOptions& options() const { return options_; }

 private:
  friend class SequenceLifter;
  friend class PendingSearch;
  // Tracks when stream_noise_px >= 0, else searches. `previous_joints`, if
  // given, must be ForwardKinematics of `previous` under this lifter's
  // profile in the right-hand model frame (what `model_joints` received for
  // the frame that returned `previous`): tracking then starts from them
  // instead of computing them again. `model_joints`, if given, receives the
  // result's joints in that frame (not mirrored for a left hand).
  absl::StatusOr<LiftResult> LiftFrame(const Keypoints2D& keypoints, const CameraIntrinsics& camera,
                                       const HandPose* previous, double stream_noise_px,
                                       const Joints3* previous_joints = nullptr,
                                       Joints3* model_joints = nullptr) const;
  Lifter(std::shared_ptr<const HandProfile> profile,
         std::shared_ptr<const HandTables> tables, const LiftOptions& options)
      : profile_(std::move(profile)),
        palm_(PalmShape::FromProfile(*profile_)),
        tables_(std::move(tables)),
        options_(options) {}
  std::shared_ptr<const HandProfile> profile_;
  PalmShape palm_;  // the profile's, derived once
  std::shared_ptr<const HandTables> tables_;
  LiftOptions options_;
};

// A periodic full search that a SequenceLifter left for another thread
// (LiftOptions::defer_periodic_search). Holds its own copy of everything it
// needs: safe to run while the SequenceLifter goes on.
class PendingSearch {
 public:
  PendingSearch(Lifter lifter, const Keypoints2D& keypoints, const CameraIntrinsics& camera,
                const HandPose& previous)
      : lifter_(std::move(lifter)), keypoints_(keypoints), camera_(camera), previous_(previous) {}
  // Runs the search unless it has already started (on any thread); true if
  // this call ran it. Thread-safe; never blocks on another thread.
  bool Run();
  // Whether Run() has finished.
  bool done() const { return state_.load(std::memory_order_acquire) == kDone; }

 private:
  friend class SequenceLifter;
  enum State { kQueued, kRunning, kDone };
  struct Outcome {
    absl::StatusOr<LiftResult> result = absl::UnknownError("not run");
    Joints3 joints;  // model frame, as LiftFrame's model_joints
  };
  Outcome Compute() const;
  // The outcome: Run()'s when it has finished, else computed here.
  Outcome Resolve();

  const Lifter lifter_;
  const Keypoints2D keypoints_;
  const CameraIntrinsics camera_;
  const HandPose previous_;
  std::atomic<int> state_{kQueued};
  Outcome outcome_;  // written by the thread that moved state_ to kRunning
};

// Lifts a stream: tracks every frame from the previous result
// (LiftOptions::track, track_search_every) or warm-starts the full search
// from it, and uses it to resolve ambiguities. Not thread-safe (one per
// stream); cheap to copy (a copy shares the pending search, if any).
class SequenceLifter {
 public:
  explicit SequenceLifter(Lifter lifter) : lifter_(std::move(lifter)) {}
  absl::StatusOr<LiftResult> Lift(const Keypoints2D& keypoints,
                                  const CameraIntrinsics& camera);
  // The periodic search the last Lift() left pending
  // (LiftOptions::defer_periodic_search), for the caller to Run() on
  // another thread before the next Lift(); null if none. Running it is
  // optional: the next Lift() runs it itself if it has not finished.
  const std::shared_ptr<PendingSearch>& pending_search() const { return pending_; }
  // Forgets the previous frame (e.g. after the hand left the view), and any
  // pending search.
  void Reset() {
    previous_.reset();
    previous_joints_.reset();
    pending_.reset();
    carried_flags_ = 0;
    tracked_in_a_row_ = 0;
    searched_noise_px_ = 0;
  }
  // Swaps the profile (e.g. after calibration) keeping the stream state
  // (the previous pose; its joints under the old profile are dropped). A
  // pending search is adopted first, as it would have been under the old
  // profile.
  void SetLifter(Lifter lifter) {
    AdoptPendingSearch();
    lifter_ = std::move(lifter);
    previous_joints_.reset();
  }
  const Lifter& lifter() const { return lifter_; }

 private:
  // Takes the pending search's outcome as the stream state, as if its
  // frame had been searched.
  void AdoptPendingSearch();

  Lifter lifter_;
  std::shared_ptr<PendingSearch> pending_;
  // The adopted search's kPalmFlipAmbiguous, for the next tracked frame.
  uint32_t carried_flags_ = 0;
  std::optional<HandPose> previous_;
  // previous_'s joints under lifter_'s profile, right-hand model frame: a
  // tracked frame starts from them (Lifter::LiftFrame).
  std::optional<Joints3> previous_joints_;
  int tracked_in_a_row_ = 0;
  double searched_noise_px_ = 0;  // the last searched frame's noise_px
};

}  // namespace handlift

#endif  // HANDLIFT_CORE_LIFTER_H_
