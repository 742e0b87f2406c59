// The passes over the rows in a build without MPI: there are no ranks, and each refuses (its
// callers ask only a DistributedFactorization, of which such a build has none).
#ifndef LEVGP_HAVE_MUMPS
#include "likelihood/rank_passes/rank_passes.h"

namespace levgp {
namespace internal {
namespace {

bool WithoutRanks(std::string* error) {
  if (error) *error = "levgp was built without MPI: there are no ranks to ask";
  return false;
}

}  // namespace

bool ConditionOnRanks(const DistributedFactorization&, const Kernel&, const NeighbourQuery&,
                      NeighbourConditionals*, std::string* error) {
  return WithoutRanks(error);
}

bool NeighbourMediansOnRanks(const DistributedFactorization&, const NeighbourMedianQuery&,
                             Eigen::VectorXd*, std::string* error) {
  return WithoutRanks(error);
}

bool ScoreBlockMovesOnRanks(const DistributedFactorization&, const BlockMoveQuery&, BlockMoves*,
                            std::string* error) {
  return WithoutRanks(error);
}

bool StochasticGradientOnRanks(const DistributedFactorization&, const StochasticGradientQuery&,
                               StochasticGradient*, std::string* error) {
  return WithoutRanks(error);
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_HAVE_MUMPS
