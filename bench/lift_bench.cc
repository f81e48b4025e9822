// One frame's lift, single thread: cold (no previous frame) and warm
// (sequence mode, warm-started from the previous frame), 11 and 21 joints.
// Frames come from a synthetic egocentric sequence with its true profile.
// BM_LiftWarmManyUsers is a server's situation: 200 users, each with its
// own profile and so its own tables, lifted in turn, so the tables are
// mostly not in the cache.
//
//   build/bench/lift_bench --benchmark_min_time=2
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <random>
#include <vector>

#include "handlift/core/lifter.h"
#include "handlift/core/synth.h"

namespace handlift {
namespace {

struct Fixture {
  std::shared_ptr<const HandProfile> profile;
  CameraIntrinsics camera;
  std::vector<Keypoints2D> frames11, frames21;
};

const Fixture& GetFixture() {
  static const Fixture* fixture = [] {
    auto* f = new Fixture;
    SynthOptions o;
    o.seed = 7;
    o.frames = 600;
    auto seq = MakeSequence(o);
    if (!seq.ok()) {
      std::fprintf(stderr, "synth failed: %s\n", std::string(seq.status().message()).c_str());
      std::abort();
    }
    f->profile = std::make_shared<const HandProfile>(seq->profile);
    f->camera = seq->camera;
    std::mt19937 rng(1);
    std::normal_distribution<double> noise(0, 2.0);  // a good 2D detector
    for (const Joints3& j : seq->joints) {
      Keypoints2D k11, k21;
      for (int i = 0; i < kNumJoints; ++i) {
        const Eigen::Vector2d px = f->camera.Project(j[i]) + Eigen::Vector2d(noise(rng), noise(rng));
        k21.Set(i, px);
        if ((RequiredJointsMask() >> i) & 1u) k11.Set(i, px);
      }
      f->frames11.push_back(k11);
      f->frames21.push_back(k21);
    }
    return f;
  }();
  return *fixture;
}

void BM_LiftCold(benchmark::State& state) {
  const Fixture& f = GetFixture();
  const auto& frames = state.range(0) == 11 ? f.frames11 : f.frames21;
  auto lifter = Lifter::Create(f.profile);
  if (!lifter.ok()) {
    state.SkipWithError("lifter");
    return;
  }
  size_t i = 0;
  for (auto _ : state) {
    auto r = lifter->Lift(frames[i], f.camera);
    benchmark::DoNotOptimize(r);
    i = (i + 1) % frames.size();
  }
  state.counters["frames/s"] = benchmark::Counter(state.iterations(), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_LiftCold)->Arg(11)->Arg(21);

// frames/s, and the fraction of lifts that were tracked (LiftOptions::track).
void SetLiftCounters(benchmark::State& state, int64_t tracked) {
  state.counters["frames/s"] = benchmark::Counter(state.iterations(), benchmark::Counter::kIsRate);
  state.counters["tracked"] =
      static_cast<double>(tracked) / std::max<int64_t>(1, state.iterations());
}

void BM_LiftWarm(benchmark::State& state) {
  const Fixture& f = GetFixture();
  const auto& frames = state.range(0) == 11 ? f.frames11 : f.frames21;
  LiftOptions options;
  options.track = state.range(1) != 0;
  auto lifter = Lifter::Create(f.profile, options);
  if (!lifter.ok()) {
    state.SkipWithError("lifter");
    return;
  }
  SequenceLifter seq(*lifter);
  size_t i = 0;
  int64_t tracked = 0;
  for (auto _ : state) {
    auto r = seq.Lift(frames[i], f.camera);
    tracked += r.ok() && (r->flags & kTracked) != 0;
    benchmark::DoNotOptimize(r);
    if (++i == frames.size()) {
      i = 0;
      seq.Reset();  // the sequence does not loop smoothly
    }
  }
  SetLiftCounters(state, tracked);
}
// track 1: LiftOptions::track (the default); 0: every frame searched.
BENCHMARK(BM_LiftWarm)->ArgNames({"joints", "track"})->ArgsProduct({{11, 21}, {0, 1}});

struct UserStream {
  CameraIntrinsics camera;
  std::vector<Keypoints2D> frames;
  std::unique_ptr<SequenceLifter> lifter;
};

// n synthetic users' streams (seeds 1000.., 60 frames each, the joints of
// `mask` with N(0, sigma_px^2) noise), each with a SequenceLifter of its own
// true profile. Empty, with the benchmark skipped, if one cannot be made.
std::vector<UserStream> MakeUserStreams(benchmark::State& state, int n, JointMask mask,
                                        double sigma_px, const LiftOptions& options) {
  std::vector<UserStream> users;
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0, sigma_px);
  for (int u = 0; u < n; ++u) {
    SynthOptions o;
    o.seed = 1000 + u;
    o.frames = 60;
    auto seq = MakeSequence(o);
    if (!seq.ok()) {
      state.SkipWithError("synth");
      return {};
    }
    auto lifter = Lifter::Create(std::make_shared<const HandProfile>(seq->profile), options);
    if (!lifter.ok()) {
      state.SkipWithError("lifter");
      return {};
    }
    UserStream us;
    us.camera = seq->camera;
    for (const Joints3& j : seq->joints) {
      Keypoints2D k;
      for (int i = 0; i < kNumJoints; ++i) {
        if (((mask >> i) & 1u) == 0) continue;
        k.Set(i, us.camera.Project(j[i]) + Eigen::Vector2d(noise(rng), noise(rng)));
      }
      us.frames.push_back(k);
    }
    us.lifter = std::make_unique<SequenceLifter>(*lifter);
    users.push_back(std::move(us));
  }
  return users;
}

// The many-user benchmarks' order of lifts: every user's frame k, then every
// user's frame k + 1; at the end all streams start over together.
struct Rotation {
  std::vector<UserStream>* users;
  size_t count;  // users in the rotation: the first `count`
  size_t user = 0, frame = 0;
  UserStream& Current() { return (*users)[user]; }
  void Next() {
    if (++user < count) return;
    user = 0;
    if (++frame < (*users)[0].frames.size()) return;
    frame = 0;
    for (size_t u = 0; u < count; ++u) (*users)[u].lifter->Reset();
  }
};

void BM_LiftWarmManyUsers(benchmark::State& state) {
  constexpr int kUsers = 200;
  LiftOptions options;
  options.track = state.range(1) != 0;
  std::vector<UserStream> users = MakeUserStreams(
      state, kUsers, state.range(0) == 21 ? kAllJointsMask : RequiredJointsMask(), 2.0, options);
  if (users.empty()) return;
  Rotation rotation{&users, kUsers};
  int64_t tracked = 0;
  for (auto _ : state) {
    UserStream& us = rotation.Current();
    auto r = us.lifter->Lift(us.frames[rotation.frame], us.camera);
    tracked += r.ok() && (r->flags & kTracked) != 0;
    benchmark::DoNotOptimize(r);
    rotation.Next();
  }
  SetLiftCounters(state, tracked);
}
BENCHMARK(BM_LiftWarmManyUsers)->ArgNames({"joints", "track"})->ArgsProduct({{11, 21}, {0, 1}});

// BM_LiftWarmManyUsers with the caches disturbed before each lift, as the
// server's lifts are: a lift runs on a gRPC thread between socket reads
// and writes, the kernel's loopback and the other 199 sessions' frames, so
// the lifter's code and data are rarely where the previous lift left them
// (a tracked lift takes 16-18 us in place against 11-12 us here;
// docs/performance.md). evict_kib of memory is written before each lift,
// outside the timed region (manual time): 0 as above, 1024 (more than an
// L2 cache), 65536 (more than any cache). With warm_code another user's
// lift runs first, untimed, so only this user's own data is cold. Fixed
// iterations, since each 64 MiB eviction takes ~1.5 ms: the first 15
// frames of every user's stream, 93 % of them tracked.
void BM_LiftWarmManyUsersEvicted(benchmark::State& state) {
  constexpr int kUsers = 200;
  const size_t evict_bytes = static_cast<size_t>(state.range(0)) * 1024;
  const bool warm_code = state.range(1) != 0;
  // One more user than the rotation: the one that warms the code.
  std::vector<UserStream> users = MakeUserStreams(state, kUsers + 1, kAllJointsMask, 1.0, {});
  if (users.empty()) return;
  Rotation rotation{&users, kUsers};
  size_t warm_frame = 0;
  std::vector<uint8_t> evict(std::max<size_t>(evict_bytes, 64));
  int64_t tracked = 0;
  uint8_t stamp = 0;
  for (auto _ : state) {
    ++stamp;
    for (size_t b = 0; b < evict_bytes; b += 64) evict[b] = stamp;
    benchmark::ClobberMemory();
    if (warm_code) {
      // Another user's lift, untimed (one outside the rotation, so the
      // timed users' sequences are untouched): the code and anything users
      // share are back in the caches, this user's own data is not.
      UserStream& other = users[kUsers];
      auto o = other.lifter->Lift(other.frames[warm_frame], other.camera);
      benchmark::DoNotOptimize(o);
      if (++warm_frame == other.frames.size()) {
        warm_frame = 0;
        other.lifter->Reset();
      }
    }
    UserStream& us = rotation.Current();
    const auto t0 = std::chrono::steady_clock::now();
    auto r = us.lifter->Lift(us.frames[rotation.frame], us.camera);
    benchmark::DoNotOptimize(r);
    const auto t1 = std::chrono::steady_clock::now();
    state.SetIterationTime(std::chrono::duration<double>(t1 - t0).count());
    tracked += r.ok() && (r->flags & kTracked) != 0;
    rotation.Next();
  }
  SetLiftCounters(state, tracked);
}
BENCHMARK(BM_LiftWarmManyUsersEvicted)
    ->ArgNames({"evict_kib", "warm_code"})
    ->Args({0, 0})
    ->Args({1024, 0})
    ->Args({65536, 0})
    ->Args({65536, 1})
    ->Iterations(3000)
    ->UseManualTime();

void BM_BuildTables(benchmark::State& state) {
  const Fixture& f = GetFixture();
  int fresh = 0;
  for (auto _ : state) {
    HandProfile p = *f.profile;
    // A new ratio each time defeats the cache: this is a fresh user's cost.
    p.bone_length[1][0] *= 1.0 + 1e-4 * static_cast<double>(++fresh);
    auto t = GetHandTables(p);
    benchmark::DoNotOptimize(t);
  }
}
BENCHMARK(BM_BuildTables)->Unit(benchmark::kMillisecond);

// All five tables of a new hand: what opening a session with a stored
// profile, or finishing a calibration, costs on top of the solve.
void BM_BuildTablesNewHand(benchmark::State& state) {
  const Fixture& f = GetFixture();
  int fresh = 0;
  for (auto _ : state) {
    HandProfile p = *f.profile;
    ++fresh;
    for (int finger = 0; finger < kNumFingers; ++finger) {
      p.bone_length[finger][0] *= 1.0 + 1e-4 * static_cast<double>(fresh);
    }
    auto t = GetHandTables(p);
    benchmark::DoNotOptimize(t);
  }
}
BENCHMARK(BM_BuildTablesNewHand)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace handlift

BENCHMARK_MAIN();
