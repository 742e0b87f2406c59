// Private: the answer of a NeighbourQuery (factorization.h) for one row of B. One function for the
// process that holds B and for every MPI rank that holds its own rows of it, so that both give the
// same numbers bit for bit.
#ifndef LEVGP_SRC_KERNELS_NEIGHBOUR_CONDITIONAL_H_
#define LEVGP_SRC_KERNELS_NEIGHBOUR_CONDITIONAL_H_

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "levgp/kernels/kernel.h"

namespace levgp {
namespace internal {

/// Reused between rows: one per thread.
struct NeighbourScratch {
  std::vector<std::pair<double, int>> candidates;  // (B_kj, j)
  std::vector<int> members;
  std::vector<double> cross;
  Eigen::MatrixXd local;
};

/// Row k of B: its `count` neighbours (in increasing sample order, k itself among them) with
/// their entries B_kj. in_block(j): j may condition k; id(j): j's sample number (ties of
/// leave_out); weight(j, o), o < m: what the mean is of; point(j): j's d coordinates, as
/// Kernel::Evaluate reads them. Writes the mean into mean[0..m), B_kk into *prior and, when
/// explained is not null, the explained variance (NeighbourQuery).
template <typename InBlock, typename Id, typename Weight, typename Point>
void ConditionRow(const Kernel& kernel, int d, double noise, int leave_out, int max_given, int k,
                  const int* neighbours, const double* values, int count, const InBlock& in_block,
                  const Id& id, const Weight& weight, int m, const Point& point, double* mean,
                  double* prior, double* explained, NeighbourScratch* scratch) {
  std::vector<int>& members = scratch->members;
  std::vector<double>& cross = scratch->cross;
  members.clear();
  cross.clear();
  for (int o = 0; o < m; ++o) mean[o] = 0.0;
  *prior = 0.0;
  if (leave_out <= 0) {
    for (int e = 0; e < count; ++e) {
      const int j = neighbours[e];
      if (j == k) {
        *prior = values[e];
      } else if (in_block(j)) {
        members.push_back(j);
        cross.push_back(values[e]);
        for (int o = 0; o < m; ++o) mean[o] += values[e] * weight(j, o);
      }
    }
  } else {
    std::vector<std::pair<double, int>>& candidates = scratch->candidates;
    candidates.clear();
    for (int e = 0; e < count; ++e) {
      const int j = neighbours[e];
      if (j == k) {
        *prior = values[e];
      } else if (in_block(j)) {
        candidates.emplace_back(values[e], j);
      }
    }
    const int available = static_cast<int>(candidates.size());
    if (available < 2 * leave_out) {
      const double nan = std::numeric_limits<double>::quiet_NaN();
      for (int o = 0; o < m; ++o) mean[o] = nan;
      if (explained) *explained = nan;
      return;
    }
    // The nearest leave_out + max_given: the ones beyond carry little, and a crowded support
    // (hundreds of neighbours in 4-D) would cost their cube.
    const int limit = std::min(available, leave_out + std::max(max_given, 1));
    std::partial_sort(candidates.begin(), candidates.begin() + limit, candidates.end(),
                      [&id](const std::pair<double, int>& a, const std::pair<double, int>& b) {
                        return a.first > b.first ||
                               (a.first == b.first && id(a.second) < id(b.second));
                      });
    for (int p = leave_out; p < limit; ++p) {
      members.push_back(candidates[p].second);
      cross.push_back(candidates[p].first);
    }
  }
  const int s = static_cast<int>(members.size());
  if (leave_out <= 0 && !explained) return;
  if (explained) *explained = 0.0;
  if (s == 0) return;
  Eigen::MatrixXd& local = scratch->local;
  local.resize(s, s);
  for (int q = 0; q < s; ++q) {
    for (int p = q; p < s; ++p)
      local(p, q) = local(q, p) = kernel.Evaluate(point(members[p]), point(members[q]), d);
    local(q, q) += noise;
  }
  const Eigen::Map<const Eigen::VectorXd> c(cross.data(), s);
  const Eigen::LLT<Eigen::MatrixXd> factor(local);
  const Eigen::VectorXd solved = factor.solve(c);
  if (explained) *explained = c.dot(solved);
  if (leave_out <= 0) return;
  // The kriging mean: solved^T weights_N.
  for (int o = 0; o < m; ++o) {
    double sum = 0.0;
    for (int p = 0; p < s; ++p) sum += solved[p] * weight(members[p], o);
    mean[o] = sum;
  }
}

constexpr double kLogTwoPi = 1.8378770664093454836;

/// log N(residual; 0, variance).
inline double LogNormal(double residual, double variance) {
  return -0.5 * (kLogTwoPi + std::log(variance) + residual * residual / variance);
}

/// The flip search's change of objective F = -L + lambda |{g = 0}| when sample k alone moves to
/// the other block at binary leverages (K block diagonal): its own block's leave-one-out
/// predictive, N(alpha_k v_own; v_own) with v_own = 1 / (K^-1)_kk, gives way to the other block's,
/// N(y_k - mean_k; v_other). `penalty` is +lambda for a sample that leaves S, -lambda for one that
/// returns. One formula for the process that holds every row and for each MPI rank.
inline double MoveGain(const double* y, const double* other_mean, double other_variance,
                       const double* alpha, double own_variance, int m, double penalty) {
  double delta_l = 0.0;
  for (int o = 0; o < m; ++o) {
    delta_l += LogNormal(y[o] - other_mean[o], other_variance) -
               LogNormal(alpha[o] * own_variance, own_variance);
  }
  return -delta_l + penalty;
}

/// The cheap screen before MoveGain: with the exact other-block mean, the best any variance in
/// [w2, g2 + w2] can do bounds the gain from below. Only a negative bound needs the exact variance.
inline double MoveGainBound(const double* y, const double* other_mean, const double* alpha,
                            double own_variance, int m, double noise, double signal,
                            double penalty) {
  double own = 0.0, mean_square = 0.0;
  for (int o = 0; o < m; ++o) {
    own += LogNormal(alpha[o] * own_variance, own_variance);
    const double r = y[o] - other_mean[o];
    mean_square += r * r / m;
  }
  const double v = std::min(std::max(mean_square, noise), signal + noise);
  double best_other = 0.0;
  for (int o = 0; o < m; ++o) best_other += LogNormal(y[o] - other_mean[o], v);
  return -(best_other - own) + penalty;
}

/// Row k's MoveGain from its neighbours (ConditionRow's arguments, with in_other(j): j lies in
/// the block k is not in, and weight(j, o) = alpha_jo, alpha = K^-1 Y), after the screen
/// MoveGainBound: false when the screen rules the move out. `mean` holds m doubles of scratch.
template <typename InOther, typename Id, typename Alpha, typename Point>
bool ScoreMoveRow(const Kernel& kernel, int d, int k, const int* neighbours, const double* values,
                  int count, const InOther& in_other, const Id& id, const Alpha& alpha, int m,
                  const Point& point, const double* y, const double* alpha_k,
                  double inverse_diagonal, double penalty, double* mean, NeighbourScratch* scratch,
                  double* gain) {
  const double noise = kernel.noise_variance();
  double prior = 0.0;
  ConditionRow(kernel, d, noise, 0, 0, k, neighbours, values, count, in_other, id, alpha, m, point,
               mean, &prior, nullptr, scratch);
  const double own_variance = 1.0 / inverse_diagonal;
  if (!(MoveGainBound(y, mean, alpha_k, own_variance, m, noise, kernel.signal_variance(), penalty) <
        0.0))
    return false;
  double explained = 0.0;
  ConditionRow(kernel, d, noise, 0, 0, k, neighbours, values, count, in_other, id, alpha, m, point,
               mean, &prior, &explained, scratch);
  *gain = MoveGain(y, mean, prior + noise - explained, alpha_k, own_variance, m, penalty);
  return true;
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_KERNELS_NEIGHBOUR_CONDITIONAL_H_
