// The MPI process group that the MUMPS solver (mumps_cholesky.h) runs on. This header shows no MPI
// type: src/linalg/mpi_session.cc, mumps_cholesky.cc and spatial_cut.cc are the only files that
// include mpi.h, and in a build without MUMPS it is a one-process stub.
//
// The model is "rank 0 drives, the other ranks follow": rank 0 runs the program (reads the data,
// builds K, runs the optimisers, writes every output); ranks > 0 run ServeWorkers(), which takes
// part in each collective MUMPS step rank 0 starts and returns when rank 0's session ends. A
// program that works on one process therefore needs three lines to run under mpirun:
//
//   levgp::MpiSession mpi(&argc, &argv);
//   if (!mpi.is_root()) return mpi.ServeWorkers() ? 0 : 1;
//   ... the single-process program, with LikelihoodOptions::solver = SolverType::kMumps ...
#ifndef LEVGP_LINALG_MPI_SESSION_H_
#define LEVGP_LINALG_MPI_SESSION_H_

#include "levgp/export.h"

namespace levgp {

/// Whether this build of levgp has the MUMPS solver (CMake option LEVGP_WITH_MPI, with MPI and
/// MUMPS found).
LEVGP_EXPORT bool HasMumps();

/// Whether this process was started by an MPI launcher (mpirun, mpiexec, srun), from its
/// environment; a process that was not can still use MUMPS, as a group of one.
LEVGP_EXPORT bool LaunchedByMpi();

/// Initialises MPI (when launched by an MPI launcher and not yet initialised) and, on rank 0, tells
/// the workers to stop when destroyed. At most one per process, created before and destroyed after
/// every MumpsCholesky; a program that never creates one still gets MPI initialised (as a group of
/// one) by its first MumpsCholesky, and finalised at exit.
class LEVGP_EXPORT MpiSession {
 public:
  MpiSession(int* argc, char*** argv);
  ~MpiSession();
  MpiSession(const MpiSession&) = delete;
  MpiSession& operator=(const MpiSession&) = delete;

  int rank() const { return rank_; }
  int size() const { return size_; }
  bool is_root() const { return rank_ == 0; }
  /// Ranks > 0: follows rank 0's MUMPS steps until rank 0's session ends; false (with a message
  /// on stderr) when a step fails on this rank. Returns true at once on rank 0.
  bool ServeWorkers();

 private:
  int rank_ = 0;
  int size_ = 1;
  bool initialized_here_ = false;
};

}  // namespace levgp

#endif  // LEVGP_LINALG_MPI_SESSION_H_
