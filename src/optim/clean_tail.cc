#include "levgp/optim/clean_tail.h"

#include <cmath>
#include <limits>

namespace levgp {
namespace {

// The regularised incomplete beta function I_x(a, b) by its continued fraction (modified Lentz),
// on the side of x where it converges fast.
double IncompleteBeta(double x, double a, double b) {
  if (x <= 0.0) return 0.0;
  if (x >= 1.0) return 1.0;
  if (x > (a + 1.0) / (a + b + 2.0)) return 1.0 - IncompleteBeta(1.0 - x, b, a);
  const double front = std::exp(std::lgamma(a + b) - std::lgamma(a) - std::lgamma(b) +
                                a * std::log(x) + b * std::log1p(-x)) /
                       a;
  constexpr double kTiny = 1e-300;
  double f = 1.0, c = 1.0, d = 0.0;
  for (int i = 0; i <= 400; ++i) {
    const int m = i / 2;
    double numerator;
    if (i == 0) {
      numerator = 1.0;
    } else if (i % 2 == 0) {
      numerator = m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m));
    } else {
      numerator = -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0));
    }
    d = 1.0 + numerator * d;
    d = std::abs(d) < kTiny ? kTiny : d;
    d = 1.0 / d;
    c = 1.0 + numerator / c;
    c = std::abs(c) < kTiny ? kTiny : c;
    const double step = c * d;
    f *= step;
    if (std::abs(1.0 - step) < 1e-15) break;
  }
  return front * (f - 1.0);
}

}  // namespace

double TwoSidedNormalQuantile(double tail) {
  double lo = 0.0, hi = 40.0;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (std::erfc(mid / std::sqrt(2.0)) > tail ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

double StudentTTwoSidedTail(double t, double dof) {
  if (!(dof > 0.0)) return std::numeric_limits<double>::quiet_NaN();
  t = std::abs(t);
  if (std::isinf(dof)) return std::erfc(t / std::sqrt(2.0));
  return IncompleteBeta(dof / (dof + t * t), 0.5 * dof, 0.5);
}

double StudentTTwoSidedQuantile(double tail, double dof) {
  if (std::isinf(dof)) return TwoSidedNormalQuantile(tail);
  double lo = 0.0, hi = 1.0;
  while (StudentTTwoSidedTail(hi, dof) > tail && hi < 1e12) hi *= 2.0;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (StudentTTwoSidedTail(mid, dof) > tail ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

double CleanTailFlagThreshold(double rate, double dof) {
  // In the units of the scores, whose spread is measured by the median: a t law scaled so that
  // its median absolute value is the normal's.
  return StudentTTwoSidedQuantile(rate, dof) * TwoSidedNormalQuantile(0.5) /
         StudentTTwoSidedQuantile(0.5, dof);
}

}  // namespace levgp
