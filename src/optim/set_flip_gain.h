// Exact change of the log marginal likelihood when a set of samples changes block at binary
// leverages (private to the binary search).
//
// At binary g the leveraged kernel matrix is block diagonal: the inliers S (g = 1) and the flagged
// samples O (g = 0) are two independent GPs with one base kernel B. Inverting the labels of every
// member of a set T (members may lie in either block) leaves the rest R = complement of T and its
// matrix K_RR unchanged, so with L = log p(y_R) + log p(y_T | y_R):
//   dL = log p_new(y_T | y_R) - log p_old(y_T | y_R).
// The old conditional is the block leave-T-out predictive (Rasmussen & Williams, Sec. 5.4.2):
//   C = ((K^-1)_TT)^-1,  y_T - mean = C alpha_T.
// The new one is an ordinary GP predictive from R with the new labels: cross-covariances c (the
// base kernel between T and the samples of R in T's new block), covariance K_TT + noise (the labels
// inside T keep their relations, so K_TT is unchanged), and K_RR^-1 the downdate
// (K^-1)_RR - (K^-1)_RT C (K^-1)_TR. With c padded by zeros on T (c^) and u = K^-1 c^, v = u_T:
//   mean = c^T alpha - v^T C alpha_T,   covariance = K_TT - (c^T u - v^T C v).
// For a set inside one block v = 0 and this is log p(y_T | other block) - log p(y_T | own \ T).
// Several outputs (columns of y) add up.
#ifndef LEVGP_OPTIM_SET_FLIP_GAIN_H_
#define LEVGP_OPTIM_SET_FLIP_GAIN_H_

#include <Eigen/Core>
#include <vector>

#include "levgp/likelihood/marginal_likelihood.h"

namespace levgp {
namespace internal {

/// The exact dL (and dF) of inverting the labels of sets of samples, all from one factorisation.
class SetFlipGain {
 public:
  /// `likelihood` must have just been evaluated at the binary `leverage` (values rounded at 0.5).
  /// Dense path: forms K^-1 (one n^3 inverse) and the products K^-1 c for every sample's masked
  /// base column, restricted by the block structure (2 n_S n_O n flops), so that every set then
  /// costs O(|T|^2 n + |T|^3). Sparse path: nothing here; a call with many sets (2 sum |T| > n)
  /// forms the same products by n solves (if 2 n_S n_O doubles fit in 256 MiB) and reads (K^-1)_TT
  /// from the sparse inverse subset, otherwise every set costs 2 |T| solves (no n x n matrix).
  SetFlipGain(const MarginalLikelihood& likelihood, const Eigen::VectorXd& leverage);

  /// dL for inverting the labels of each set (distinct indices in [0, n)). A set whose
  /// conditional covariance is not positive definite in floating point gets -infinity.
  Eigen::VectorXd LogLikelihoodChanges(const std::vector<std::vector<int>>& sets) const;

  /// dF = -dL + lambda (#members leaving S - #members joining S), F = -L + lambda #{g = 0}.
  Eigen::VectorXd ObjectiveChanges(const std::vector<std::vector<int>>& sets, double lambda) const;

 private:
  double Change(const std::vector<int>& set) const;
  void SparseChanges(const std::vector<std::vector<int>>& sets, Eigen::VectorXd* changes) const;
  double BaseEntry(int i, int j) const;
  // (K^-1)_ij; NaN on the sparse path when (i, j) is outside K's pattern.
  double InverseEntry(int i, int j) const;
  // Fills base_os_, base_so_, w_s_, w_o_ (and the inverse subset on the sparse path).
  void PrepareCompact() const;

  const MarginalLikelihood& likelihood_;
  std::vector<char> in_s_;      // label per sample (1: inlier block S)
  std::vector<int> position_;   // index of a sample within its own block's list
  std::vector<int> s_, o_;      // the members of S and O
  Eigen::MatrixXd other_mean_;  // n x m: (c^T alpha) for each sample's full masked column
  Eigen::MatrixXd inverse_;     // K^-1, dense path only
  // The compact products (always on the dense path; on the sparse path for calls with many sets).
  mutable bool compact_ = false;
  mutable bool stopped_ = false;  // A pass saw the likelihood's stop request: every change is -inf.
  mutable Eigen::MatrixXd base_os_;  // B restricted to rows O, columns S (masked columns of S)
  mutable Eigen::MatrixXd base_so_;  // B restricted to rows S, columns O
  mutable Eigen::MatrixXd w_s_;      // (K^-1)_OO base_os_: K^-1 c for the samples of S, on O
  mutable Eigen::MatrixXd w_o_;      // (K^-1)_SS base_so_: K^-1 c for the samples of O, on S
  // Sparse path only: the full symmetric base matrix and K^-1 on the lower pattern of K.
  SparseMatrix base_full_;
  mutable SparseMatrix inverse_subset_;
};

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_OPTIM_SET_FLIP_GAIN_H_
