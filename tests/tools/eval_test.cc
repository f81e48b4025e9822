#include "eval.h"

#include <cmath>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace handlift::tools {
namespace {

using ::testing::HasSubstr;

Joints3 Hand(double z) {
  Joints3 j;
  for (int k = 0; k < kNumJoints; ++k) j[k] = Eigen::Vector3d(0.01 * k, -0.005 * k, z);
  return j;
}

TEST(Auc, TrapezoidOverThirtyMillimetres) {
  std::array<double, kNumThresholds> pck;
  pck.fill(1);
  EXPECT_DOUBLE_EQ(Auc(pck), 1);
  pck.fill(0);
  EXPECT_DOUBLE_EQ(Auc(pck), 0);
  // PCK rising linearly from 0 at 20 mm to 1 at 50 mm: area 1/2.
  for (int i = 0; i < kNumThresholds; ++i) pck[i] = (ThresholdMm(i) - 20) / 30;
  EXPECT_NEAR(Auc(pck), 0.5, 1e-12);
  // A step at 30 mm: 0 for 20..28, 1 from 30: area (50 - 30 + 1) / 30.
  for (int i = 0; i < kNumThresholds; ++i) pck[i] = ThresholdMm(i) >= 30 ? 1 : 0;
  EXPECT_NEAR(Auc(pck), 21.0 / 30, 1e-12);
  EXPECT_EQ(ThresholdMm(0), 20);
  EXPECT_EQ(ThresholdMm(kNumThresholds - 1), 50);
}

TEST(ErrorStats, AlignmentRemovesARootTranslation) {
  ErrorStats s;
  const Joints3 truth = Hand(0.5);
  Joints3 pred = truth;
  for (Eigen::Vector3d& p : pred) p += Eigen::Vector3d(0, 0, 0.035);  // 35 mm deeper
  s.AddFrame(pred, truth);
  EXPECT_EQ(s.lifted(), 1);
  EXPECT_NEAR(s.MeanErrorMm(true), 0, 1e-9);
  EXPECT_NEAR(s.MeanErrorMm(false), 35, 1e-9);
  EXPECT_DOUBLE_EQ(s.AucOf(true), 1);
  const auto un = s.Pck(false);
  for (int i = 0; i < kNumThresholds; ++i) {
    EXPECT_EQ(un[i], ThresholdMm(i) >= 35 ? 1.0 : 0.0) << ThresholdMm(i);
  }
}

TEST(ErrorStats, OnlyTheTwentyNonRootJointsCount) {
  ErrorStats s;
  const Joints3 truth = Hand(0.4);
  Joints3 pred = truth;
  pred[0].x() += 1.0;  // the root itself is not scored (unaligned)...
  s.AddFrame(pred, truth);
  EXPECT_NEAR(s.MeanErrorMm(false), 0, 1e-9);
  EXPECT_DOUBLE_EQ(s.AucOf(false), 1);
  // ...but aligning on a wrong root moves every other joint by it.
  EXPECT_NEAR(s.MeanErrorMm(true), 1000, 1e-6);
  // One joint of 20 off by 40 mm: 95% below 40 mm, 100% from 40 mm.
  ErrorStats t;
  Joints3 p2 = truth;
  p2[8].y() += 0.040;
  t.AddFrame(p2, truth);
  const auto pck = t.Pck(true);
  EXPECT_DOUBLE_EQ(pck[0], 19.0 / 20);
  EXPECT_DOUBLE_EQ(pck[10], 1.0);  // 40 mm
  EXPECT_NEAR(t.MeanErrorMm(true), 2.0, 1e-9);
}

TEST(ErrorStats, FailedFramesAreMissesEverywhere) {
  ErrorStats s;
  s.AddFrame(Hand(0.5), Hand(0.5));
  s.AddFailedFrame();
  EXPECT_EQ(s.frames(), 2);
  EXPECT_EQ(s.failed(), 1);
  for (double v : s.Pck(true)) EXPECT_DOUBLE_EQ(v, 0.5);
  EXPECT_DOUBLE_EQ(s.AucOf(false), 0.5);
  EXPECT_NEAR(s.MeanErrorMm(true), 0, 1e-12);  // over lifted frames
  ErrorStats none;
  none.AddFailedFrame();
  EXPECT_TRUE(std::isnan(none.MeanErrorMm(true)));
  EXPECT_DOUBLE_EQ(none.AucOf(true), 0);
}

TEST(PckSvg, OnePolylinePerCurveWithLegend) {
  std::array<double, kNumThresholds> a, b;
  for (int i = 0; i < kNumThresholds; ++i) {
    a[i] = 0.9 + 0.005 * i;
    b[i] = 0.7 + 0.01 * i;
  }
  const std::string svg =
      PckSvg({{"fast aligned", a, false}, {"fast <unaligned>", b, true}}, "PCK & test");
  EXPECT_EQ(svg.rfind("<svg xmlns=\"http://www.w3.org/2000/svg\"", 0), 0u);
  EXPECT_THAT(svg, HasSubstr("</svg>\n"));
  int polylines = 0;
  for (size_t p = svg.find("<polyline"); p != std::string::npos; p = svg.find("<polyline", p + 1)) {
    ++polylines;
  }
  EXPECT_EQ(polylines, 2);
  EXPECT_THAT(svg, HasSubstr("fast &lt;unaligned&gt;"));
  EXPECT_THAT(svg, HasSubstr("PCK &amp; test"));
  EXPECT_THAT(svg, HasSubstr("stroke-dasharray"));
  EXPECT_THAT(svg, HasSubstr("error threshold (mm)"));
  EXPECT_THAT(svg, HasSubstr(">50<"));    // x-axis end label
  EXPECT_THAT(svg, HasSubstr(">1.00<"));  // y-axis top label
  EXPECT_THAT(svg, HasSubstr(">0.70<"));  // y starts at a round value below the lowest point
  EXPECT_EQ(svg.find("nan"), std::string::npos);
}

}  // namespace
}  // namespace handlift::tools
