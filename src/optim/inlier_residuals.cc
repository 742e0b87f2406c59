#include "levgp/optim/inlier_residuals.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <utility>

#include "kernels/parallel.h"
#include "levgp/linalg/dense_cholesky.h"
#include "optim/local_predictive.h"
#include "optim/subsample.h"

namespace levgp {

namespace {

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

}  // namespace levgp
