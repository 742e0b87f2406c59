// The full-scale model's local predictive of one sample from its taper neighbours in one block
// (RobustStart's predictive from the inliers). Conditioning on the neighbours alone never gives
// less than the exact predictive variance, and costs one small dense solve instead of solves with
// the factor.
#ifndef LEVGP_SRC_OPTIM_LOCAL_PREDICTIVE_H_
#define LEVGP_SRC_OPTIM_LOCAL_PREDICTIVE_H_

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/kernels/kernel_matrix.h"
#include "levgp/linalg/factorization.h"

namespace levgp {
namespace internal {

struct LocalPredictive {
  double prior = 0.0;           ///< B_kk.
  std::vector<int> neighbours;  ///< j != k in the pattern of B with in_block(j), in column order.
  std::vector<double> cross;    ///< B_kj of those.
  double explained = 0.0;       ///< c^T (B_NN + w2 I)^-1 c.
};

/// From the kernel matrix itself (the full-scale model's approximated B, whose sparse part stores
/// only the tapered residual); `pattern` gives the neighbours. The sparse path's own B is
/// MarginalLikelihood::ConditionOnNeighbours.
template <typename InBlock>
LocalPredictive LocalPredictiveWith(const SparseMatrix& pattern, const KernelMatrix& matrix,
                                    double noise, int k, const InBlock& in_block) {
  LocalPredictive result;
  result.prior = matrix.BaseEntry(k, k);
  for (SparseMatrix::InnerIterator it(pattern, k); it; ++it) {
    const int j = static_cast<int>(it.row());
    if (j != k && in_block(j)) {
      result.neighbours.push_back(j);
      result.cross.push_back(matrix.BaseEntry(k, j));
    }
  }
  const int s = static_cast<int>(result.neighbours.size());
  if (s == 0) return result;
  Eigen::MatrixXd local;
  matrix.BaseBlock(result.neighbours, &local);
  local.diagonal().array() += noise;
  const Eigen::Map<const Eigen::VectorXd> c(result.cross.data(), s);
  result.explained = c.dot(Eigen::LLT<Eigen::MatrixXd>(local).solve(c));
  return result;
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_OPTIM_LOCAL_PREDICTIVE_H_
