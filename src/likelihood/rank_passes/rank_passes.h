// The likelihood's passes over the rows of K where they live (MUMPS's ranks: RankRows,
// linalg/mpi/rank_rows.h), each answering on the ranks what MarginalLikelihood answers here on the
// other paths, so that only per-sample answers travel and B never comes to one process. One file
// per pass: its worker part, registered under its code (linalg/mpi/row_pass.h), and the rank-0
// function below, which checks the query and runs the pass through
// DistributedFactorization::RunRowPass. A new pass is a code here, a declaration, its file, its
// refusal in without_mpi.cc (a build without MPI has no ranks), and its caller.
#ifndef LEVGP_SRC_LIKELIHOOD_RANK_PASSES_RANK_PASSES_H_
#define LEVGP_SRC_LIKELIHOOD_RANK_PASSES_RANK_PASSES_H_

#include <Eigen/Core>
#include <string>

#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/likelihood_queries.h"
#include "levgp/linalg/distributed_factorization.h"

namespace levgp {
namespace internal {

/// The passes' codes (RegisterRowPass), one per file.
enum RowPassCode : int {
  kConditionalsPass = 1,    // neighbour_conditionals.cc
  kNeighbourMediansPass,    // neighbour_medians.cc
  kBlockMovesPass,          // block_moves.cc
  kStochasticGradientPass,  // stochastic_gradient.cc
};

/// NeighbourQuery under `kernel` (k(x_i, x_j), noise w2): every rank conditions its own rows on
/// their neighbours (ConditionRow, as MarginalLikelihood's one-process loop does), from the
/// blocks, targets and weights rank 0 sends for its points; only n x (m + 2) numbers return.
bool ConditionOnRanks(const DistributedFactorization& ranks, const Kernel& kernel,
                      const NeighbourQuery& query, NeighbourConditionals* result,
                      std::string* error);
/// NeighbourMedianQuery: every rank finds its own points' nearest exactly, asking only the ranks
/// whose points could be nearer; n numbers return.
bool NeighbourMediansOnRanks(const DistributedFactorization& ranks,
                             const NeighbourMedianQuery& query, Eigen::VectorXd* medians,
                             std::string* error);
/// One round of the flip search from the outputs, alpha and diag(K^-1) the ranks hold (after
/// SolveSharedOutputs and ShareInverseDiagonal or ProbeDiagonalOnRows): every rank scores its own
/// rows (ScoreMoveRow, as the one-process loop does); the few samples below query.below return.
bool ScoreBlockMovesOnRanks(const DistributedFactorization& ranks, const BlockMoveQuery& query,
                            BlockMoves* result, std::string* error);
/// The stochastic gradient of L at the last FactorizeKernel and SolveSharedOutputs: each rank
/// builds its points' rows of the probes, U = K^-1 Z stays on the ranks, and each rank sums its
/// own rows' entries; only the n leverage entries and their errors return.
bool StochasticGradientOnRanks(const DistributedFactorization& ranks,
                               const StochasticGradientQuery& query, StochasticGradient* result,
                               std::string* error);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LIKELIHOOD_RANK_PASSES_RANK_PASSES_H_
