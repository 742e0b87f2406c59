// The protocol of "rank 0 drives, the other ranks follow" (mpi_session.h). Each collective step
// starts with a header {step, instance, argument} that rank 0 broadcasts (BroadcastHeader); ranks
// > 0 wait for it in MpiServeWorkers (serve_workers.cc) and then run the same step body as rank 0
// on their copy of the MUMPS instance. The bodies hold every other collective call, in the same
// order on every rank, so the ranks can never disagree on what comes next.
//
// A pass over the rows of K (row_pass.h, such as the likelihood's in src/likelihood/rank_passes/)
// needs no step of its own: it travels as kRowPass with its code as the argument.
#ifndef LEVGP_SRC_LINALG_MPI_PROTOCOL_H_
#define LEVGP_SRC_LINALG_MPI_PROTOCOL_H_

namespace levgp {
namespace internal {

enum Step : int {
  kCreate = 1,  // instance: the ordering code (mumps_instance.h)
  kDestroy,
  kAnalyse,
  kFactorize,  // argument: ICNTL(14)
  kSolve,
  kInverse,
  kProbeSetup,
  kProbeBlock,       // argument: the first colour
  kAnalyseKernel,    // argument: the RankSamples handle, or 0
  kFactorizeKernel,  // argument: ICNTL(14)
  kGatherPattern,
  kShareOutputs,  // argument: 1 for the outputs read on the ranks
  kSolveShared,
  kGatherSolution,
  kShareDiagonal,
  kColourRows,
  kGatherColours,
  kRowPass,   // argument: the pass's code (row_pass.h)
  kRankTask,  // instance: the task's code (rank_tasks.h)
  kStop
};

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MPI_PROTOCOL_H_
