// Private: the thread count for OpenMP regions (0 in the public Options means the OpenMP default).
#ifndef LEVGP_SRC_KERNELS_PARALLEL_H_
#define LEVGP_SRC_KERNELS_PARALLEL_H_

#include <omp.h>

namespace levgp {
namespace internal {

/// Threads for a region of about `work` elementary operations: one when the region is too small to
/// pay for waking a team (on a loaded machine a spinning team costs far more than the work itself).
inline int ThreadCount(int requested, double work = 1e300) {
  constexpr double kMinimumWork = 2e5;
  if (work < kMinimumWork) return 1;
  return requested > 0 ? requested : omp_get_max_threads();
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_KERNELS_PARALLEL_H_
