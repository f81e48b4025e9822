#include "handlift/core/finger_table.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <new>
#include <tuple>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "table_memory.h"

namespace handlift {

absl::StatusOr<FingerTable> FingerTable::Build(int num_bones, const std::array<double, 3>& bones,
                                               const std::array<double, 3>& theta_min,
                                               const std::array<double, 3>& theta_max,
                                               const FingerTableOptions& options) {
  if (num_bones != 2 && num_bones != 3) {
    return absl::InvalidArgumentError(absl::StrCat("finger table: num_bones must be 2 or 3, got ", num_bones));
  }
  if (options.cells_per_side < 8 || options.cells_per_side > 2048) {
    return absl::InvalidArgumentError(
        absl::StrCat("finger table: cells_per_side must be in [8, 2048], got ", options.cells_per_side));
  }
  if (options.samples_per_joint < 0 || options.samples_per_joint > 4096) {
    return absl::InvalidArgumentError("finger table: samples_per_joint must be in [0, 4096]");
  }
  FingerTable t;
  t.num_bones_ = num_bones;
  t.n_ = options.cells_per_side;
  t.length_ = 0;
  for (int k = 0; k < num_bones; ++k) {
    if (!std::isfinite(bones[k]) || bones[k] <= 0) {
      return absl::InvalidArgumentError(absl::StrCat("finger table: bone ", k, " must be > 0, got ", bones[k]));
    }
    if (!std::isfinite(theta_min[k]) || !std::isfinite(theta_max[k]) || theta_min[k] > theta_max[k]) {
      return absl::InvalidArgumentError(
          absl::StrCat("finger table: joint ", k, " limits must be finite with min <= max, got [",
                       theta_min[k], ", ", theta_max[k], "] rad"));
    }
    t.bones_[k] = bones[k];
    t.length_ += bones[k];
    t.qmin_[k] = theta_min[k];
    t.qscale_[k] = (theta_max[k] - theta_min[k]) / 65535.0;
  }
  const int n = t.n_;
  const double inv_cell = n / (2.0 * t.length_);
  t.inv_cell_ = inv_cell;
  int samples = options.samples_per_joint;
  if (samples == 0) samples = num_bones == 3 ? std::max(48, n / 2) : std::max(256, 4 * n);
  // A build votes samples^num_bones poses: 4096 per joint of a 3-bone
  // finger would be 6.9e10 of them, hours inside Lifter::Create. 1024^3 (the
  // most the automatic choice takes) is the bound; a 2-bone finger's 4096^2
  // is within it.
  constexpr double kMaxVotes = 1024.0 * 1024.0 * 1024.0;
  if (std::pow(static_cast<double>(samples), num_bones) > kMaxVotes) {
    return absl::InvalidArgumentError(absl::StrCat(
        "finger table: samples_per_joint ", samples, " makes ", samples, "^", num_bones,
        " poses to build from, more than 1024^3: at most 1024 for a 3-bone finger"));
  }

  // Pass 1: every sampled compliant pose votes for the cell its tip lands
  // in; the cell keeps the least-l1 pose (the paper's "most probable").
  const size_t cells = static_cast<size_t>(n) * n;
  std::vector<double> best_l1(cells, std::numeric_limits<double>::infinity());
  std::vector<std::array<double, 3>> best(cells, {0, 0, 0});
  auto angle = [&](int k, int i) {
    return samples == 1 ? theta_min[k]
                        : theta_min[k] + (theta_max[k] - theta_min[k]) * i / (samples - 1);
  };
  // The cosine and sine of every sampled angle, per joint; those of the
  // sums phi_k come by angle addition. (A libm sincos per pose and joint
  // was 95 % of a build: 48 ms per new hand, paid when a session opens
  // with a stored profile and when a calibration ends.)
  std::vector<double> th[3], cs[3], sn[3];
  for (int k = 0; k < num_bones; ++k) {
    for (int i = 0; i < samples; ++i) {
      th[k].push_back(angle(k, i));
      cs[k].push_back(std::cos(th[k].back()));
      sn[k].push_back(std::sin(th[k].back()));
    }
  }
  auto vote = [&](double a, double b, double l1, const std::array<double, 3>& pose) {
    const int ia = std::clamp(static_cast<int>((a + t.length_) * inv_cell), 0, n - 1);
    const int ib = std::clamp(static_cast<int>((b + t.length_) * inv_cell), 0, n - 1);
    const size_t c = static_cast<size_t>(ia) * n + ib;
    if (l1 < best_l1[c]) {
      best_l1[c] = l1;
      best[c] = pose;
    }
  };
  for (int i = 0; i < samples; ++i) {
    const double c1 = cs[0][i], s1 = sn[0][i];
    const double a1 = bones[0] * c1, b1 = bones[0] * s1, l1_1 = std::abs(th[0][i]);
    for (int j = 0; j < samples; ++j) {
      const double c2 = c1 * cs[1][j] - s1 * sn[1][j], s2 = s1 * cs[1][j] + c1 * sn[1][j];
      const double a2 = a1 + bones[1] * c2, b2 = b1 + bones[1] * s2;
      const double l1_2 = l1_1 + std::abs(th[1][j]);
      if (num_bones == 2) {
        vote(a2, b2, l1_2, {th[0][i], th[1][j], 0.0});
        continue;
      }
      for (int k = 0; k < samples; ++k) {
        const double c3 = c2 * cs[2][k] - s2 * sn[2][k], s3 = s2 * cs[2][k] + c2 * sn[2][k];
        vote(a2 + bones[2] * c3, b2 + bones[2] * s3, l1_2 + std::abs(th[2][k]),
             {th[0][i], th[1][j], th[2][k]});
      }
    }
  }

  // Pass 2: unreached cells take the pose of the nearest reached cell
  // (Euclidean, by cell centres), by two-pass 8-neighbour propagation of the
  // nearest seed (dead reckoning; exact up to rare ties at cell level).
  // The table's block: cells, then the reached flags (zero-filled).
  std::shared_ptr<std::byte> storage = internal::AllocateTableMemory(cells * (sizeof(Cell) + 1));
  std::byte* const block = storage.get();
  t.storage_ = std::move(storage);
  Cell* const out_cells = std::launder(reinterpret_cast<Cell*>(block));
  std::uninitialized_value_construct_n(out_cells, cells);
  uint8_t* const reached = reinterpret_cast<uint8_t*>(block + cells * sizeof(Cell));
  t.cells_ = out_cells;
  t.reached_ = reached;
  std::vector<int> seed(cells, -1);
  std::vector<double> dist(cells, std::numeric_limits<double>::infinity());
  for (size_t c = 0; c < cells; ++c) {
    if (std::isfinite(best_l1[c])) {
      reached[c] = 1;
      seed[c] = static_cast<int>(c);
      dist[c] = 0;
    }
  }
  auto relax = [&](int ia, int ib, int na, int nb) {
    if (na < 0 || nb < 0 || na >= n || nb >= n) return;
    const size_t c = static_cast<size_t>(ia) * n + ib;
    const int s = seed[static_cast<size_t>(na) * n + nb];
    if (s < 0) return;
    const double da = ia - s / n, db = ib - s % n;
    const double d = da * da + db * db;
    if (d < dist[c]) {
      dist[c] = d;
      seed[c] = s;
    }
  };
  for (int pass = 0; pass < 2; ++pass) {
    for (int ia = 0; ia < n; ++ia)
      for (int ib = 0; ib < n; ++ib) {
        relax(ia, ib, ia - 1, ib - 1);
        relax(ia, ib, ia - 1, ib);
        relax(ia, ib, ia - 1, ib + 1);
        relax(ia, ib, ia, ib - 1);
      }
    for (int ia = n - 1; ia >= 0; --ia)
      for (int ib = n - 1; ib >= 0; --ib) {
        relax(ia, ib, ia + 1, ib + 1);
        relax(ia, ib, ia + 1, ib);
        relax(ia, ib, ia + 1, ib - 1);
        relax(ia, ib, ia, ib + 1);
      }
  }
  for (size_t c = 0; c < cells; ++c) {
    const std::array<double, 3>& th = seed[c] >= 0 ? best[seed[c]] : best[0];
    std::array<double, 3> stored{0, 0, 0};
    for (int k = 0; k < 3; ++k) {
      double q = 0;
      if (k < num_bones && t.qscale_[k] > 0) q = std::round((th[k] - t.qmin_[k]) / t.qscale_[k]);
      out_cells[c].theta[k] = static_cast<uint16_t>(std::clamp(q, 0.0, 65535.0));
      if (k < num_bones) stored[k] = t.qmin_[k] + t.qscale_[k] * out_cells[c].theta[k];
    }
    double phi = 0, a = 0, b = 0;
    for (int k = 0; k < num_bones; ++k) {
      phi += stored[k];
      a += bones[k] * std::cos(phi);
      b += bones[k] * std::sin(phi);
    }
    out_cells[c].tip = {
        static_cast<int16_t>(std::lround(std::clamp(a / t.length_, -1.0, 1.0) * 32767)),
        static_cast<int16_t>(std::lround(std::clamp(b / t.length_, -1.0, 1.0) * 32767))};
  }
  return t;
}

size_t FingerTable::CellIndex(double a, double b) const {
  // Clamped in floating point first, so that truncation is floor and NaN
  // lands in cell 0.
  const double top = n_ - 1;
  double u = (a + length_) * inv_cell_, v = (b + length_) * inv_cell_;
  u = u > 0 ? std::min(u, top) : 0.0;
  v = v > 0 ? std::min(v, top) : 0.0;
  return static_cast<size_t>(u) * n_ + static_cast<size_t>(v);
}

void FingerTable::Lookup(double a, double b, double* theta, bool* reachable) const {
  const size_t c = CellIndex(a, b);
  for (int k = 0; k < num_bones_; ++k) theta[k] = qmin_[k] + qscale_[k] * cells_[c].theta[k];
  if (reachable != nullptr) *reachable = reached_[c] != 0;
}

void FingerTable::LookupWithTip(double a, double b, double* theta, double* tip_a,
                                double* tip_b) const {
  const Cell& cell = cells_[CellIndex(a, b)];
  for (int k = 0; k < num_bones_; ++k) theta[k] = qmin_[k] + qscale_[k] * cell.theta[k];
  *tip_a = cell.tip[0] * (length_ / 32767.0);
  *tip_b = cell.tip[1] * (length_ / 32767.0);
}

void FingerTable::Prefetch(double a, double b) const {
  __builtin_prefetch(&cells_[CellIndex(a, b)]);
}

double FingerTable::reachable_fraction() const {
  const size_t cells = static_cast<size_t>(n_) * n_;
  size_t r = 0;
  for (size_t c = 0; c < cells; ++c) r += reached_[c];
  return cells == 0 ? 0.0 : static_cast<double>(r) / cells;
}

namespace {

using TableKey = std::tuple<int, int, int, std::array<int64_t, 3>, std::array<int64_t, 6>>;

int64_t Quantise(double v) { return static_cast<int64_t>(std::llround(v * 1e6)); }

struct TableCache {
  absl::Mutex mu;
  std::map<TableKey, std::shared_ptr<const FingerTable>> tables ABSL_GUARDED_BY(mu);
};

TableCache& Cache() {
  static auto* cache = new TableCache;
  return *cache;
}

constexpr size_t kMaxCachedTables = 512;

}  // namespace

absl::StatusOr<std::shared_ptr<const HandTables>> GetHandTables(const HandProfile& profile,
                                                                const FingerTableOptions& options) {
  auto tables = std::make_shared<HandTables>();
  for (int f = 0; f < kNumFingers; ++f) {
    const int nb = NumBones(f);
    const double length = profile.FingerLength(f);
    if (!(length > 0) || !std::isfinite(length)) {
      return absl::InvalidArgumentError(absl::StrCat("profile: finger ", f, " has no positive length"));
    }
    // Normalised to unit finger length: hands that differ only in size
    // share one table.
    std::array<double, 3> ratio{0, 0, 0}, lo{0, 0, 0}, hi{0, 0, 0};
    std::array<int64_t, 3> kr{};
    std::array<int64_t, 6> kl{};
    for (int k = 0; k < nb; ++k) {
      ratio[k] = std::round(profile.bone_length[f][k] / length * 1e6) / 1e6;
      lo[k] = profile.limits.theta_min[f][k];
      hi[k] = profile.limits.theta_max[f][k];
      kr[k] = Quantise(ratio[k]);
      kl[2 * k] = Quantise(lo[k]);
      kl[2 * k + 1] = Quantise(hi[k]);
    }
    const TableKey key{nb, options.cells_per_side, options.samples_per_joint, kr, kl};
    std::shared_ptr<const FingerTable> table;
    {
      absl::MutexLock lock(&Cache().mu);
      auto it = Cache().tables.find(key);
      if (it != Cache().tables.end()) table = it->second;
    }
    if (table == nullptr) {
      auto built = FingerTable::Build(nb, ratio, lo, hi, options);
      if (!built.ok()) return built.status();
      table = std::make_shared<const FingerTable>(*std::move(built));
      absl::MutexLock lock(&Cache().mu);
      if (Cache().tables.size() >= kMaxCachedTables) Cache().tables.clear();
      Cache().tables.emplace(key, table);
    }
    tables->finger[f] = std::move(table);
  }
  return std::shared_ptr<const HandTables>(std::move(tables));
}

}  // namespace handlift
