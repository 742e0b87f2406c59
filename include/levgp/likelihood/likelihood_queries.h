// What the optimisers ask of a MarginalLikelihood besides its value and gradients, on the sparse
// path: the local predictive of each sample from its neighbours, the robust start's local spread,
// one round of the flip search, and the stochastic gradient. Each is answered in this process or,
// on MUMPS, where the rows of K live (src/likelihood/rank_passes/).
#ifndef LEVGP_LIKELIHOOD_LIKELIHOOD_QUERIES_H_
#define LEVGP_LIKELIHOOD_LIKELIHOOD_QUERIES_H_

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "levgp/export.h"

namespace levgp {

/// What to ask of each sample's neighbours in the pattern of B
/// (MarginalLikelihood::ConditionOnNeighbours): the sparse path's local predictive of the flip
/// search and the robust start. Conditioning on neighbours alone (B_kj = 0 beyond the support)
/// never gives less than the exact predictive variance and costs a small dense solve per row
/// instead of solves with the factor.
struct LEVGP_EXPORT NeighbourQuery {
  std::vector<signed char> block;  ///< Per sample: its block, 0 or 1.
  /// Per sample k: the block its conditioning set N_k is drawn from, or -1 (not asked).
  std::vector<signed char> target;
  Eigen::MatrixXd weights;      ///< n x m (m may be 0): what the mean is of.
  bool want_explained = false;  ///< The explained variance (always with leave_out > 0).
  /// 0: N_k = {j != k : B_kj != 0, block[j] == target[k]}, and the mean is sum_{N_k} B_kj
  /// weights_j (with weights = K^-1 Y at binary leverages: the exact mean from the other block).
  /// > 0: of those candidates, the leave_out nearest (largest B_kj, ties to the lower sample) are
  /// left out and N_k is the next max_given (at least one); the mean is the kriging mean
  /// c^T (B_NN + w2 I)^-1 weights_N. A row with fewer than 2 leave_out candidates is NaN.
  int leave_out = 0;
  int max_given = 0;
  /// The weights are the outputs Y the likelihood was given (centred; `weights` left empty), so
  /// that where the samples live on the ranks nobody has to send them.
  bool weights_are_outputs = false;
  /// The mean comes back as the residual y_k - mean_k of those outputs.
  bool residual = false;
};

/// The robust start's local spread asked where the rows live
/// (MarginalLikelihood::NeighbourMedians): per sample, the upper median of `values` over those of
/// its min(k, n - 1) nearest other samples (Euclidean in the inputs as given, ties to the lower
/// sample) whose flag is set; NaN when fewer than a quarter of them are.
struct LEVGP_EXPORT NeighbourMedianQuery {
  int k = 0;
  Eigen::VectorXd values;          ///< One per sample.
  std::vector<signed char> flags;  ///< One per sample, 0 or 1.
};

/// The answers, one row per sample (0 in the rows not asked for).
struct LEVGP_EXPORT NeighbourConditionals {
  Eigen::MatrixXd mean;   ///< n x m.
  Eigen::VectorXd prior;  ///< B_kk.
  /// c^T (B_NN + w2 I)^-1 c with c = B_{N k}: the variance N_k explains (0 when N_k is empty;
  /// empty unless asked for).
  Eigen::VectorXd explained;
};

/// One round of the flip search asked where the rows of K live
/// (MarginalLikelihood::ScoreBlockMoves): at the binary leverages of the last factorisation (K
/// block diagonal), the change of F = -L + lambda |{g = 0}| when one sample alone moves to the
/// other block, with its other-block predictive conditioned on its neighbours there, for the
/// samples a cheap bound does not rule out (src/kernels/neighbour_conditional.h: MoveGain).
struct LEVGP_EXPORT BlockMoveQuery {
  double lambda = 0.0;  ///< The l1 weight: a sample leaving S pays it, one returning saves it.
  double below = 0.0;   ///< Only gains below this come back.
};

/// The answer: few samples, whatever n is.
struct LEVGP_EXPORT BlockMoves {
  std::vector<int> samples;  ///< In increasing order.
  Eigen::VectorXd gains;     ///< One per sample: the change of F.
  long long screened = 0;    ///< Samples the bound let through (their gain was computed).
  /// One row per sample, its input as given to the kernel (from the ranks, which have them where
  /// the rows live: the flip search's interaction test then needs no inputs in this process).
  Eigen::MatrixXd coordinates;
};

/// The stochastic gradient asked where the rows of K live (MarginalLikelihood's kStochastic
/// gradients on MUMPS): Hutchinson's estimate of the trace terms
/// from `probes` Rademacher probes (src/linalg/probe_signs.h: the signs of (seed, evaluation,
/// probe, sample), the same in every process), the data terms exact from alpha.
struct LEVGP_EXPORT StochasticGradientQuery {
  int probes = 64;  ///< At least 2 (the standard error needs two).
  std::uint64_t seed = 1;
  int evaluation = 0;
  bool leverage = true;  ///< dL/dg, one per sample.
  bool hyper = false;    ///< dL/dlog(theta), one per hyperparameter (the noise last).
};

/// The answer, with the standard error of each entry over the probes.
struct LEVGP_EXPORT StochasticGradient {
  Eigen::VectorXd leverage, leverage_stderr;    ///< n each, when asked.
  Eigen::VectorXd log_hyper, log_hyper_stderr;  ///< NumHyperparameters() each, when asked.
};

}  // namespace levgp

#endif  // LEVGP_LIKELIHOOD_LIKELIHOOD_QUERIES_H_
