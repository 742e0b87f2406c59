#include "likelihood/probe_colourings.h"

#include "levgp/kernels/neighbour_search.h"

namespace levgp {
namespace internal {

const DistanceColouring& ProbeColourings::Here(const Eigen::MatrixXd& inputs, const Kernel& kernel,
                                               double distance, int threads) {
  if (!here_ || here_distance_ != distance) {
    here_ = std::make_unique<DistanceColouring>(
        ColourByDistance(ScaledInputs(inputs, kernel), distance, threads));
    here_distance_ = distance;
  }
  return *here_;
}

bool ProbeColourings::OnRanks(DistributedFactorization* ranks, const Kernel& kernel,
                              double distance, std::uint64_t seed, std::string* error) {
  const long long analyses = ranks->stats().analyses;
  if (rank_colours_ > 0 && rank_distance_ == distance && rank_analyses_ == analyses &&
      rank_scales_ == kernel.input_scales())
    return true;
  rank_colours_ = 0;
  int colours = 0;
  if (!ranks->ColourRows(distance, seed, &colours, error)) return false;
  rank_colours_ = colours;
  rank_distance_ = distance;
  rank_analyses_ = analyses;
  rank_scales_ = kernel.input_scales();
  return true;
}

}  // namespace internal
}  // namespace levgp
