#include "levgp/optim/robust_start.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <numeric>
#include <random>
#include <sstream>

#include "kernels/neighbour_median.h"
#include "kernels/parallel.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/linalg/dense_cholesky.h"
#include "optim/local_predictive.h"
#include "optim/subsample.h"

namespace levgp {
namespace {

constexpr double kMadToSd = 1.482602218505602;  // 1 / Phi^-1(3/4)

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

// The median of |z| for a standard normal trimmed at |z| <= c, over that of the untrimmed one: the
// MAD of residuals that survived a trim at c underestimates the standard deviation by this factor.
double TrimmedMadFactor(double c) {
  const double kept = 2.0 * NormalCdf(c) - 1.0;
  return TwoSidedNormalQuantile(1.0 - 0.5 * kept) / TwoSidedNormalQuantile(0.5);
}

// One score per sample from its standardised residuals over m outputs: the root mean square of
// z / scale.
Eigen::VectorXd Scores(const Eigen::MatrixXd& z, double scale) {
  return ((z.array() / scale).square().rowwise().mean()).sqrt();
}

// The local spread of a sample from the median score of its inlier neighbours: that median over
// 0.674 (the median of |z| for a standard normal z) where it exceeds the global spread the
// scores are already in; 1 elsewhere, and where there is no median (fewer than a quarter of the
// neighbours are inliers).
double SpreadOf(double median) {
  constexpr double kMedianAbsNormal = 0.6744897501960817;
  return std::isnan(median) ? 1.0 : std::max(1.0, median / kMedianAbsNormal);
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

// B_Si for the samples outside[begin, begin + count): column c holds sample outside[begin + c]'s
// kernel values with the inliers S = {leverage > 0.5}, zero outside S.
Eigen::MatrixXd CrossToInliers(const Eigen::MatrixXd& base, const Eigen::VectorXd& leverage,
                               const std::vector<int>& outside, size_t begin, int count) {
  const Eigen::Index n = base.rows();
  Eigen::MatrixXd cross = Eigen::MatrixXd::Zero(n, count);
  for (int c = 0; c < count; ++c) {
    const int i = outside[begin + c];
    for (Eigen::Index j = 0; j < n; ++j)
      if (leverage[j] > 0.5) cross(j, c) = base(j, i);
  }
  return cross;
}

bool IsFixed(const HyperparameterFit::Options& options, const std::string& name) {
  return std::find(options.fixed.begin(), options.fixed.end(), name) != options.fixed.end();
}

// The mean over the outputs of RobustStandardDeviation^2 of each: the robust start's scale.
double RobustScale2(const Eigen::MatrixXd& y) {
  double scale2 = 0.0;
  for (Eigen::Index o = 0; o < y.cols(); ++o)
    scale2 += std::pow(RobustStandardDeviation(y.col(o)), 2) / y.cols();
  return scale2;
}

// Median's value for the outputs on the ranks minus `offset` (and as |... - centre| when centre
// is given), from the order statistics there: the same two middle values Median takes.
std::vector<double> MediansOnRanks(const RankSamples& samples, const std::vector<double>& offset,
                                   const std::vector<double>& centre) {
  const long long middle = samples.n / 2;
  std::vector<double> median = OutputOrderStatistics(samples, middle, offset, centre);
  if (samples.n % 2 == 0) {
    const std::vector<double> below = OutputOrderStatistics(samples, middle - 1, offset, centre);
    for (size_t o = 0; o < median.size(); ++o) median[o] = 0.5 * (median[o] + below[o]);
  }
  return median;
}

// RobustScale2 of the outputs on the ranks minus `offset_row` (the likelihood's centred outputs).
double RobustScale2OnRanks(const RankSamples& samples, const Eigen::RowVectorXd& offset_row) {
  const int m = samples.outputs;
  if (samples.n < 2) return 1.0;
  const std::vector<double> offset(offset_row.data(), offset_row.data() + offset_row.size());
  const std::vector<double> median = MediansOnRanks(samples, offset, {});
  const std::vector<double> deviation = MediansOnRanks(samples, offset, median);
  std::vector<double> squares;
  double scale2 = 0.0;
  for (int o = 0; o < m; ++o) {
    double sd = kMadToSd * deviation[o];
    if (!(sd > 0.0 && std::isfinite(sd))) {
      // RobustStandardDeviation's fallback, the standard deviation.
      if (squares.empty()) squares = OutputSquaredDeviations(samples, offset_row);
      sd = std::sqrt(squares[o] / (samples.n - 1.0));
      if (!(sd > 0.0 && std::isfinite(sd))) sd = 1.0;
    }
    scale2 += std::pow(sd, 2) / m;
  }
  return scale2;
}

}  // namespace

double RobustStandardDeviation(const Eigen::VectorXd& values) {
  const Eigen::Index n = values.size();
  if (n < 2) return 1.0;
  std::vector<double> v(values.data(), values.data() + n);
  const double median = Median(v);
  for (double& x : v) x = std::abs(x - median);
  const double mad = kMadToSd * Median(v);
  if (mad > 0.0 && std::isfinite(mad)) return mad;
  const double mean = values.mean();
  const double sd = std::sqrt((values.array() - mean).square().sum() / (n - 1.0));
  return sd > 0.0 && std::isfinite(sd) ? sd : 1.0;
}

namespace {

// The flag threshold the block residuals were tuned at (the normal law's 1e-4 quantile): below it
// a block score counts in proportion, so that the steps trim at trim_threshold by the
// leave-one-out score alone and by the block score only where it is gross. Fixed, not the flag
// threshold: a higher flag threshold for heavy-tailed clean tails must not let a blob of errors
// into the steps' fits (20 % blobs on the synthetic field: RMSE over the plain GP's 0.098 ->
// 0.177 when it followed the flag threshold to 4.8).
constexpr double kBlockReference = kNormalFlagThreshold;

// What Summary::flag_rule says of a flag threshold.
std::string FlagRule(double threshold, bool grouped) {
  std::ostringstream s;
  s << threshold << " robust sd";
  if (grouped) {
    s << " of the groups' normal scores against their own spread"
      << (threshold == kGroupFlagThreshold ? " (the normal law's 1e-4 quantile)" : " (given)");
  } else if (threshold == kFlagThreshold) {
    s << ": a Student-t clean law of 8 degrees of freedom at a false-alarm rate of 1e-3";
  } else {
    s << " (given)";
  }
  return s.str();
}

}  // namespace

double TrimmedNormalVariance(double threshold) {
  const double c = threshold;
  const double density = std::exp(-0.5 * c * c) / std::sqrt(2.0 * M_PI);
  return 1.0 - 2.0 * c * density / (2.0 * NormalCdf(c) - 1.0);
}

double LambdaForFalseAlarmRate(double rate) {
  const double z = TwoSidedNormalQuantile(rate);
  return 0.5 * z * z;
}

namespace {

// The samples `asked` conditioned on their neighbours among the inliers (leverage > 0.5).
NeighbourQuery InlierQuery(const Eigen::VectorXd& leverage, const std::vector<int>& asked,
                           const Eigen::MatrixXd& weights) {
  const int n = static_cast<int>(leverage.size());
  NeighbourQuery query;
  query.block.resize(n);
  for (int i = 0; i < n; ++i) query.block[i] = leverage[i] > 0.5 ? 1 : 0;
  query.target.assign(n, -1);
  for (int i : asked) query.target[i] = 1;
  query.weights = weights;
  query.want_explained = true;
  return query;
}

// A residual pass stopped by the likelihood's stop request returns NaN: no caller acts on it.
Eigen::MatrixXd NotANumber(const Eigen::MatrixXd& z) {
  return Eigen::MatrixXd::Constant(z.rows(), z.cols(), std::numeric_limits<double>::quiet_NaN());
}

}  // namespace

Eigen::MatrixXd ResidualsFromInliers(const MarginalLikelihood& likelihood,
                                     const Eigen::VectorXd& leverage) {
  const KernelMatrix& matrix = likelihood.kernel_matrix();
  const Eigen::MatrixXd& alpha = likelihood.alpha();
  const Eigen::MatrixXd& y = likelihood.outputs();  // empty when the samples live on the ranks
  const int n = likelihood.num_samples();
  const double noise = likelihood.kernel().noise_variance();
  const Eigen::VectorXd inverse_diagonal = likelihood.InverseDiagonal();
  // K is block diagonal at binary leverages (M(0, 1) = 0), so inside each block alpha and K^-1 are
  // those of the block alone: z_i = alpha_i / sqrt((K^-1)_ii) is leave-one-out within it.
  Eigen::MatrixXd z = alpha.array().colwise() / inverse_diagonal.array().sqrt();
  std::vector<int> outside;
  for (int i = 0; i < n; ++i)
    if (leverage[i] <= 0.5) outside.push_back(i);
  if (outside.empty()) return z;
  const double noise_floor = 1e-12;
  if (likelihood.is_full_scale()) {
    // Outside S on the full-scale model: the exact mean from the inliers (M(1, 0) = 0 leaves i
    // itself out), and the variance conditioned on i's taper neighbours in S, as on the sparse
    // path: an exact variance would cost a solve with the factor per flagged sample.
    Eigen::MatrixXd mean;
    std::string error;
    if (!likelihood.FullScalePredict(internal::SelectRows(matrix.inputs(), outside), &mean, nullptr,
                                     &error)) {
      z.setConstant(std::numeric_limits<double>::quiet_NaN());
      return z;
    }
    const SparseMatrix pattern = matrix.sparse_base().selfadjointView<Eigen::Lower>();
    const int count = static_cast<int>(outside.size());
    const int threads = internal::ThreadCount(matrix.threads(), 1e5 * count);
    internal::ParallelStop stop([&likelihood] { return likelihood.StopRequested(); });
#pragma omp parallel for schedule(dynamic, 32) num_threads(threads) if (threads > 1)
    for (int r = 0; r < count; ++r) {
      if (stop()) continue;
      const int i = outside[r];
      const internal::LocalPredictive local = internal::LocalPredictiveWith(
          pattern, matrix, noise, i, [&leverage](int j) { return leverage[j] > 0.5; });
      const double variance =
          std::max(local.prior + noise - local.explained, noise_floor * (local.prior + noise));
      z.row(i) = (y.row(i) - mean.row(static_cast<Eigen::Index>(r))) / std::sqrt(variance);
    }
    if (stop.stopped()) z.setConstant(std::numeric_limits<double>::quiet_NaN());
    return z;
  }
  if (likelihood.is_sparse()) {
    // Outside S on the sparse path: the exact mean B_iS alpha_S, and the variance conditioned on
    // the neighbours of i inside S only (B_ij = 0 beyond the support). It is never below the exact
    // variance, and costs a small dense solve per sample instead of a solve with the whole
    // factor (which at 10^5 samples and thousands of flagged ones would take minutes).
    // Computed where the rows of B live (on MUMPS, each rank its own).
    // The residuals y_i - B_iS alpha_S come back where Y lives.
    NeighbourQuery query = InlierQuery(leverage, outside, alpha);
    query.residual = true;
    NeighbourConditionals local;
    likelihood.ConditionOnNeighbours(query, &local);
    for (int i : outside) {
      const double variance = std::max(local.prior[i] + noise - local.explained[i],
                                       noise_floor * (local.prior[i] + noise));
      z.row(i) = local.mean.row(i) / std::sqrt(variance);
    }
    return z;
  }
  // Outside S on the dense path: mean B_iS alpha_S and variance B_ii + w2 - B_iS K_SS^-1 B_Si,
  // from solves with the block-diagonal K on columns that are zero outside S, in batches.
  const Eigen::MatrixXd& base = matrix.dense_base();
  constexpr int kBatch = 256;
  for (size_t begin = 0; begin < outside.size(); begin += kBatch) {
    if (likelihood.StopRequested()) return NotANumber(z);
    const int count = static_cast<int>(std::min<size_t>(kBatch, outside.size() - begin));
    const Eigen::MatrixXd cross = CrossToInliers(base, leverage, outside, begin, count);
    const Eigen::MatrixXd solved = likelihood.factorization().Solve(cross);
    // alpha is K^-1 Y, and on S it equals K_SS^-1 Y_S, so B_iS alpha_S is the predictive mean.
    const Eigen::MatrixXd mean = cross.transpose() * alpha;
    for (int c = 0; c < count; ++c) {
      const int i = outside[begin + c];
      const double prior = base(i, i);
      const double variance =
          std::max(prior + noise - cross.col(c).dot(solved.col(c)), noise_floor * (prior + noise));
      z.row(i) = (y.row(i) - mean.row(c)) / std::sqrt(variance);
    }
  }
  return z;
}

namespace {

// The `count` samples of S nearest to i by the kernel (largest B_ij first, then the lower index),
// i excluded, from candidates (value, index).
std::vector<int> Nearest(std::vector<std::pair<double, int>>* candidates, int count) {
  const size_t k = std::min<size_t>(static_cast<size_t>(count), candidates->size());
  std::partial_sort(candidates->begin(), candidates->begin() + k, candidates->end(),
                    [](const std::pair<double, int>& a, const std::pair<double, int>& b) {
                      return a.first > b.first || (a.first == b.first && a.second < b.second);
                    });
  std::vector<int> nearest(k);
  for (size_t p = 0; p < k; ++p) nearest[p] = (*candidates)[p].second;
  return nearest;
}

}  // namespace

Eigen::MatrixXd BlockResidualsFromInliers(const MarginalLikelihood& likelihood,
                                          const Eigen::VectorXd& leverage, int neighbours,
                                          int max_given) {
  const KernelMatrix& matrix = likelihood.kernel_matrix();
  const Eigen::MatrixXd& y = likelihood.outputs();  // empty when the samples live on the ranks
  const int n = likelihood.num_samples();
  const Eigen::Index m = likelihood.num_outputs();
  const double noise = likelihood.kernel().noise_variance();
  const double noise_floor = 1e-12;
  Eigen::MatrixXd z(n, m);
  std::vector<std::pair<double, int>> candidates;
  if (likelihood.is_sparse()) {
    // The predictive of i from its neighbours in S beyond its `neighbours` nearest (B_ij = 0 past
    // the support), computed where the rows of B live (on MUMPS, each rank its own). Too few
    // inliers in the support to leave a block out and still predict from something gives NaN: no
    // evidence beyond leave-one-out (a subsample under a radius capped for all samples keeps
    // about 15 neighbours per point).
    // The kriging means are of Y and come back as residuals, computed where Y lives.
    std::vector<int> every(n);
    std::iota(every.begin(), every.end(), 0);
    NeighbourQuery query = InlierQuery(leverage, every, Eigen::MatrixXd());
    query.weights_are_outputs = true;
    query.residual = true;
    query.leave_out = neighbours;
    query.max_given = max_given;
    NeighbourConditionals local;
    likelihood.ConditionOnNeighbours(query, &local);
    for (int i = 0; i < n; ++i) {
      const double variance = std::max(local.prior[i] + noise - local.explained[i],
                                       noise_floor * (local.prior[i] + noise));
      z.row(i) = local.mean.row(i) / std::sqrt(variance);
    }
    return z;
  }
  if (!likelihood.is_dense()) {
    // The full-scale model: the same, with the taper's neighbours as candidates and the
    // approximated B among them: conditioned on fewer inliers than all, never more confident.
    // Every sample is its own small problem: in parallel (30 s a pass at n = 100,000 serially).
    const SparseMatrix full = matrix.sparse_base().selfadjointView<Eigen::Lower>();
    const int threads = internal::ThreadCount(matrix.threads(), 1e5 * n);
    std::vector<int> given;
    Eigen::MatrixXd local;
    internal::ParallelStop stop([&likelihood] { return likelihood.StopRequested(); });
#pragma omp parallel for schedule(dynamic, 64) num_threads(threads) if (threads > 1) \
    firstprivate(candidates, given, local)
    for (int i = 0; i < n; ++i) {
      if (stop()) continue;
      candidates.clear();
      double prior = 0.0;
      for (SparseMatrix::InnerIterator it(full, i); it; ++it) {
        const int j = static_cast<int>(it.row());
        if (j == i) {
          prior = matrix.BaseEntry(i, i);
        } else if (leverage[j] > 0.5) {
          candidates.emplace_back(matrix.BaseEntry(i, j), j);
        }
      }
      // Too few inliers in the support to leave a block out and still predict from something:
      // no evidence beyond leave-one-out (a subsample under a radius capped for all samples
      // keeps about 15 neighbours per point).
      if (static_cast<int>(candidates.size()) < 2 * neighbours) {
        z.row(i).setConstant(std::numeric_limits<double>::quiet_NaN());
        continue;
      }
      // The nearest max_given beyond the block carry nearly all the information; the rest of a
      // crowded support (up to 640 neighbours in the 4-D navigation data, whose median is 53)
      // would cost its cube.
      const int limit = neighbours + std::max(max_given, 1);
      Nearest(&candidates, limit);
      const int s = std::min(static_cast<int>(candidates.size()), limit) - neighbours;
      given.resize(s);
      Eigen::VectorXd cross(s);
      Eigen::MatrixXd values(s, m);
      for (int p = 0; p < s; ++p) {
        given[p] = candidates[neighbours + p].second;
        cross[p] = candidates[neighbours + p].first;
        values.row(p) = y.row(given[p]);
      }
      matrix.BaseBlock(given, &local);
      local.diagonal().array() += noise;
      const Eigen::VectorXd weights = Eigen::LLT<Eigen::MatrixXd>(local).solve(cross);
      const Eigen::RowVectorXd mean = weights.transpose() * values;
      const double explained = cross.dot(weights);
      const double variance = std::max(prior + noise - explained, noise_floor * (prior + noise));
      z.row(i) = (y.row(i) - mean) / std::sqrt(variance);
    }
    if (stop.stopped()) z.setConstant(std::numeric_limits<double>::quiet_NaN());
    return z;
  }
  // Dense: P = K^-1 is block diagonal at binary leverages, so P restricted to S is K_SS^-1 and
  // alpha_S = K_SS^-1 Y_S. For i in S and its block Bk = {i and its nearest in S}, the residuals
  // of Y_Bk given the rest of S are C alpha_Bk with covariance C = (P_BkBk)^-1. For i outside S,
  // with Bk its nearest in S and v = P k_Si: the mean given S minus Bk is k_iS alpha - v_Bk^T C
  // alpha_Bk, the variance B_ii + w2 - k_iS v + v_Bk^T C v_Bk.
  const Eigen::MatrixXd P = static_cast<const DenseCholesky&>(likelihood.factorization()).Inverse();
  const Eigen::MatrixXd& alpha = likelihood.alpha();
  const Eigen::MatrixXd& base = matrix.dense_base();
  auto block_of = [&](int i) {
    candidates.clear();
    for (int j = 0; j < n; ++j)
      if (j != i && leverage[j] > 0.5) candidates.emplace_back(base(i, j), j);
    return Nearest(&candidates, neighbours);
  };
  auto inverse_block = [&](const std::vector<int>& rows) {
    const Eigen::Index b = static_cast<Eigen::Index>(rows.size());
    Eigen::MatrixXd block(b, b);
    for (Eigen::Index p = 0; p < b; ++p)
      for (Eigen::Index q = 0; q < b; ++q) block(p, q) = P(rows[p], rows[q]);
    return Eigen::MatrixXd(
        Eigen::LLT<Eigen::MatrixXd>(block).solve(Eigen::MatrixXd::Identity(b, b)));
  };
  std::vector<int> outside;
  for (int i = 0; i < n; ++i) {
    if (i % 256 == 0 && likelihood.StopRequested()) return NotANumber(z);
    if (leverage[i] <= 0.5) {
      outside.push_back(i);
      continue;
    }
    std::vector<int> rows = block_of(i);
    rows.insert(rows.begin(), i);
    const Eigen::MatrixXd C = inverse_block(rows);
    const Eigen::MatrixXd r = C * internal::SelectRows(alpha, rows);
    z.row(i) = r.row(0) / std::sqrt(std::max(C(0, 0), noise_floor * noise));
  }
  constexpr int kBatch = 256;
  for (size_t begin = 0; begin < outside.size(); begin += kBatch) {
    if (likelihood.StopRequested()) return NotANumber(z);
    const int count = static_cast<int>(std::min<size_t>(kBatch, outside.size() - begin));
    const Eigen::MatrixXd cross = CrossToInliers(base, leverage, outside, begin, count);
    const Eigen::MatrixXd v = P * cross;
    for (int c = 0; c < count; ++c) {
      const int i = outside[begin + c];
      const std::vector<int> rows = block_of(i);
      Eigen::RowVectorXd mean = cross.col(c).transpose() * alpha;
      double explained = cross.col(c).dot(v.col(c));
      if (!rows.empty()) {
        const Eigen::MatrixXd C = inverse_block(rows);
        Eigen::VectorXd vb(static_cast<Eigen::Index>(rows.size()));
        for (size_t r = 0; r < rows.size(); ++r) vb[static_cast<Eigen::Index>(r)] = v(rows[r], c);
        const Eigen::VectorXd w = C * vb;
        mean -= w.transpose() * internal::SelectRows(alpha, rows);
        explained -= vb.dot(w);
      }
      const double prior = base(i, i);
      const double variance = std::max(prior + noise - explained, noise_floor * (prior + noise));
      z.row(i) = (y.row(i) - mean) / std::sqrt(variance);
    }
  }
  return z;
}

Eigen::VectorXd GroupResidualsFromInliers(const MarginalLikelihood& likelihood,
                                          const Eigen::VectorXd& leverage,
                                          const std::vector<std::vector<int>>& groups,
                                          int max_given, Eigen::VectorXd* dof) {
  const KernelMatrix& matrix = likelihood.kernel_matrix();
  const Kernel& kernel = likelihood.kernel();
  const Eigen::MatrixXd& y = likelihood.outputs();
  const int n = matrix.rows();
  const int count = static_cast<int>(groups.size());
  const double noise = kernel.noise_variance();
  max_given = std::max(max_given, 0);
  // Which group every sample is in (-1: none), to leave a group's own samples out.
  std::vector<int> owner(n, -1);
  int largest = 0;
  for (int g = 0; g < count; ++g) {
    for (int i : groups[g]) owner[i] = g;
    largest = std::max(largest, static_cast<int>(groups[g].size()));
  }
  // The candidates of a member: every sample (dense), its neighbours in the compact support
  // (sparse), or its nearest in the kernel's scaled inputs (full-scale: the taper's support is
  // crowded in places and empty in others, and the entries below are the kernel's own).
  const bool dense = likelihood.is_dense();
  const bool full_scale = likelihood.is_full_scale();
  const SparseMatrix pattern =
      likelihood.is_sparse() ? SparseMatrix(matrix.sparse_base().selfadjointView<Eigen::Lower>())
                             : SparseMatrix();
  Eigen::MatrixXi nearest;
  if (full_scale)
    nearest = NearestNeighbours(ScaledInputs(matrix.inputs(), kernel), max_given + largest,
                                matrix.threads());
  const RowMajorMatrix& points = matrix.points();
  const int d = static_cast<int>(points.cols());
  // The kernel's own B on every path: on the full-scale model its approximation would only lose
  // what the group's nearest inliers say (at 2,000 navigation trajectories it halved the outlier
  // groups found at precision 0.9).
  auto entry = [&](int i, int j) {
    return kernel.Evaluate(points.row(i).data(), points.row(j).data(), d);
  };
  Eigen::VectorXd distance2(count);
  if (dof) *dof = Eigen::VectorXd(count);
  std::vector<std::pair<double, int>> candidates;
  std::vector<double> best;  // The largest B of each candidate to any member (-1: not seen).
  std::vector<int> rows;
  const int threads = internal::ThreadCount(matrix.threads(), 2e5 * count);
  internal::ParallelStop stop([&likelihood] { return likelihood.StopRequested(); });
#pragma omp parallel for schedule(dynamic, 16) num_threads(threads) if (threads > 1) \
    firstprivate(candidates, best, rows)
  for (int g = 0; g < count; ++g) {
    if (stop()) continue;
    const std::vector<int>& members = groups[g];
    const int b = static_cast<int>(members.size());
    if (dof) (*dof)[g] = static_cast<double>(b) * static_cast<double>(y.cols());
    if (best.empty()) best.assign(n, -1.0);
    candidates.clear();
    auto consider = [&](int i, int j) {
      if (owner[j] == g || leverage[j] <= 0.5) return;
      if (best[j] < 0.0) candidates.emplace_back(0.0, j);
      best[j] = std::max(best[j], entry(i, j));
    };
    for (int i : members) {
      if (dense) {
        for (int j = 0; j < n; ++j) consider(i, j);
      } else if (full_scale) {
        for (Eigen::Index p = 0; p < nearest.cols(); ++p) consider(i, nearest(i, p));
      } else {
        for (SparseMatrix::InnerIterator it(pattern, i); it; ++it)
          consider(i, static_cast<int>(it.row()));
      }
    }
    for (auto& candidate : candidates) {
      candidate.first = best[candidate.second];
      best[candidate.second] = -1.0;
    }
    const std::vector<int> given = Nearest(&candidates, max_given);
    const int s = static_cast<int>(given.size());
    // One block over the given inliers and the group: [K_CC, B_CG; B_GC, B_GG].
    rows = given;
    rows.insert(rows.end(), members.begin(), members.end());
    const int t = s + b;
    Eigen::MatrixXd block(t, t);
    for (int q = 0; q < t; ++q)
      for (int p = q; p < t; ++p) block(p, q) = block(q, p) = entry(rows[p], rows[q]);
    block.diagonal().array() += noise;
    Eigen::MatrixXd residual(b, y.cols());
    for (int p = 0; p < b; ++p) residual.row(p) = y.row(members[p]);
    Eigen::MatrixXd covariance = block.bottomRightCorner(b, b);
    if (s > 0) {
      const Eigen::LLT<Eigen::MatrixXd> llt(block.topLeftCorner(s, s));
      Eigen::MatrixXd values(s, y.cols());
      for (int p = 0; p < s; ++p) values.row(p) = y.row(given[p]);
      const Eigen::MatrixXd cross = block.topRightCorner(s, b);
      const Eigen::MatrixXd weights = llt.solve(cross);  // K_CC^-1 B_CG
      residual.noalias() -= weights.transpose() * values;
      covariance.noalias() -= cross.transpose() * weights;
    }
    const Eigen::LLT<Eigen::MatrixXd> joint(0.5 * (covariance + covariance.transpose()));
    distance2[g] = joint.info() == Eigen::Success ? joint.matrixL().solve(residual).squaredNorm()
                                                  : std::numeric_limits<double>::quiet_NaN();
  }
  if (stop.stopped()) distance2.setConstant(std::numeric_limits<double>::quiet_NaN());
  return distance2;
}

RobustStart::RobustStart() : options_(Options()) {}

bool RobustStart::Options::IsValid(std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (!(trim_threshold > 0.5) || !std::isfinite(trim_threshold))
    return fail("trim_threshold must be finite and > 0.5");
  if (!(flag_threshold > 0.5) || !std::isfinite(flag_threshold))
    return fail("flag_threshold must be finite and > 0.5");
  if (!(group_flag_threshold > 0.5) || !std::isfinite(group_flag_threshold))
    return fail("group_flag_threshold must be finite and > 0.5");
  if (max_steps < 1) return fail("max_steps must be >= 1");
  if (!(max_trimmed_share >= 0.0 && max_trimmed_share < 0.5))
    return fail("max_trimmed_share must lie in [0, 0.5)");
  if (subsample < 0) return fail("subsample must be >= 0");
  if (block_neighbours < 0) return fail("block_neighbours must be >= 0");
  if (local_scale_neighbours < 0) return fail("local_scale_neighbours must be >= 0");
  if (group_given < 1) return fail("group_given must be >= 1");
  for (int id : groups)
    if (id < 0) return fail("group ids must be non-negative");
  if (!(settled_share >= 0.0 && settled_share < 1.0))
    return fail("settled_share must lie in [0, 1)");
  if (!(step_function_tolerance >= 0.0)) return fail("step_function_tolerance must be >= 0");
  return true;
}

std::string RobustStart::Summary::BriefReport() const {
  std::ostringstream s;
  s << "Robust start: " << (success ? "done" : "failed") << " (" << message << "), " << steps
    << " concentration step(s) on " << samples << " samples, trimmed per step [";
  for (size_t k = 0; k < trimmed_per_step.size(); ++k) s << (k ? " " : "") << trimmed_per_step[k];
  s << "], " << flagged << " flagged, noise x " << noise_correction << ", " << seconds << " s";
  if (!flag_rule.empty()) s << "; flags beyond " << flag_rule;
  if (final_refits > 0) {
    s << "; " << final_refits << " refit(s) on the final inliers (flags changed [";
    for (size_t k = 0; k < final_changed.size(); ++k) s << (k ? " " : "") << final_changed[k];
    s << "])";
  }
  if (!kernel_likelihoods.empty()) {
    s << "; kernel " << kernel_chosen << " (LML";
    for (const auto& [name, lml] : kernel_likelihoods) s << " " << name << " " << lml;
    s << ")";
  }
  return s.str();
}

VecchiaFit::Options VecchiaStepOptions(const RobustStart::Options& robust,
                                       const HyperparameterFit::Options& hyper, std::uint64_t seed,
                                       const std::function<bool()>& should_stop,
                                       const LikelihoodOptions& likelihood) {
  VecchiaFit::Options fit;
  fit.vecchia = likelihood.vecchia;
  fit.vecchia.threads = likelihood.threads;
  fit.hyperparameter_fit = hyper;
  fit.flag_threshold = robust.flag_threshold;
  fit.group_flag_threshold = robust.group_flag_threshold;
  fit.local_scale_neighbours = robust.local_scale_neighbours;
  fit.max_rounds = robust.max_steps;
  fit.kernel_candidates = robust.kernel_candidates;
  fit.final_refit = robust.final_refit;
  fit.seed = seed;
  fit.should_stop = should_stop;
  fit.progress = robust.progress;
  return fit;
}

bool RobustStart::FitOnEverySample(MarginalLikelihood* likelihood, const LikelihoodOptions& options,
                                   Kernel start, Kernel* kernel, Eigen::VectorXd* inlier,
                                   Summary* summary) const {
  const int n = likelihood->num_samples();
  Eigen::MatrixXd gathered_inputs, gathered_outputs;
  if (likelihood->samples_on_ranks()) {
    // n (d + m) values on rank 0, a small part of what the factorisations hold on every rank.
    std::vector<long long> rows(static_cast<size_t>(n));
    std::iota(rows.begin(), rows.end(), 0LL);
    GatherRankRows(likelihood->rank_samples(), rows, &gathered_inputs, &gathered_outputs);
    if (likelihood->output_offset().size() == gathered_outputs.cols())
      gathered_outputs.rowwise() -= likelihood->output_offset();
  }
  const bool gathered = likelihood->samples_on_ranks();
  const Eigen::MatrixXd& inputs = gathered ? gathered_inputs : likelihood->kernel_matrix().inputs();
  const Eigen::MatrixXd& outputs = gathered ? gathered_outputs : likelihood->outputs();
  VecchiaFit::Options fit = VecchiaStepOptions(options_, options_.hyperparameter_fit, options_.seed,
                                               options_.should_stop, options);
  // The sparse path's own cap, so that the kernel handed back factorises as the subsampled one did.
  internal::CapRadiusByAllSamples(*likelihood, start, &fit.hyperparameter_fit);
  fit.correct_noise = options_.correct_noise;
  summary->on_every_sample = true;
  summary->flag_rule = FlagRule(options_.flag_threshold, false);
  summary->samples = n;
  // The kernel handed back is the final inliers' own fit (VecchiaFit's final refit), uncorrected.
  summary->noise_correction = 1.0;
  Eigen::VectorXd leverage;
  if (!VecchiaFit(fit).Fit(inputs, outputs, likelihood->modulation(), &start, &leverage,
                           &summary->vecchia)) {
    summary->cancelled = summary->vecchia.cancelled;
    summary->message = summary->vecchia.message;
    return false;
  }
  const VecchiaFit::Summary& v = summary->vecchia;
  summary->steps = static_cast<int>(v.rounds.size());
  summary->flagged = v.flagged;
  summary->scores = v.scores;
  summary->fits = v.hyperparameters;
  for (const VecchiaFit::Round& round : v.rounds)
    summary->trimmed_per_step.push_back(round.flagged);
  for (const VecchiaFit::KernelScore& score : v.kernel_scores)
    summary->kernel_likelihoods.emplace_back(score.name, score.log_marginal_likelihood);
  summary->kernel_chosen = start.Name();
  summary->final_refits = v.final_refits;
  std::string error;
  if (!likelihood->SetKernel(start, &error)) {
    summary->message = "the kernel of the every-sample steps does not fit the solver: " + error;
    return false;
  }
  *kernel = start;
  *inlier = leverage;
  summary->message = "steps on every sample (nearest-neighbour likelihood): " + v.message;
  return true;
}

bool RobustStart::Fit(MarginalLikelihood* likelihood, const LikelihoodOptions& options,
                      Kernel* kernel, Eigen::VectorXd* inlier, Summary* summary) const {
  const auto started = std::chrono::steady_clock::now();
  *summary = Summary();
  auto finish = [&](bool ok, const std::string& message) {
    summary->success = ok && !summary->cancelled;
    summary->message = summary->cancelled ? kCancelledMessage : message;
    summary->seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    return summary->success;
  };
  std::string error;
  if (!options_.IsValid(&error)) return finish(false, "invalid options: " + error);
  // Both empty when the samples live on the ranks: what is read of them is read there.
  const Eigen::MatrixXd& inputs = likelihood->kernel_matrix().inputs();
  const Eigen::MatrixXd& outputs = likelihood->outputs();
  const int n = likelihood->num_samples();
  const double threshold = options_.trim_threshold;
  const bool grouped = !options_.groups.empty();
  if (grouped && static_cast<int>(options_.groups.size()) != n)
    return finish(false, "groups need one id per sample");
  const bool on_ranks = likelihood->samples_on_ranks();
  const RankSamples& samples = likelihood->rank_samples();
  if (on_ranks && (grouped || options_.subsample <= 0 || n <= options_.subsample)) {
    return finish(false,
                  "the robust start on samples that live on the ranks runs its steps on a "
                  "subsample, without groups: it needs more than `subsample` samples");
  }
  const double correction =
      options_.correct_noise && !grouped ? 1.0 / TrimmedNormalVariance(threshold) : 1.0;
  summary->noise_correction = correction;

  // Robust output scales: the signal variance starts at the MAD variance of the outputs, the noise
  // at a tenth of it; var(y) would carry the outliers' squares. Every step starts a fit from
  // these scales of its own inliers (and from the last step's kernel, keeping the better).
  // `family`: the kernel whose type and length scale every fresh start takes (the start's, or the
  // chosen candidate once kernel_candidates have been compared).
  Kernel family = *kernel;
  bool restarted = false;
  auto fresh_start = [&](double scale2) {
    Kernel start = family;
    if (!IsFixed(options_.hyperparameter_fit, "g2")) start.set_signal_variance(scale2);
    if (!IsFixed(options_.hyperparameter_fit, "w2")) start.set_noise_variance(0.1 * scale2);
    return start;
  };
  Kernel current = fresh_start(on_ranks ? RobustScale2OnRanks(samples, likelihood->output_offset())
                                        : RobustScale2(outputs));
  if (options_.on_every_sample && options_.subsample > 0 && n > options_.subsample && !grouped &&
      likelihood->is_sparse()) {
    const bool ok = FitOnEverySample(likelihood, options, current, kernel, inlier, summary);
    return finish(ok, summary->message);
  }

  // The concentration steps run on a seeded subsample above options_.subsample samples.
  const bool subsampled = options_.subsample > 0 && n > options_.subsample;
  const std::uint64_t subsample_seed = options_.seed ^ 0x9e3779b97f4a7c15ULL;
  const std::vector<int> rows =
      !subsampled ? std::vector<int>()
      : grouped
          ? internal::SeededGroupSubsample(options_.groups, options_.subsample, subsample_seed)
          : internal::SubsampleFor(*likelihood, current, options_.subsample,
                                   options_.hyperparameter_fit.max_mean_neighbours, subsample_seed);
  const int size = subsampled ? static_cast<int>(rows.size()) : n;
  // The groups of the steps' samples and of all samples.
  std::vector<int> step_groups;
  if (grouped && subsampled) {
    for (int row : rows) step_groups.push_back(options_.groups[row]);
  } else if (grouped) {
    step_groups = options_.groups;
  }
  const std::vector<std::vector<int>> members_steps =
      grouped ? internal::GroupMembers(step_groups) : std::vector<std::vector<int>>();
  const std::vector<std::vector<int>> members_all =
      grouped && subsampled ? internal::GroupMembers(options_.groups) : members_steps;
  summary->samples = size;
  Eigen::MatrixXd step_inputs = inputs, step_outputs = outputs;
  if (subsampled) internal::LikelihoodRows(*likelihood, rows, &step_inputs, &step_outputs);
  HyperparameterFit::Options fit_options = options_.hyperparameter_fit;
  if (options_.should_stop) fit_options.should_stop = options_.should_stop;
  fit_options.function_tolerance =
      std::max(fit_options.function_tolerance, options_.step_function_tolerance);
  if (subsampled) internal::CapRadiusByAllSamples(*likelihood, current, &fit_options);

  // The full-scale model has no hyperparameter gradients: its hyperparameters are those of the
  // exact GP on the (sub)sample.
  LikelihoodOptions step_options = options;
  if (likelihood->is_full_scale()) step_options.solver = SolverType::kDense;
  std::unique_ptr<MarginalLikelihood> owned;
  MarginalLikelihood* steps_likelihood = likelihood;
  if (subsampled) {
    owned = std::make_unique<MarginalLikelihood>(step_inputs, step_outputs, current,
                                                 likelihood->modulation(), step_options);
    steps_likelihood = owned.get();
  }
  // Residuals of every sample of `target` from the inliers `in`, at `at`: leave one out, and
  // leave the sample's block of nearest inliers out (a cluster of errors hides from the first).
  // With groups: each group's distance and degrees of freedom instead.
  struct Residuals {
    Eigen::MatrixXd single, block;
    Eigen::VectorXd group, dof;
  };
  auto members_of = [&](Eigen::Index samples) -> const std::vector<std::vector<int>>& {
    return samples == size ? members_steps : members_all;
  };
  auto residuals = [&](MarginalLikelihood* target, const Kernel& at, const Eigen::VectorXd& in,
                       Residuals* z) {
    // The passes return NaN once the likelihood's stop request is seen.
    auto stopped = [&] { return summary->cancelled = target->StopRequested(); };
    if (!target->SetKernel(at, &error)) return false;
    if (grouped) {
      z->group = GroupResidualsFromInliers(*target, in, members_of(in.size()), options_.group_given,
                                           &z->dof);
      return !stopped();
    }
    LikelihoodEvaluation evaluation;
    if (!target->Evaluate(in, false, false, &evaluation, &error)) {
      stopped();
      return false;
    }
    z->single = ResidualsFromInliers(*target, in);
    if (stopped()) return false;
    if (options_.block_neighbours > 0)
      z->block = BlockResidualsFromInliers(*target, in, options_.block_neighbours);
    if (stopped()) return false;
    return z->single.allFinite() && !z->block.array().isInf().any();
  };
  // Labels from the residuals z of the current inliers `in`: 1 within `cutoff` robust standard
  // deviations (trim_threshold for the next step's inliers, flag_threshold for the flags) by
  // both residuals, each measured against its own spread over the inliers. *scores: the larger
  // of the two scores.
  const double flag = grouped ? options_.group_flag_threshold : options_.flag_threshold;
  summary->flag_rule = FlagRule(flag, grouped);
  // The neighbours of the local spread, on the steps' samples and on all samples.
  const int local = options_.local_scale_neighbours;
  const std::unique_ptr<RadiusSearch> near_steps =
      grouped ? nullptr : std::make_unique<RadiusSearch>(step_inputs);
  const std::unique_ptr<RadiusSearch> near_all =
      subsampled && !grouped && !on_ranks ? std::make_unique<RadiusSearch>(inputs) : nullptr;
  std::string spread_error;  // set when the ranks could not give the local spread
  // final: the returned flags, whose scores are measured against GroupSpread. Once `calibration`
  // is frozen, the flags take its rescaling and spread instead of their own.
  struct {
    double scale = 0.0, spread = 0.0;
    bool frozen = false;
  } calibration;
  auto group_labels = [&](const Residuals& z, const Eigen::VectorXd& in, double cutoff,
                          Eigen::VectorXd* scores, bool final) {
    const std::vector<std::vector<int>>& members = members_of(in.size());
    std::vector<bool> group_in(members.size());
    for (size_t g = 0; g < members.size(); ++g) group_in[g] = in[members[g].front()] > 0.5;
    double scale = final && calibration.frozen ? calibration.scale : 0.0;
    Eigen::VectorXd score = GroupScores(z.group, z.dof, group_in, &scale);
    if (final) {
      if (!calibration.frozen) {
        calibration.scale = scale;
        calibration.spread = GroupSpread(score, flag);
      }
      score /= calibration.spread;
    }
    const Eigen::VectorXd kept = Trim(score, cutoff, options_.max_trimmed_share);
    Eigen::VectorXd label(in.size());
    if (scores) scores->resize(in.size());
    for (size_t g = 0; g < members.size(); ++g) {
      for (int i : members[g]) {
        label[i] = kept[static_cast<Eigen::Index>(g)];
        if (scores) (*scores)[i] = score[static_cast<Eigen::Index>(g)];
      }
    }
    return label;
  };
  auto labels = [&](const Residuals& z, const Eigen::VectorXd& in, double cutoff,
                    Eigen::VectorXd* scores = nullptr) {
    if (grouped) return group_labels(z, in, cutoff, scores, scores != nullptr);
    Eigen::VectorXd score = Scores(z.single, ResidualSpread(z.single, in, threshold));
    // The flags (not the steps' trims, which only choose the samples the kernel is fitted on)
    // against the local spread of the leave-one-out scores: a cluster of errors predicts itself
    // under leave-one-out, so it cannot raise its own neighbourhood's spread.
    const bool all = score.size() != size;
    const Eigen::VectorXd factor =
        cutoff < flag ? Eigen::VectorXd::Ones(score.size())
        : all && on_ranks
            ? LocalSpreadOnRanks(*likelihood, score, local, in, &spread_error)
            : LocalSpread(score, all ? *near_all : *near_steps, local, options.threads, in);
    if (z.block.size() > 0) {
      // The block residual trims only at the flag threshold: trimming at 2.5 by both would leave
      // out twice the clean samples that TrimmedNormalVariance corrects the noise for, which
      // flagged more clean ones (10 % outliers from another field: RMSE 0.237 -> 0.27).
      const double ratio = cutoff / std::max(cutoff, kBlockReference);
      const Eigen::VectorXd block = Scores(z.block, ResidualSpread(z.block, in, threshold));
      for (Eigen::Index i = 0; i < score.size(); ++i)
        if (std::isfinite(block[i])) score[i] = std::max(score[i], ratio * block[i]);
    }
    score = score.cwiseQuotient(factor);
    Eigen::VectorXd label = Trim(score, cutoff, options_.max_trimmed_share);
    if (scores) *scores = std::move(score);
    return label;
  };
  Eigen::VectorXd in = Eigen::VectorXd::Ones(size);
  Residuals z;
  bool converged = false;
  // Maximum likelihood of `start` on the inliers `kept` of the (sub)sample: the candidate and its
  // fit summary; false with *message on failure.
  auto fit_on = [&](const std::vector<int>& kept, const std::vector<Kernel>& starts, Kernel* fitted,
                    HyperparameterFit::Summary* fit, std::string* message) {
    MarginalLikelihood inliers(internal::SelectRows(step_inputs, kept),
                               internal::SelectRows(step_outputs, kept), starts.front(),
                               likelihood->modulation(), step_options);
    bool have = false;
    for (const Kernel& start : starts) {
      HyperparameterFit::Summary trial;
      Kernel candidate = start;
      if (!inliers.SetKernel(start, message)) return false;
      if (!HyperparameterFit(fit_options)
               .Fit(&inliers, Eigen::VectorXd::Ones(kept.size()), &candidate, &trial)) {
        if (have) continue;
        *message = trial.message;
        return false;
      }
      if (!have || trial.final_log_marginal_likelihood > fit->final_log_marginal_likelihood) {
        *fit = trial;
        *fitted = candidate;
      }
      have = true;
      if (trial.cancelled) break;
    }
    return true;
  };
  // The concentration steps from `current` and `in`; false ends Fit (failure or cancellation).
  auto concentrate = [&]() {
    converged = false;
    for (int step = 0; step < options_.max_steps; ++step) {
      if (options_.should_stop && options_.should_stop()) {
        summary->cancelled = true;
        return false;
      }
      if (!residuals(steps_likelihood, current, in, &z)) return false;
      const Eigen::VectorXd next = labels(z, in, threshold);
      if (options_.checkpoint && !subsampled) options_.checkpoint(labels(z, in, flag), current);
      if (options_.progress) {
        options_.progress(
            step, static_cast<int>(size - next.sum()),
            std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count());
      }
      const int changed = static_cast<int>((next - in).cwiseAbs().sum());
      if (step > 0 && changed <= std::max(1.0, options_.settled_share * size)) {
        converged = true;
        break;
      }
      in = next;
      summary->trimmed_per_step.push_back(static_cast<int>(size - in.sum()));
      std::vector<int> kept;
      for (int i = 0; i < size; ++i)
        if (in[i] > 0.5) kept.push_back(i);
      // Maximum likelihood on the inliers alone: the trimmed samples must not even form a second GP
      // of the same kernel, or their squares pull the signal variance up again. Two starts: the
      // last kernel, which outliers may have shaped (a fit from it once stayed at a noise of 12
      // where the inliers' was 0.01), and the robust scales of the inliers; the better likelihood
      // on the same samples wins. (Only the last kernel from the third step on saves a third of the
      // time at n = 808, but it moved the noise of clean 200-sample fields by up to 1.5x in either
      // direction.) After a kernel switch the current kernel was fitted on trimmed inliers already:
      // it is the only start (a second one cost 30 % of a 7,800-sample Walker Lake fit).
      std::vector<Kernel> starts;
      if (!restarted)
        starts.push_back(fresh_start(RobustScale2(internal::SelectRows(step_outputs, kept))));
      if (step > 0 || restarted) starts.push_back(current);
      HyperparameterFit::Summary fit;
      Kernel fitted = current;
      if (!fit_on(kept, starts, &fitted, &fit, &error)) return false;
      summary->fits.push_back(fit);
      ++summary->steps;
      if (fit.cancelled) {
        summary->cancelled = true;
        return false;
      }
      // The trimmed likelihood sees only residuals within the threshold, so its noise is too small
      // by TrimmedNormalVariance: correct it before it decides the next trim.
      if (!IsFixed(options_.hyperparameter_fit, "w2"))
        fitted.set_noise_variance(fitted.noise_variance() * correction);
      current = fitted;
    }
    return true;
  };
  if (!concentrate()) return finish(false, error);
  if (!options_.kernel_candidates.empty() && !summary->fits.empty()) {
    // Each candidate fitted on the inliers the last step was fitted on, from the current
    // hyperparameters (the trimmed fits' uncorrected noise): the likelihoods compare on the same
    // samples with as many hyperparameters each.
    std::vector<int> kept;
    for (int i = 0; i < size; ++i)
      if (in[i] > 0.5) kept.push_back(i);
    double best = summary->fits.back().final_log_marginal_likelihood;
    summary->kernel_likelihoods.emplace_back(current.Name(), best);
    Kernel chosen = current;
    bool switched = false;
    for (const Kernel& type : options_.kernel_candidates) {
      Kernel start = type;
      start.set_signal_variance(current.signal_variance());
      start.set_noise_variance(current.noise_variance() / correction);
      if (!type.IsCompact() && !current.IsCompact())
        start.set_length_scale2(current.length_scale2());
      if (type.IsCompact() && current.IsCompact())
        start.set_support_radius(current.support_radius());
      start.set_input_scales(current.input_scales());
      Kernel fitted = start;
      HyperparameterFit::Summary fit;
      if (!fit_on(kept, {start}, &fitted, &fit, &error)) return finish(false, error);
      if (fit.cancelled) {
        summary->cancelled = true;
        return finish(false, "");
      }
      summary->kernel_likelihoods.emplace_back(fitted.Name(), fit.final_log_marginal_likelihood);
      if (fit.final_log_marginal_likelihood > best) {
        best = fit.final_log_marginal_likelihood;
        chosen = fitted;
        if (!IsFixed(options_.hyperparameter_fit, "w2"))
          chosen.set_noise_variance(chosen.noise_variance() * correction);
        switched = true;
      }
    }
    summary->kernel_chosen = chosen.Name();
    if (switched) {
      // The inliers were trimmed by the start's kernel: let the chosen one trim its own.
      family = chosen;
      family.set_length_scale2(kernel->length_scale2());
      current = chosen;
      restarted = true;
      if (!concentrate()) return finish(false, error);
    }
  }
  if (grouped && options_.group_reweight && !summary->fits.empty()) {
    // The reweighting step: the kernel refitted on every group within the flag threshold. The
    // steps' fits saw only groups within trim_threshold, and where clean groups have heavier
    // tails than chi-square that trims clean ones too and shrinks the noise (2,000 navigation
    // trajectories: w2 0.039 against the oracle's 0.093), which flags more clean groups again.
    if (!residuals(steps_likelihood, current, in, &z)) return finish(false, error);
    const Eigen::VectorXd wide = labels(z, in, flag);
    std::vector<int> kept;
    for (int i = 0; i < size; ++i)
      if (wide[i] > 0.5) kept.push_back(i);
    HyperparameterFit::Summary fit;
    Kernel fitted = current;
    if (!fit_on(kept, {current}, &fitted, &fit, &error)) return finish(false, error);
    summary->fits.push_back(fit);
    if (fit.cancelled) {
      summary->cancelled = true;
      return finish(false, "");
    }
    current = fitted;
    in = wide;
    converged = false;
  }
  // The final inliers at the final kernel, on all samples. Without a subsample the converged
  // loop has just computed them (otherwise one more residual pass does); with one, a pass at g = 1
  // and one from its inliers, so that a cluster of outliers that hid each other at g = 1 shows in
  // the second.
  // With groups, concentration passes at the final kernel until the inliers settle: group
  // passes are cheap (2 s on 10,000 samples), and at 30 % outlier trajectories from one other
  // map those kept by the first pass predict each other (recall 0.35 after one pass). They trim
  // at trim_threshold first, then at the flags' own rule (flag_threshold against GroupSpread),
  // so that the final scores condition on every group that is not flagged: conditioning on
  // the groups within trim_threshold alone leaves the clean groups of hard regions out, and
  // their neighbours then look like outliers (2,000 navigation trajectories, 10 % other-map:
  // recall at precision 0.9 of the final scores 0.65, against 0.77 given the flags' inliers
  // and 0.84 given the true ones).
  Eigen::VectorXd final_in;
  Eigen::VectorXd given;  // the inliers the final scores condition on
  if (!subsampled && !grouped) {
    if (!converged && !residuals(likelihood, current, in, &z)) return finish(false, error);
    final_in = labels(z, in, flag, &summary->scores);
    given = in;
  } else {
    Eigen::VectorXd kept = subsampled ? Eigen::VectorXd::Ones(n) : in;
    if (!residuals(likelihood, current, kept, &z)) return finish(false, error);
    const int passes = grouped ? options_.max_steps : 1;
    for (int pass = 0; pass < passes; ++pass) {
      if (options_.should_stop && options_.should_stop()) {
        summary->cancelled = true;
        return finish(false, "");
      }
      const Eigen::VectorXd next = labels(z, kept, threshold);
      const int changed = static_cast<int>((next - kept).cwiseAbs().sum());
      kept = next;
      if (!residuals(likelihood, current, kept, &z)) return finish(false, error);
      if (pass > 0 && changed <= std::max(1.0, options_.settled_share * n)) break;
    }
    if (grouped) {
      // One pass at the flags' rule (scores asked for: against GroupSpread) chooses the groups
      // the final scores condition on, and its calibration is kept for the final flags.
      // Repeated, it would let outlier groups back in that then predict each other (30 %
      // other-map trajectories: none flagged).
      if (options_.should_stop && options_.should_stop()) {
        summary->cancelled = true;
        return finish(false, "");
      }
      Eigen::VectorXd scores;
      kept = labels(z, kept, flag, &scores);
      calibration.frozen = true;
      if (!residuals(likelihood, current, kept, &z)) return finish(false, error);
    }
    final_in = labels(z, kept, flag, &summary->scores);
    given = kept;
  }
  if (!spread_error.empty()) return finish(false, spread_error);
  // With groups the reweighting step above is the refit on the groups within the flags: a refit
  // on every unflagged group and a recomputation of the flags let a bad group the flags missed
  // unflag the others (8 demonstrations, 2 rough ones: w2 0.009 -> 0.18 and both bad ones kept,
  // measured).
  if (options_.final_refit && !grouped && !summary->fits.empty()) {
    // The inliers' own model: the kernel refitted on the unflagged samples alone (every one of
    // them: FitOnInliers), at the fit's own tolerance and without a noise correction (trimming
    // at the flags cuts almost nothing of a normal law), then the flags recomputed under it; a
    // flag that changes triggers another refit, at most kFinalRefits in all, the last one always
    // on the last flags. The steps' kernel was fitted on the samples within trim_threshold and
    // corrected as if their residuals were normal, which real fields' are not.
    constexpr int kFinalRefits = 3;
    fit_options.function_tolerance = options_.hyperparameter_fit.function_tolerance;
    for (int refit = 0; refit < kFinalRefits; ++refit) {
      HyperparameterFit::Summary fit;
      Kernel fitted = current;
      const bool fitted_ok = internal::FitOnInliers(likelihood, step_options, final_in,
                                                    options_.subsample, fit_options, &fitted, &fit);
      summary->fits.push_back(fit);
      if (!fitted_ok) return finish(false, fit.message);
      if (fit.cancelled) {
        summary->cancelled = true;
        return finish(false, "");
      }
      current = fitted;
      summary->final_refits = refit + 1;
      summary->noise_correction = 1.0;
      if (refit + 1 == kFinalRefits) break;
      // The same rule under the new kernel: the scores condition on the same inliers as before
      // (those within trim_threshold, without groups), so that samples just inside the flags
      // (the unflagged part of a cluster of errors) do not predict each other.
      if (!residuals(likelihood, current, given, &z)) return finish(false, error);
      Eigen::VectorXd scores;
      const Eigen::VectorXd next = labels(z, given, flag, &scores);
      if (!spread_error.empty()) return finish(false, spread_error);
      const int changed = static_cast<int>((next - final_in).cwiseAbs().sum());
      summary->final_changed.push_back(changed);
      final_in = next;
      summary->scores = std::move(scores);
      if (changed == 0) break;
    }
  }
  if (!likelihood->SetKernel(current, &error)) return finish(false, error);
  *kernel = current;
  *inlier = final_in;
  summary->flagged = static_cast<int>(n - final_in.sum());
  return finish(true, "concentrated");
}

}  // namespace levgp
