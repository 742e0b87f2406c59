// The MUMPS path's partition of the samples, computed on the ranks: no rank needs all the points
// to find its block or its halo (issue 14). Collective calls over an MPI communicator; only
// RankRows::Distribute (rank_rows.cc) uses them.
#ifndef LEVGP_SRC_LINALG_MPI_SPATIAL_CUT_H_
#define LEVGP_SRC_LINALG_MPI_SPATIAL_CUT_H_

#include <mpi.h>

#include <Eigen/Core>
#include <vector>

#include "levgp/kernels/kernel.h"

namespace levgp {
namespace internal {

/// Queries per radius search on the ranks: the pairs of one chunk, not of all points, are held at
/// once.
constexpr int kSearchChunk = 16384;

/// Points held by one rank: their sample ids and their coordinates (row-major, dims per point),
/// and optionally values that travel with them through CutSpace (row-major, width per point: the
/// outputs of samples read on the ranks).
struct RankPoints {
  std::vector<int> ids;
  std::vector<double> coordinates;
  std::vector<double> values;
  int width = 0;
  int size() const { return static_cast<int>(ids.size()); }
};

/// Collective: moves the points between the ranks of `comm` until each holds one spatially
/// coherent block, by recursive coordinate bisection in the kernel's scaled coordinates (the
/// group's widest axis, split at the weighted quantile of 256 sampled keys per rank, ties broken
/// by sample id) so that every rank ends with about n / ranks points whatever it started with.
/// Each rank's points come back in increasing id order.
void CutSpace(MPI_Comm comm, const Kernel& kernel, int dims, RankPoints* points);

/// Collective: the halo of this rank's block `own`: every point of another rank closer than
/// `radius` to one of `own` in the kernel's scaled coordinates (NeighbourPattern's test; at the
/// support radius the rows' neighbour lists are K's), in increasing id order. Candidates are the
/// points inside the other ranks' bounding boxes widened by a little more than the radius; the
/// receiver keeps those within reach. *offered (when asked): for each of `own`'s points, the
/// ranks it was offered to, a superset of the ranks whose halo holds it.
RankPoints FindHalo(MPI_Comm comm, const Kernel& kernel, int dims, const RankPoints& own,
                    double radius, std::vector<std::vector<int>>* offered = nullptr);

/// The points in the kernel's scaled coordinates, one row each, computed as FindNeighbours does
/// (ScaledInputs), so that every distance test on the ranks sees the same numbers.
Eigen::MatrixXd ScaledPoints(const RankPoints& points, int dims, const Kernel& kernel);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MPI_SPATIAL_CUT_H_
