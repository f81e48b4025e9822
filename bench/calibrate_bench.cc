// Auto-calibration time (issue 3, acceptance 3): 120 frames of a synthetic
// user (all 21 joints, sigma = 2 px, kappa_I known) through Create(),
// AddFrame() x 120 and Solve(), one thread.
//
//   taskset -c 0 build-calib/bench/calibrate_bench
//
// Every iteration calibrates a different user, so the lookup tables of the
// profiles a calibration visits are built inside the timed region (only the
// initial profile's tables are shared, as they are in the service). Figures:
// docs/calibration.md.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <random>
#include <vector>

#include "handlift/core/calibrator.h"
#include "handlift/core/synth.h"

namespace handlift {
namespace {

// Users per benchmark; BM_Solve gets users of its own (cold tables again).
constexpr int kUsers = 24;

struct User {
  HandProfile truth;
  CameraIntrinsics camera;
  std::vector<Keypoints2D> frames;  // 120 varied frames
};

const std::vector<User>& Users() {
  static const std::vector<User>* users = [] {
    auto* v = new std::vector<User>;
    for (int u = 0; u < 2 * kUsers; ++u) {
      SynthOptions o;
      o.seed = 5000 + u;
      o.frames = 1200;
      auto seq = MakeSequence(o);
      if (!seq.ok()) {
        std::fprintf(stderr, "synth failed: %s\n", std::string(seq.status().message()).c_str());
        std::abort();
      }
      User user;
      user.truth = seq->profile;
      user.camera = seq->camera;
      std::mt19937 rng(u);
      std::normal_distribution<double> noise(0, 2.0);
      for (size_t n = 0; n < seq->joints.size(); n += 10) {  // 120 frames over 40 s
        Keypoints2D k;
        for (int j = 0; j < kNumJoints; ++j) {
          k.Set(j, seq->camera.Project(seq->joints[n][j]) +
                       Eigen::Vector2d(noise(rng), noise(rng)));
        }
        user.frames.push_back(k);
      }
      v->push_back(std::move(user));
    }
    return v;
  }();
  return *users;
}

CalibratorOptions OptionsFor(const User& u) {
  CalibratorOptions o;
  o.known_kappa_index_m = u.truth.kappa_index;
  return o;
}

// The whole calibration of 120 frames, one user per iteration.
void BM_Calibrate120Frames(benchmark::State& state) {
  const std::vector<User>& users = Users();
  // The initial profile's tables are warm in a running service.
  (void)Calibrator::Create(users[0].camera, Handedness::kRight, HandProfile::DefaultAdult());
  size_t i = 0;
  double worst_median_mm = 0;
  for (auto _ : state) {
    const User& u = users[i++ % kUsers];
    auto res = CalibrateFrom2D(u.frames, u.camera, Handedness::kRight,
                               HandProfile::DefaultAdult(), OptionsFor(u));
    if (!res.ok()) {
      state.SkipWithError(std::string(res.status().message()).c_str());
      return;
    }
    state.PauseTiming();
    std::vector<double> e;
    for (int f = 0; f < kNumFingers; ++f) {
      for (int k = 0; k < NumBones(f); ++k) {
        e.push_back(1e3 * std::abs(res->profile.bone_length[f][k] - u.truth.bone_length[f][k]));
      }
    }
    std::nth_element(e.begin(), e.begin() + e.size() / 2, e.end());
    worst_median_mm = std::max(worst_median_mm, e[e.size() / 2]);
    state.ResumeTiming();
  }
  state.counters["worst_user_median_bone_err_mm"] = worst_median_mm;
}
BENCHMARK(BM_Calibrate120Frames)->Unit(benchmark::kMillisecond)->Iterations(kUsers);

// AddFrame alone (the per-frame cost a stream pays while calibrating).
void BM_AddFrame(benchmark::State& state) {
  const User& u = Users()[0];
  auto cal = Calibrator::Create(u.camera, Handedness::kRight, HandProfile::DefaultAdult(),
                                OptionsFor(u));
  size_t i = 0;
  for (auto _ : state) {
    if (i > 0 && i % u.frames.size() == 0) {
      state.PauseTiming();
      cal = Calibrator::Create(u.camera, Handedness::kRight, HandProfile::DefaultAdult(),
                               OptionsFor(u));
      state.ResumeTiming();
    }
    benchmark::DoNotOptimize((*cal)->AddFrame(u.frames[i++ % u.frames.size()]));
  }
}
BENCHMARK(BM_AddFrame)->Unit(benchmark::kMicrosecond);

// Solve() alone on 120 kept frames, one user per iteration.
void BM_Solve(benchmark::State& state) {
  const std::vector<User>& users = Users();
  size_t i = 0;
  for (auto _ : state) {
    state.PauseTiming();
    const User& u = users[kUsers + i++ % kUsers];
    auto cal = Calibrator::Create(u.camera, Handedness::kRight, HandProfile::DefaultAdult(),
                                  OptionsFor(u));
    for (const Keypoints2D& k : u.frames) (void)(*cal)->AddFrame(k);
    state.ResumeTiming();
    auto res = (*cal)->Solve();
    if (!res.ok()) {
      state.SkipWithError(std::string(res.status().message()).c_str());
      return;
    }
  }
}
BENCHMARK(BM_Solve)->Unit(benchmark::kMillisecond)->Iterations(kUsers);

}  // namespace
}  // namespace handlift

BENCHMARK_MAIN();
