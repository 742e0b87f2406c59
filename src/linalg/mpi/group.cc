#include "linalg/mpi/group.h"

#include <time.h>

#include <algorithm>

#include "linalg/mpi/protocol.h"
#include "linalg/mpi/session_hooks.h"

namespace levgp {
namespace internal {

Group& TheGroup() {
  static Group group;
  return group;
}

void FinalizeAtExit() {
  int finalized = 0;
  MPI_Finalized(&finalized);
  if (!finalized) MPI_Finalize();
}

// MPI is called from the main thread only (OpenMP regions never call it): MPI_THREAD_FUNNELED.
bool EnsureMpi(int* argc, char*** argv) {
  int initialized = 0;
  MPI_Initialized(&initialized);
  bool here = false;
  if (!initialized) {
    int provided = 0;
    MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
    here = true;
  }
  Group& group = TheGroup();
  if (group.comm == MPI_COMM_NULL) {
    MPI_Comm_dup(MPI_COMM_WORLD, &group.comm);
    MPI_Comm_rank(group.comm, &group.rank);
    MPI_Comm_size(group.comm, &group.size);
  }
  return here;
}

// Ranks > 0 may wait through the whole of rank 0's own work (assembly, gradients, the optimisers),
// so they poll with short sleeps instead of MPI's busy wait, which would take a core from rank 0's
// threads.
void BroadcastHeader(int header[3]) {
  Group& group = TheGroup();
  MPI_Request request;
  MPI_Ibcast(header, 3, MPI_INT, 0, group.comm, &request);
  if (group.rank == 0) {
    MPI_Wait(&request, MPI_STATUS_IGNORE);
    return;
  }
  int done = 0;
  const timespec pause{0, 200000};  // 0.2 ms: negligible against any factorisation
  while (true) {
    MPI_Test(&request, &done, MPI_STATUS_IGNORE);
    if (done) return;
    nanosleep(&pause, nullptr);
  }
}

int RowBegin(int n, int r) {
  return static_cast<int>(static_cast<long long>(n) * r / TheGroup().size);
}

int RowOwner(int n, int i) {
  const int size = TheGroup().size;
  int r = static_cast<int>((static_cast<long long>(i) + 1) * size / std::max(n, 1));
  r = std::min(std::max(r, 0), size - 1);
  while (r > 0 && RowBegin(n, r) > i) --r;
  while (r + 1 < size && RowBegin(n, r + 1) <= i) ++r;
  return r;
}

void RowBlocks(int n, int width, std::vector<int>* counts, std::vector<int>* offsets) {
  const int size = TheGroup().size;
  counts->resize(size);
  offsets->resize(size);
  for (int r = 0; r < size; ++r) {
    (*offsets)[r] = RowBegin(n, r) * width;
    (*counts)[r] = (RowBegin(n, r + 1) - RowBegin(n, r)) * width;
  }
}

MPI_Comm GroupComm() {
  EnsureMpi(nullptr, nullptr);
  return TheGroup().comm;
}

void AnnounceRankTask(int code) {
  EnsureMpi(nullptr, nullptr);
  if (TheGroup().rank != 0 || TheGroup().size == 1) return;
  int header[3] = {kRankTask, code, 0};
  BroadcastHeader(header);
}

bool MpiStart(int* argc, char*** argv, int* rank, int* size) {
  const bool here = EnsureMpi(argc, argv);
  *rank = TheGroup().rank;
  *size = TheGroup().size;
  return here;
}

void MpiStop(bool finalize) {
  Group& group = TheGroup();
  if (group.comm != MPI_COMM_NULL) {
    if (group.rank == 0 && group.size > 1) {
      int header[3] = {kStop, 0, 0};
      BroadcastHeader(header);
    }
    MPI_Comm_free(&group.comm);
    group.comm = MPI_COMM_NULL;
  }
  if (finalize) FinalizeAtExit();
}

}  // namespace internal
}  // namespace levgp
