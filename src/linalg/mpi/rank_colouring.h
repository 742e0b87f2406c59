// The probes' colouring (likelihood/probed_diagonal.h) computed on the MUMPS ranks, each rank its
// own rows, so that no process colours (or holds) all the points. Collective over an MPI
// communicator; only MumpsInstance::ColourRows (mumps/mumps_probing.cc) uses it.
#ifndef LEVGP_SRC_LINALG_MPI_RANK_COLOURING_H_
#define LEVGP_SRC_LINALG_MPI_RANK_COLOURING_H_

#include <mpi.h>

#include <vector>

#include "levgp/kernels/kernel.h"
#include "linalg/mpi/spatial_cut.h"

namespace levgp {
namespace internal {

/// Collective: a colour for each of `own`'s points (this rank's rows, in increasing id order) such
/// that no two points of any ranks closer than `distance` in the kernel's scaled coordinates
/// share one; *colours is the number of colours over all ranks. The points near another rank's
/// (within `distance`) are coloured first, by Jones and Plassmann's rounds (a point takes the
/// smallest free colour once every uncoloured neighbour has a lower priority, a hash of its id);
/// the others then greedily in Morton order over the global bounding box, as ColourByDistance
/// colours all points on one process. On one rank the two colourings are the same.
std::vector<int> ColourAcrossRanks(MPI_Comm comm, const Kernel& kernel, int dims,
                                   const RankPoints& own, double distance, int* colours);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MPI_RANK_COLOURING_H_
