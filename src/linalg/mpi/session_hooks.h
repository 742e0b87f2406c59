// What mpi_session.cc (built with or without MPI) needs of the MPI room, without MPI types.
#ifndef LEVGP_SRC_LINALG_MPI_SESSION_HOOKS_H_
#define LEVGP_SRC_LINALG_MPI_SESSION_HOOKS_H_

namespace levgp {
namespace internal {

/// Initialises MPI if needed and levgp's communicator; true when MPI was initialised here.
bool MpiStart(int* argc, char*** argv, int* rank, int* size);
/// Ranks > 0: runs the steps rank 0 broadcasts until it stops them.
bool MpiServeWorkers();
/// Rank 0 stops the workers; every rank frees levgp's communicator, and finalises MPI if asked.
void MpiStop(bool finalize);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MPI_SESSION_HOOKS_H_
