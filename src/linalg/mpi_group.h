// levgp's MPI communicator for the files beside mumps_cholesky.cc that call MPI themselves
// (rank_tasks.cc). Only built with MUMPS.
#ifndef LEVGP_SRC_LINALG_MPI_GROUP_H_
#define LEVGP_SRC_LINALG_MPI_GROUP_H_

#include <mpi.h>

namespace levgp {
namespace internal {

/// levgp's communicator, MPI initialised first if needed (a group of one without a launcher).
MPI_Comm GroupComm();
/// Rank 0: tells the workers in ServeWorkers to run the rank task `code` (rank_tasks.h).
void AnnounceRankTask(int code);
/// A worker: runs the rank task `code`; false when none is registered under it.
bool RunRankTask(int code);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MPI_GROUP_H_
