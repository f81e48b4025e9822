// The finger pose lookup tables of paper §2.2.
//
// For one finger, a table covers its embedding plane with a square grid in
// plane coordinates (a along v_j, b along the bending normal), in units of
// the finger's total length, so one table serves every hand with the same
// bone-length ratios and limits. Each cell holds the joint angles of the
// skeleton-compliant pose whose tip lands in that cell with the least
// sum |theta| (l1); a cell no compliant pose reaches holds the pose of the
// nearest reached cell.
//
// Tables are immutable after Build() and safe to share between threads.
#ifndef HANDLIFT_CORE_FINGER_TABLE_H_
#define HANDLIFT_CORE_FINGER_TABLE_H_

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "handlift/core/hand_profile.h"

namespace handlift {

struct FingerTableOptions {
  int cells_per_side = 128;   // grid resolution over [-1, 1]^2 (x finger length)
  // Angle samples per joint when building; 0 = auto. In [0, 4096], and at
  // most 1024 for a 3-bone finger (1024^3 poses to vote).
  int samples_per_joint = 0;
  friend bool operator==(const FingerTableOptions&,
                         const FingerTableOptions&) = default;
};

class FingerTable {
 public:
  // Builds the table of a chain of `num_bones` (2 or 3) bones of the given
  // lengths (any unit; only ratios matter) with per-joint limits. Errors:
  // InvalidArgument on bad lengths, limits or options.
  static absl::StatusOr<FingerTable> Build(int num_bones,
                                           const std::array<double, 3>& bones,
                                           const std::array<double, 3>& theta_min,
                                           const std::array<double, 3>& theta_max,
                                           const FingerTableOptions& options);

  // The angles stored for plane point (a, b), in the same unit as the bone
  // lengths given to Build(). Points outside the grid are clamped to it.
  // Writes num_bones() angles to theta. Also reports whether the cell is
  // reachable by a compliant pose.
  void Lookup(double a, double b, double* theta, bool* reachable = nullptr) const;
  // The same, also giving the plane coordinates of the stored pose's tip
  // (in the bone-length unit), so callers scoring many candidate tips need
  // no trigonometry.
  void LookupWithTip(double a, double b, double* theta, double* tip_a, double* tip_b) const;
  // Starts loading the cell of (a, b) into the cache and returns at once. A
  // server holds a table per user, too many to stay cached, so a caller
  // about to look up several points announces them all first and their
  // memory latencies overlap instead of adding up.
  void Prefetch(double a, double b) const;

  int num_bones() const { return num_bones_; }
  int cells_per_side() const { return n_; }
  double finger_length() const { return length_; }
  // Cell size in the bone-length unit.
  double cell_size() const { return 2.0 * length_ / n_; }
  // Fraction of cells reached by some compliant pose.
  double reachable_fraction() const;

 private:
  FingerTable() = default;
  size_t CellIndex(double a, double b) const;
  int num_bones_ = 3;
  int n_ = 0;
  double length_ = 1;
  double inv_cell_ = 1;  // n_ / (2 length_)
  std::array<double, 3> bones_{};
  // Per cell: angles quantised to uint16 over [theta_min, theta_max], and
  // the stored pose's tip quantised to int16 over [-length, length].
  struct Cell {
    std::array<uint16_t, 3> theta;
    std::array<int16_t, 2> tip;
  };
  // cells_[n_ * n_] then reached_[n_ * n_], in one block of huge-page
  // backed memory (core/src/table_memory.h) that copies of the table share.
  std::shared_ptr<const std::byte> storage_;
  const Cell* cells_ = nullptr;
  const uint8_t* reached_ = nullptr;
  std::array<double, 3> qmin_{}, qscale_{};
};

// The five tables of a profile, built together. Immutable, shareable.
struct HandTables {
  std::array<std::shared_ptr<const FingerTable>, kNumFingers> finger;
};

// Builds (or returns cached) tables for a profile. The tables are normalised
// to unit finger length (finger_length() == 1): divide plane coordinates by
// profile.FingerLength(f) before Lookup(). The cache is keyed by the
// bone-length ratios, limits and options; it is thread-safe and bounded.
absl::StatusOr<std::shared_ptr<const HandTables>> GetHandTables(
    const HandProfile& profile, const FingerTableOptions& options = {});

}  // namespace handlift

#endif  // HANDLIFT_CORE_FINGER_TABLE_H_
