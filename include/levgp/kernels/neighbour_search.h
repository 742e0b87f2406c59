// Which pairs of points a compactly supported kernel couples: the sparsity pattern of K.
#ifndef LEVGP_KERNELS_NEIGHBOUR_SEARCH_H_
#define LEVGP_KERNELS_NEIGHBOUR_SEARCH_H_

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/sparse_matrix.h"

namespace levgp {

/// Lower-triangular pattern (diagonal included, values zero) of all pairs (i >= j) of rows of
/// `points` (n x d) closer than `radius` in Euclidean distance. Built with a k-d tree (nanoflann),
/// O(n log n + nnz); threads = 0 uses the OpenMP default.
LEVGP_EXPORT SparseMatrix NeighbourPattern(const Eigen::MatrixXd& points, double radius,
                                           int threads = 0);

/// Cross pattern (values zero): column q holds, in increasing order, the rows of `points` closer
/// than `radius` to row q of `queries` (both in the same coordinates). points.rows() x
/// queries.rows().
LEVGP_EXPORT SparseMatrix CrossNeighbourPattern(const Eigen::MatrixXd& points,
                                                const Eigen::MatrixXd& queries, double radius,
                                                int threads = 0);

/// A k-d tree over the rows of `points` (copied), built once for many searches: the prediction
/// batches of a large test set each searched the same training inputs anew.
class LEVGP_EXPORT RadiusSearch {
 public:
  explicit RadiusSearch(const Eigen::MatrixXd& points);
  ~RadiusSearch();
  RadiusSearch(RadiusSearch&&) noexcept;
  RadiusSearch& operator=(RadiusSearch&&) noexcept;

  /// CrossNeighbourPattern(points, queries, radius, threads).
  SparseMatrix Cross(const Eigen::MatrixXd& queries, double radius, int threads = 0) const;
  /// Rows [begin, begin + count) of NearestNeighbours(points, k, threads): a block at a time, so
  /// that a caller going through the rows never holds the n x k table (100 ints per sample: 40 GB
  /// at 10^8 samples).
  Eigen::MatrixXi Nearest(int begin, int count, int k, int threads = 0) const;
  /// The min(k, rows()) rows of the tree's points nearest to each row of `queries` (same
  /// coordinates), nearest first, ties by the lower index: queries.rows() x min(k, rows()).
  Eigen::MatrixXi NearestTo(const Eigen::MatrixXd& queries, int k, int threads = 0) const;
  int rows() const;

 private:
  struct Tree;
  std::unique_ptr<Tree> tree_;
};

/// The k nearest other rows of every row of `points` (n x d, Euclidean), nearest first, ties by
/// the lower index: n x min(k, n - 1) row indices. A k-d tree, O(n k log n).
LEVGP_EXPORT Eigen::MatrixXi NearestNeighbours(const Eigen::MatrixXd& points, int k,
                                               int threads = 0);

/// A permutation of the rows of `points` (n x d) that keeps nearby rows together (recursive median
/// splits along the widest coordinate down to `leaf` rows), so that consecutive batches of queries
/// touch few training rows: the prediction batches' gathers then hit the cache.
LEVGP_EXPORT std::vector<int> SpatialOrder(const Eigen::MatrixXd& points, int leaf = 64);

}  // namespace levgp

#endif  // LEVGP_KERNELS_NEIGHBOUR_SEARCH_H_
