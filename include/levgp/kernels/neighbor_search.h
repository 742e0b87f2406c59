// The old spelling of neighbour_search.h, kept for one release (docs/api.md, issue 34): include
// "levgp/kernels/neighbour_search.h" and call NeighbourPattern / CrossNeighbourPattern instead.
#ifndef LEVGP_KERNELS_NEIGHBOR_SEARCH_H_
#define LEVGP_KERNELS_NEIGHBOR_SEARCH_H_

#include "levgp/kernels/neighbour_search.h"

namespace levgp {

/// Deprecated spelling of NeighbourPattern.
[[deprecated("use NeighbourPattern")]] inline SparseMatrix NeighborPattern(
    const Eigen::MatrixXd& points, double radius, int threads = 0) {
  return NeighbourPattern(points, radius, threads);
}

/// Deprecated spelling of CrossNeighbourPattern.
[[deprecated("use CrossNeighbourPattern")]] inline SparseMatrix CrossNeighborPattern(
    const Eigen::MatrixXd& points, const Eigen::MatrixXd& queries, double radius, int threads = 0) {
  return CrossNeighbourPattern(points, queries, radius, threads);
}

}  // namespace levgp

#endif  // LEVGP_KERNELS_NEIGHBOR_SEARCH_H_
