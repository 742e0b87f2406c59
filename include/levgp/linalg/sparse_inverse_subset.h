// Selected inversion: the entries of K^-1 on the pattern of the Cholesky factor, by the Takahashi
// recurrences (Takahashi, Fagan & Chin 1973), which need only the factor.
#ifndef LEVGP_LINALG_SPARSE_INVERSE_SUBSET_H_
#define LEVGP_LINALG_SPARSE_INVERSE_SUBSET_H_

#include <Eigen/Core>

#include "levgp/export.h"
#include "levgp/linalg/factorization.h"

namespace levgp {

/// Given K = L D L^T with L unit lower triangular (CSC, diagonal stored first in each column, and
/// the pattern of L closed under the elimination tree as every Cholesky factor is) and D > 0,
/// returns Z = K^-1 on the pattern of L (lower triangle, same index arrays as L).
///   Z_jj = 1/D_j - sum_{k>j} L_kj Z_kj,   Z_ij = - sum_{k>j} L_kj Z_ik  (i > j, i, k in pattern of
///   col j)
LEVGP_EXPORT SparseMatrix TakahashiInverseSubset(const SparseMatrix& unit_lower,
                                                 const Eigen::VectorXd& diagonal);

}  // namespace levgp

#endif  // LEVGP_LINALG_SPARSE_INVERSE_SUBSET_H_
