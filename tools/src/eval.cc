#include "eval.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "handlift/ceres_lifter.h"

namespace handlift::tools {

double ThresholdMm(int i) { return kFirstThresholdMm + kThresholdStepMm * i; }

double Auc(const std::array<double, kNumThresholds>& pck) {
  double area = 0;
  for (int i = 0; i + 1 < kNumThresholds; ++i) {
    area += 0.5 * (pck[i] + pck[i + 1]) * (ThresholdMm(i + 1) - ThresholdMm(i));
  }
  return area / (ThresholdMm(kNumThresholds - 1) - ThresholdMm(0));
}

void ErrorStats::AddFrame(const Joints3& predicted, const Joints3& truth) {
  ++lifted_;
  const Eigen::Vector3d shift = truth[0] - predicted[0];
  for (int j = 1; j < kNumJoints; ++j) {
    const double un = 1000 * (predicted[j] - truth[j]).norm();
    const double al = 1000 * (predicted[j] + shift - truth[j]).norm();
    sum_unaligned_mm_ += un;
    sum_aligned_mm_ += al;
    for (int i = 0; i < kNumThresholds; ++i) {
      within_unaligned_[i] += un <= ThresholdMm(i);
      within_aligned_[i] += al <= ThresholdMm(i);
    }
  }
}

std::array<double, kNumThresholds> ErrorStats::Pck(bool aligned) const {
  std::array<double, kNumThresholds> out{};
  const double joints = static_cast<double>(frames()) * (kNumJoints - 1);
  if (joints == 0) return out;
  const auto& within = aligned ? within_aligned_ : within_unaligned_;
  for (int i = 0; i < kNumThresholds; ++i) out[i] = static_cast<double>(within[i]) / joints;
  return out;
}

double ErrorStats::MeanErrorMm(bool aligned) const {
  if (lifted_ == 0) return std::numeric_limits<double>::quiet_NaN();
  return (aligned ? sum_aligned_mm_ : sum_unaligned_mm_) / (lifted_ * (kNumJoints - 1.0));
}

namespace {

class FastMethod : public EvalMethod {
 public:
  FastMethod(Lifter lifter, const CameraIntrinsics& camera, bool sequence)
      : lifter_(lifter), sequence_(std::move(lifter)), camera_(camera), use_sequence_(sequence) {}
  absl::StatusOr<Joints3> Lift(const Keypoints2D& keypoints) override {
    absl::StatusOr<LiftResult> r =
        use_sequence_ ? sequence_.Lift(keypoints, camera_) : lifter_.Lift(keypoints, camera_);
    if (!r.ok()) return r.status();
    return r->joints;
  }

 private:
  Lifter lifter_;
  SequenceLifter sequence_;
  CameraIntrinsics camera_;
  bool use_sequence_;
};

// The Ceres reference lifter (tools/ceres); in sequence mode the previous
// frame's pose is its warm start.
class CeresMethod : public EvalMethod {
 public:
  CeresMethod(CeresLifter lifter, const CameraIntrinsics& camera, bool sequence)
      : lifter_(std::move(lifter)), camera_(camera), use_sequence_(sequence) {}
  absl::StatusOr<Joints3> Lift(const Keypoints2D& keypoints) override {
    absl::StatusOr<LiftResult> r =
        lifter_.Lift(keypoints, camera_, use_sequence_ && previous_ ? &*previous_ : nullptr);
    if (!r.ok()) {
      previous_.reset();
      return r.status();
    }
    previous_ = r->pose;
    return r->joints;
  }

 private:
  CeresLifter lifter_;
  CameraIntrinsics camera_;
  bool use_sequence_;
  std::optional<HandPose> previous_;
};

}  // namespace

absl::StatusOr<std::unique_ptr<EvalMethod>> MakeEvalMethod(absl::string_view name,
                                                           const HandProfile& profile,
                                                           const CameraIntrinsics& camera,
                                                           bool sequence, bool track,
                                                           bool defer_periodic_search) {
  if (name == "fast") {
    LiftOptions options;
    options.track = track;
    options.defer_periodic_search = defer_periodic_search;
    absl::StatusOr<Lifter> lifter =
        Lifter::Create(std::make_shared<const HandProfile>(profile), options);
    if (!lifter.ok()) return lifter.status();
    return std::unique_ptr<EvalMethod>(new FastMethod(*std::move(lifter), camera, sequence));
  }
  if (name == "ceres") {
    absl::StatusOr<CeresLifter> lifter =
        CeresLifter::Create(std::make_shared<const HandProfile>(profile));
    if (!lifter.ok()) return lifter.status();
    return std::unique_ptr<EvalMethod>(new CeresMethod(*std::move(lifter), camera, sequence));
  }
  return absl::InvalidArgumentError(absl::StrCat("unknown method '", name, "'"));
}

namespace {

std::string Escape(absl::string_view s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

}  // namespace

std::string PckSvg(const std::vector<NamedCurve>& curves, absl::string_view title) {
  constexpr double kW = 900, kH = 520;
  constexpr double kLeft = 70, kRight = 330, kTop = 40, kBottom = 60;
  const double pw = kW - kLeft - kRight, ph = kH - kTop - kBottom;
  // y from a round value below the lowest point up to 1, so that curves
  // bunched near 1 stay apart.
  double lo = 1;
  for (const NamedCurve& c : curves) {
    for (double v : c.pck) lo = std::min(lo, v);
  }
  double y0 = std::max(0.0, std::floor((lo - 0.02) * 10) / 10);
  if (y0 > 0.9) y0 = 0.9;
  const double x0 = ThresholdMm(0), x1 = ThresholdMm(kNumThresholds - 1);
  auto to_x = [&](double mm) { return kLeft + (mm - x0) / (x1 - x0) * pw; };
  auto to_y = [&](double p) { return kTop + (1 - (p - y0) / (1 - y0)) * ph; };
  static constexpr const char* kColors[] = {"#1f77b4", "#d62728", "#2ca02c", "#9467bd",
                                            "#ff7f0e", "#8c564b", "#e377c2", "#17becf"};

  std::string s = absl::StrFormat(
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%g\" height=\"%g\" viewBox=\"0 0 %g %g\" "
      "font-family=\"sans-serif\" font-size=\"12\">\n"
      "<rect width=\"100%%\" height=\"100%%\" fill=\"white\"/>\n"
      "<text x=\"%g\" y=\"24\" font-size=\"15\" text-anchor=\"middle\">%s</text>\n",
      kW, kH, kW, kH, kLeft + pw / 2, Escape(title));
  // Grid, ticks and labels.
  for (int mm = 20; mm <= 50; mm += 5) {
    absl::StrAppendFormat(
        &s,
        "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#ddd\"/>\n"
        "<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%d</text>\n",
        to_x(mm), kTop, to_x(mm), kTop + ph, to_x(mm), kTop + ph + 18, mm);
  }
  const int steps = static_cast<int>(std::lround((1 - y0) / 0.1));
  const double step = steps <= 2 ? 0.02 : 0.1;
  for (double p = y0; p <= 1 + 1e-9; p += step) {
    absl::StrAppendFormat(
        &s,
        "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#ddd\"/>\n"
        "<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\">%.2f</text>\n",
        kLeft, to_y(p), kLeft + pw, to_y(p), kLeft - 6, to_y(p) + 4, p);
  }
  absl::StrAppendFormat(&s,
                        "<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" fill=\"none\" "
                        "stroke=\"black\"/>\n"
                        "<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">error threshold "
                        "(mm)</text>\n"
                        "<text transform=\"translate(18 %.1f) rotate(-90)\" "
                        "text-anchor=\"middle\">PCK (20 non-root joints)</text>\n",
                        kLeft, kTop, pw, ph, kLeft + pw / 2, kH - 18, kTop + ph / 2);
  for (size_t c = 0; c < curves.size(); ++c) {
    const char* color = kColors[(c / 2) % 8];
    std::string points;
    for (int i = 0; i < kNumThresholds; ++i) {
      absl::StrAppendFormat(&points, "%s%.1f,%.1f", i ? " " : "", to_x(ThresholdMm(i)),
                            to_y(std::max(y0, curves[c].pck[i])));
    }
    const char* dash = curves[c].dashed ? " stroke-dasharray=\"6 4\"" : "";
    absl::StrAppendFormat(&s,
                          "<polyline fill=\"none\" stroke=\"%s\" stroke-width=\"2\"%s "
                          "points=\"%s\"/>\n",
                          color, dash, points);
    const double ly = kTop + 10 + 20 * static_cast<double>(c);
    absl::StrAppendFormat(&s,
                          "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\" "
                          "stroke-width=\"2\"%s/>\n"
                          "<text x=\"%.1f\" y=\"%.1f\">%s</text>\n",
                          kLeft + pw + 12, ly, kLeft + pw + 40, ly, color, dash, kLeft + pw + 46,
                          ly + 4, Escape(curves[c].label));
  }
  s += "</svg>\n";
  return s;
}

}  // namespace handlift::tools
