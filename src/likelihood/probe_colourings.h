// The colourings of the probed diagonal (likelihood/probed_diagonal.h) that a MarginalLikelihood
// keeps between evaluations: the one made here depends on the points and the support only, so one
// per probe distance a fit visits; the one the MUMPS ranks make of their own rows
// (DistributedFactorization::ColourRows) lasts until their next analysis, and is made again for a
// new distance or new input scales.
#ifndef LEVGP_SRC_LIKELIHOOD_PROBE_COLOURINGS_H_
#define LEVGP_SRC_LIKELIHOOD_PROBE_COLOURINGS_H_

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/probed_diagonal.h"
#include "levgp/linalg/distributed_factorization.h"

namespace levgp {
namespace internal {

class ProbeColourings {
 public:
  /// The colouring of `inputs` in `kernel`'s scaled coordinates at `distance`.
  const DistanceColouring& Here(const Eigen::MatrixXd& inputs, const Kernel& kernel,
                                double distance, int threads);
  /// Has the ranks colour their rows at `distance` (with the signs of `seed`) unless they hold
  /// that colouring already. False with *error when they cannot.
  bool OnRanks(DistributedFactorization* ranks, const Kernel& kernel, double distance,
               std::uint64_t seed, std::string* error);

 private:
  std::unique_ptr<DistanceColouring> here_;
  double here_distance_ = 0.0;
  int rank_colours_ = 0;  // 0: the ranks hold no colouring
  double rank_distance_ = 0.0;
  long long rank_analyses_ = -1;
  std::vector<double> rank_scales_;
};

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LIKELIHOOD_PROBE_COLOURINGS_H_
