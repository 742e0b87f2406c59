// Passes over the rows of K where they live (RankRows), registered by code so that a layer above
// linalg can define them (src/likelihood/rank_passes/): rank 0 calls
// DistributedFactorization::RunRowPass(code, ...) and runs its part; every other rank, inside
// MpiServeWorkers, runs the worker part registered under the same code. A pass is one file: its
// worker part (which receives rank 0's query by the collectives it makes itself), its rank-0 part,
// and a static registration. Only built with MUMPS.
#ifndef LEVGP_SRC_LINALG_MPI_ROW_PASS_H_
#define LEVGP_SRC_LINALG_MPI_ROW_PASS_H_

namespace levgp {
namespace internal {

class RankRows;

/// A worker's part of a pass: the same collective calls as rank 0's part, in the same order.
using RowPassWorker = void (*)(RankRows& rows);

/// Registers `worker` under `code` (1 or more, unique) on every process; called from a static
/// initialiser of the file that defines the pass, so that every rank of one program has it.
/// Returns true (for that initialiser).
bool RegisterRowPass(int code, RowPassWorker worker);
/// A worker: runs the pass registered under `code` on its rows; false when none is.
bool RunRowPassWorker(int code, RankRows& rows);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MPI_ROW_PASS_H_
