// Helpers shared by the core tests: projection of synthetic joints and the
// paper's PCK/AUC metric.
#ifndef HANDLIFT_TESTS_CORE_TEST_UTIL_H_
#define HANDLIFT_TESTS_CORE_TEST_UTIL_H_

#include <fstream>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "handlift/core/lifter.h"

namespace handlift::testing {

// Projects 3D joints to pixels, keeps the joints in `mask`, adds N(0, sigma^2).
inline Keypoints2D Project(const CameraIntrinsics& cam, const Joints3& joints, JointMask mask,
                           double sigma = 0, std::mt19937* rng = nullptr) {
  Keypoints2D k;
  std::normal_distribution<double> noise(0, sigma > 0 ? sigma : 1);
  for (int j = 0; j < kNumJoints; ++j) {
    if (!((mask >> j) & 1u)) continue;
    Eigen::Vector2d px = cam.Project(joints[j]);
    if (sigma > 0) px += Eigen::Vector2d(noise(*rng), noise(*rng));
    k.Set(j, px);
  }
  return k;
}

// The shared STB B1Counting ground truth (joints3d.csv, mm -> m) and its
// camera (camera.json, fixed here: checked by the io tests), or nullopt if
// ../shared is absent. Core tests read it without the io library.
inline std::optional<std::vector<Joints3>> ReadStbJoints() {
  // Appended rather than `std::string(...) + "..."`: at -O1 GCC 12 reports a
  // false -Warray-bounds inside that operator+.
  std::string path = HANDLIFT_SHARED_DIR;
  path += "/data/stb_b1counting/joints3d.csv";
  std::ifstream in(path);
  if (!in) return std::nullopt;
  std::string line;
  std::getline(in, line);
  std::vector<Joints3> truth;
  while (std::getline(in, line)) {
    int f, j;
    double x, y, z;
    char c;
    std::istringstream ss(line);
    ss >> f >> c >> j >> c >> x >> c >> y >> c >> z;
    if (f >= static_cast<int>(truth.size())) truth.resize(f + 1);
    truth[f][j] = Eigen::Vector3d(x, y, z) / 1000.0;
  }
  return truth;
}
inline const CameraIntrinsics kStbCamera{822.79041, 822.79041, 318.47345, 250.31296, 640, 480};

// Area under the PCK curve over 20..50 mm in 2 mm steps, normalised to [0,1].
inline double Auc(const std::vector<double>& errors_mm) {
  std::vector<double> pck;
  for (int t = 20; t <= 50; t += 2) {
    int c = 0;
    for (double e : errors_mm) c += e <= t;
    pck.push_back(static_cast<double>(c) / errors_mm.size());
  }
  double area = 0;
  for (size_t i = 0; i + 1 < pck.size(); ++i) area += 0.5 * (pck[i] + pck[i + 1]) * 2.0;
  return area / 30.0;
}

}  // namespace handlift::testing

#endif  // HANDLIFT_TESTS_CORE_TEST_UTIL_H_
