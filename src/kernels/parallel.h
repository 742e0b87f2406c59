// Private: the thread count for OpenMP regions (0 in the public Options means the OpenMP default).
#ifndef LEVGP_SRC_KERNELS_PARALLEL_H_
#define LEVGP_SRC_KERNELS_PARALLEL_H_

#include <omp.h>

namespace levgp {
namespace internal {

inline int ThreadCount(int requested) { return requested > 0 ? requested : omp_get_max_threads(); }

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_KERNELS_PARALLEL_H_
