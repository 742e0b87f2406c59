// Which pairs of points a compactly supported kernel couples: the sparsity pattern of K.
#ifndef LEVGP_KERNELS_NEIGHBOR_SEARCH_H_
#define LEVGP_KERNELS_NEIGHBOR_SEARCH_H_

#include "levgp/export.h"

#include <Eigen/Core>

#include "levgp/kernels/sparse_matrix.h"

namespace levgp {

/// Lower-triangular pattern (diagonal included, values zero) of all pairs (i >= j) of rows of
/// `points` (n x d) closer than `radius` in Euclidean distance. Built with a k-d tree (nanoflann),
/// O(n log n + nnz); threads = 0 uses the OpenMP default.
LEVGP_EXPORT SparseMatrix NeighborPattern(const Eigen::MatrixXd& points, double radius,
                                          int threads = 0);

/// Cross pattern (values zero): column q holds, in increasing order, the rows of `points` closer than
/// `radius` to row q of `queries` (both in the same coordinates). points.rows() x queries.rows().
LEVGP_EXPORT SparseMatrix CrossNeighborPattern(const Eigen::MatrixXd& points,
                                               const Eigen::MatrixXd& queries, double radius,
                                               int threads = 0);

/// The k nearest other rows of every row of `points` (n x d, Euclidean), nearest first, ties by
/// the lower index: n x min(k, n - 1) row indices. A k-d tree, O(n k log n).
LEVGP_EXPORT Eigen::MatrixXi NearestNeighbours(const Eigen::MatrixXd& points, int k,
                                               int threads = 0);

}  // namespace levgp

#endif  // LEVGP_KERNELS_NEIGHBOR_SEARCH_H_
