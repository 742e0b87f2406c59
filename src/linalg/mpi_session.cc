#include "levgp/linalg/mpi_session.h"

#include <cstdlib>
#include <initializer_list>

#include "levgp/linalg/rank_tasks.h"

#ifdef LEVGP_HAVE_MUMPS
#include "linalg/mpi/session_hooks.h"
#endif

namespace levgp {
namespace {
// Rank 0 of a live session of more than one rank: its workers serve rank tasks.
bool g_root_of_group = false;
}  // namespace

bool RankTasksReachOtherRanks() { return g_root_of_group; }

bool HasMumps() {
#ifdef LEVGP_HAVE_MUMPS
  return true;
#else
  return false;
#endif
}

bool LaunchedByMpi() {
  // Open MPI, the PMIx and PMI launchers (MPICH's hydra, Slurm's srun).
  for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"}) {
    if (std::getenv(name) != nullptr) return true;
  }
  return false;
}

MpiSession::MpiSession(int* argc, char*** argv) {
#ifdef LEVGP_HAVE_MUMPS
  // Without a launcher MPI waits for the first MumpsCholesky: a single-process run that never
  // asks for MUMPS pays nothing for MPI.
  if (LaunchedByMpi()) initialized_here_ = internal::MpiStart(argc, argv, &rank_, &size_);
  g_root_of_group = rank_ == 0 && size_ > 1;
#else
  (void)argc;
  (void)argv;
#endif
}

MpiSession::~MpiSession() {
  g_root_of_group = false;
#ifdef LEVGP_HAVE_MUMPS
  if (LaunchedByMpi()) internal::MpiStop(initialized_here_);
#endif
}

bool MpiSession::ServeWorkers() {
#ifdef LEVGP_HAVE_MUMPS
  if (rank_ != 0) return internal::MpiServeWorkers();
#endif
  return true;
}

}  // namespace levgp
