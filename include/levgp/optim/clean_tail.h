// The clean law the flags assume: the normal law and the Student-t tail, and the flag thresholds
// they imply.
//
// Real fields' clean residuals are normal in their bulk and heavier-tailed beyond their 99th
// percentile (docs/robust_fit.md, "Flags for heavy-tailed clean residuals"), so one fit's inliers
// cannot show the tail: the threshold assumes a law instead of estimating it.
#ifndef LEVGP_OPTIM_CLEAN_TAIL_H_
#define LEVGP_OPTIM_CLEAN_TAIL_H_

#include "levgp/export.h"

namespace levgp {

/// z with P(|Z| > z) = tail for a standard normal Z, by bisection on erfc (200 halvings reach
/// double precision).
LEVGP_EXPORT double TwoSidedNormalQuantile(double tail);

/// P(|T| > t) for a Student-t variable T with `dof` degrees of freedom (infinite: the normal), by
/// the regularised incomplete beta function I_{dof / (dof + t^2)}(dof / 2, 1 / 2).
LEVGP_EXPORT double StudentTTwoSidedTail(double t, double dof);

/// t with P(|T| > t) = tail for T ~ Student-t(dof), by bisection.
LEVGP_EXPORT double StudentTTwoSidedQuantile(double tail, double dof);

/// The flag threshold, in robust standard deviations (a spread measured by the median absolute
/// value, as every score of the robust fit is), beyond which a clean sample lies with probability
/// `rate` when clean residuals follow a Student-t law of `dof` degrees of freedom: its two-sided
/// `rate` quantile times 0.6745 over its median absolute value. Normal residuals (dof infinite) at
/// 1e-4 give 3.89; t with 8 degrees of freedom at 1e-3 gives 4.81.
LEVGP_EXPORT double CleanTailFlagThreshold(double rate, double dof);

/// The default flag threshold of single samples: CleanTailFlagThreshold(1e-3, 8) = 4.814,
/// rounded. The normal law's 1e-4 quantile (3.89) flagged 1.0-3.4 % of the clean samples of
/// Walker, Jura and Meuse.
inline constexpr double kFlagThreshold = 4.81;
/// The normal law's two-sided 1e-4 quantile, rounded: the flag threshold before the clean-tail
/// law (CleanTailFlagThreshold(1e-4, infinity) = 3.8906).
inline constexpr double kNormalFlagThreshold = 3.89;
/// The default flag threshold of groups (trajectories): kNormalFlagThreshold on their
/// Wilson-Hilferty scores, whose spread is measured on the groups themselves.
inline constexpr double kGroupFlagThreshold = kNormalFlagThreshold;

}  // namespace levgp

#endif  // LEVGP_OPTIM_CLEAN_TAIL_H_
