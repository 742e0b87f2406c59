#include "optim/flag_scores.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "kernels/neighbour_median.h"
#include "levgp/optim/clean_tail.h"
#include "levgp/optim/robust_start.h"

namespace levgp {
namespace internal {
namespace {

// The median of |z| for a standard normal trimmed at |z| <= c, over that of the untrimmed one: the
// MAD of residuals that survived a trim at c underestimates the standard deviation by this factor.
double TrimmedMadFactor(double c) {
  const double kept = 2.0 * NormalCdf(c) - 1.0;
  return TwoSidedNormalQuantile(1.0 - 0.5 * kept) / TwoSidedNormalQuantile(0.5);
}

// The local spread of a sample from the median score of its inlier neighbours: that median over
// 0.674 (the median of |z| for a standard normal z) where it exceeds the global spread the
// scores are already in; 1 elsewhere, and where there is no median (fewer than a quarter of the
// neighbours are inliers).
double SpreadOf(double median) {
  constexpr double kMedianAbsNormal = 0.6744897501960817;
  return std::isnan(median) ? 1.0 : std::max(1.0, median / kMedianAbsNormal);
}

}  // namespace

double Median(std::vector<double> values) {
  const size_t middle = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + middle, values.end());
  double median = values[middle];
  if (values.size() % 2 == 0) {
    median = 0.5 * (median + *std::max_element(values.begin(), values.begin() + middle));
  }
  return median;
}

double NormalCdf(double z) { return 0.5 * std::erfc(-z / std::sqrt(2.0)); }

// One score per sample from its standardised residuals over m outputs: the root mean square of
// z / scale.
Eigen::VectorXd Scores(const Eigen::MatrixXd& z, double scale) {
  return ((z.array() / scale).square().rowwise().mean()).sqrt();
}

// The robust spread of the scores of every sample's k nearest neighbours among the inliers.
Eigen::VectorXd LocalSpread(const Eigen::VectorXd& score, const RadiusSearch& search, int k,
                            int threads, const Eigen::VectorXd& inlier) {
  const int n = static_cast<int>(score.size());
  Eigen::VectorXd spread = Eigen::VectorXd::Ones(n);
  if (k <= 0) return spread;
  // The neighbours a block of rows at a time: the n x k table would be 100 ints per sample.
  constexpr int kBlock = 1 << 16;
  std::vector<double> values;
  for (int begin = 0; begin < n; begin += kBlock) {
    const int count = std::min(kBlock, n - begin);
    const Eigen::MatrixXi nearest = search.Nearest(begin, count, k, threads);
    if (nearest.cols() == 0) return spread;
    for (int r = 0; r < count; ++r) {
      spread[begin + r] = SpreadOf(internal::FlaggedNeighbourMedian(
          static_cast<int>(nearest.cols()),
          [&](Eigen::Index p) { return inlier[nearest(r, p)] > 0.5; },
          [&](Eigen::Index p) { return score[nearest(r, p)]; }, &values));
    }
  }
  return spread;
}

// The same where the samples live on MUMPS's ranks: their nearest are found there. NaN
// everywhere (no flags follow from it) when the ranks could not answer.
Eigen::VectorXd LocalSpreadOnRanks(const MarginalLikelihood& likelihood,
                                   const Eigen::VectorXd& score, int k,
                                   const Eigen::VectorXd& inlier, std::string* error) {
  const int n = static_cast<int>(score.size());
  Eigen::VectorXd spread = Eigen::VectorXd::Ones(n);
  if (k <= 0) return spread;
  NeighbourMedianQuery query;
  query.k = k;
  query.values = score;
  query.flags.resize(n);
  for (int i = 0; i < n; ++i) query.flags[i] = inlier[i] > 0.5 ? 1 : 0;
  Eigen::VectorXd medians;
  if (!likelihood.NeighbourMedians(query, &medians, error))
    return Eigen::VectorXd::Constant(n, std::numeric_limits<double>::quiet_NaN());
  for (int i = 0; i < n; ++i) spread[i] = SpreadOf(medians[i]);
  return spread;
}

// Inliers: score <= threshold, but at most max_trimmed of the samples out (the largest scores go).
Eigen::VectorXd Trim(const Eigen::VectorXd& score, double threshold, double max_trimmed_share) {
  const int n = static_cast<int>(score.size());
  Eigen::VectorXd inlier = (score.array() <= threshold).cast<double>();
  const int max_out = static_cast<int>(std::floor(max_trimmed_share * n));
  if (n - inlier.sum() > max_out) {
    std::vector<int> order(n);
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(),
                     [&score](int a, int b) { return score[a] < score[b]; });
    inlier.setZero();
    for (int r = 0; r < n - max_out; ++r) inlier[order[r]] = 1.0;
  }
  return inlier;
}

// Normal scores of groups' distances d2 with dof degrees of freedom (GroupResidualsFromInliers):
// d2 rescaled so that its median over the inlier groups is chi-square's, (1 - 2 / (9 k))^3 k by
// Wilson and Hilferty, then z = ((d2 / k)^(1/3) - (1 - 2 / (9 k))) / sqrt(2 / (9 k)). The rescaling
// plays ResidualSpread's part: a kernel that outliers inflated cannot hide them. A group without
// a finite distance scores 0 (no evidence).
// *scale: the rescaling, used as given when positive, else computed and returned.
Eigen::VectorXd GroupScores(const Eigen::VectorXd& d2, const Eigen::VectorXd& dof,
                            const std::vector<bool>& inlier, double* scale_io) {
  auto shrink = [](double k) { return 1.0 - 2.0 / (9.0 * k); };
  double scale = *scale_io;
  if (!(scale > 0.0)) {
    std::vector<double> ratios;
    for (Eigen::Index g = 0; g < d2.size(); ++g)
      if (inlier[g] && std::isfinite(d2[g]))
        ratios.push_back(d2[g] / (dof[g] * std::pow(shrink(dof[g]), 3)));
    scale = ratios.empty() ? 1.0 : Median(ratios);
    if (!(scale > 0.0) || !std::isfinite(scale)) scale = 1.0;
    *scale_io = scale;
  }
  Eigen::VectorXd z(d2.size());
  for (Eigen::Index g = 0; g < d2.size(); ++g) {
    const double k = dof[g];
    z[g] = std::isfinite(d2[g])
               ? (std::cbrt(d2[g] / (scale * k)) - shrink(k)) / std::sqrt(2.0 / (9.0 * k))
               : 0.0;
  }
  return z;
}

// The robust spread (at least 1) of the group scores z within `below` spreads: a fixed point, so
// that a heavier tail widens the window it is measured in. Real groups' distances have heavier
// tails than chi-square (2,000 clean navigation trajectories: a spread of 1.76, and 5 % beyond
// z = 3.96), and the flags would otherwise take the clean tail wholesale. Over all groups, not
// the steps' inliers: those were trimmed at trim_threshold, which cuts the very tail measured.
double GroupSpread(const Eigen::VectorXd& z, double below) {
  double spread = 1.0;
  std::vector<double> kept;
  for (int iteration = 0; iteration < 10; ++iteration) {
    kept.clear();
    for (Eigen::Index g = 0; g < z.size(); ++g)
      if (z[g] <= below * spread) kept.push_back(z[g]);
    if (kept.size() < 2) return spread;
    const Eigen::Map<const Eigen::VectorXd> values(kept.data(),
                                                   static_cast<Eigen::Index>(kept.size()));
    const double next = std::max(1.0, RobustStandardDeviation(values));
    if (std::abs(next - spread) < 1e-3 * spread) return next;
    spread = next;
  }
  return spread;
}

// The spread of the standardised residuals of the current inliers, robustly: their MAD-based
// standard deviation, corrected for the trim at `threshold` that made them inliers (none at the
// first step). Under the right kernel it is 1; a kernel that outliers inflated gives less than 1,
// so their residuals are measured against their neighbours', not against the inflated model.
double ResidualSpread(const Eigen::MatrixXd& z, const Eigen::VectorXd& inlier, double threshold) {
  std::vector<double> values;
  for (Eigen::Index i = 0; i < z.rows(); ++i) {
    if (inlier[i] < 0.5) continue;
    for (Eigen::Index o = 0; o < z.cols(); ++o)
      if (std::isfinite(z(i, o))) values.push_back(z(i, o));
  }
  if (values.size() < 2) return 1.0;
  Eigen::Map<const Eigen::VectorXd> map(values.data(), static_cast<Eigen::Index>(values.size()));
  const bool trimmed = inlier.sum() < inlier.size();
  const double spread =
      RobustStandardDeviation(map) / (trimmed ? TrimmedMadFactor(threshold) : 1.0);
  return spread > 0.0 && std::isfinite(spread) ? spread : 1.0;
}

}  // namespace internal
}  // namespace levgp
