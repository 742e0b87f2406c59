#include "levgp/optim/clean_tail.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace levgp {
namespace {

TEST(CleanTail, StudentTTailsAndQuantilesMatchClosedFormsAndScipy) {
  // Against closed forms: t_1 is Cauchy, t_2 has P(|T| > t) = 1 - t / sqrt(2 + t^2).
  for (double t : {0.1, 1.0, 3.0, 17.0}) {
    EXPECT_NEAR(StudentTTwoSidedTail(t, 1.0), 1.0 - 2.0 / M_PI * std::atan(t), 1e-12) << t;
    EXPECT_NEAR(StudentTTwoSidedTail(t, 2.0), 1.0 - t / std::sqrt(2.0 + t * t), 1e-12) << t;
    EXPECT_NEAR(StudentTTwoSidedTail(t, 1e7), std::erfc(t / std::sqrt(2.0)), 1e-6) << t;
  }
  EXPECT_NEAR(StudentTTwoSidedQuantile(0.01, 5.0), 4.032143, 1e-5);  // scipy t.isf(0.005, 5)
  EXPECT_NEAR(StudentTTwoSidedQuantile(1e-3, 8.0), 5.041305, 1e-5);  // scipy t.isf(5e-4, 8)
  EXPECT_NEAR(CleanTailFlagThreshold(1e-4, std::numeric_limits<double>::infinity()), 3.890592,
              1e-6);  // the normal law's two-sided 1e-4 quantile
  EXPECT_NEAR(CleanTailFlagThreshold(1e-3, 8.0), 4.813665, 1e-5);  // scipy, as above
  EXPECT_NEAR(StudentTTwoSidedQuantile(StudentTTwoSidedTail(2.7, 3.5), 3.5), 2.7, 1e-9);
}

// The default threshold is the law's, rounded as documented.
TEST(CleanTail, TheDefaultFlagThresholdIsTheLawsQuantile) {
  EXPECT_NEAR(kFlagThreshold, CleanTailFlagThreshold(1e-3, 8.0), 0.005);
  const double normal = std::numeric_limits<double>::infinity();
  EXPECT_NEAR(kGroupFlagThreshold, CleanTailFlagThreshold(1e-4, normal), 0.005);
}

}  // namespace
}  // namespace levgp
