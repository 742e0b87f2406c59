// levgp's MPI group: the communicator, the step headers rank 0 broadcasts (protocol.h), and the
// cut of n rows into one contiguous block per rank. Only built with MUMPS.
#ifndef LEVGP_SRC_LINALG_MPI_GROUP_H_
#define LEVGP_SRC_LINALG_MPI_GROUP_H_

#include <mpi.h>

#include <vector>

#include "linalg/mpi/exchange.h"

namespace levgp {
namespace internal {

/// The process-wide MPI state: levgp's own communicator, so that its broadcasts never match a
/// collective call of the user's program on MPI_COMM_WORLD.
struct Group {
  MPI_Comm comm = MPI_COMM_NULL;
  int rank = 0;
  int size = 1;
  int next_instance = 1;
};

Group& TheGroup();
/// Initialises MPI (a group of one when no launcher started the process) and levgp's
/// communicator; true when MPI was initialised here.
bool EnsureMpi(int* argc, char*** argv);
/// MPI_Finalize unless done already (registered with atexit where MPI was initialised).
void FinalizeAtExit();
/// Rank 0 sends `header` (protocol.h) to every rank; ranks > 0 wait for it.
void BroadcastHeader(int header[3]);

/// levgp's communicator, MPI initialised first if needed (a group of one without a launcher).
MPI_Comm GroupComm();
/// Rank 0: tells the workers in ServeWorkers to run the rank task `code` (rank_tasks.h).
void AnnounceRankTask(int code);
/// A worker: runs the rank task `code`; false when none is registered under it.
bool RunRankTask(int code);

/// Rank r's block of rows, [RowBegin(n, r), RowBegin(n, r + 1)): contiguous, as even as possible.
int RowBegin(int n, int r);
/// The rank whose block holds row i.
int RowOwner(int n, int i);
/// The counts and first slots of the ranks' row blocks (RowBegin) in a buffer of `width` values
/// per row, as the scatters and gathers by row block take them.
void RowBlocks(int n, int width, std::vector<int>* counts, std::vector<int>* offsets);

/// ExchangeItems over levgp's communicator.
template <typename T>
std::vector<T> SendToRanks(const std::vector<int>& destination, const std::vector<T>& items,
                           int width, std::vector<int>* from = nullptr) {
  return ExchangeItems(TheGroup().comm, destination, items, width, from);
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MPI_GROUP_H_
