// Private: the thread count for OpenMP regions (0 in the public Options means the OpenMP default).
#ifndef LEVGP_SRC_KERNELS_PARALLEL_H_
#define LEVGP_SRC_KERNELS_PARALLEL_H_

#include <omp.h>

#include <atomic>
#include <functional>
#include <utility>

namespace levgp {
namespace internal {

/// Threads for a region of about `work` elementary operations: one when the region is too small to
/// pay for waking a team (on a loaded machine a spinning team costs far more than the work itself).
inline int ThreadCount(int requested, double work = 1e300) {
  constexpr double kMinimumWork = 2e5;
  if (work < kMinimumWork) return 1;
  return requested > 0 ? requested : omp_get_max_threads();
}

/// The answer of a stop callback (LikelihoodOptions::should_stop and its kin): false when none is
/// set, and a callback that throws asks to stop (the rule of every optimiser and pass).
inline bool AsksToStop(const std::function<bool()>& should_stop) {
  if (!should_stop) return false;
  try {
    return should_stop();
  } catch (...) {
    return true;
  }
}

/// A stop request shared by the threads of a parallel loop, polled once per iteration. Only the
/// thread that entered the region (OpenMP's thread 0) calls `poll`, which may be a user's callback
/// that is not thread-safe; the others read its answer from an atomic flag. The poll changes no
/// arithmetic, so an unstopped loop gives the same bits as one without it.
template <typename Poll>
class ParallelStop {
 public:
  explicit ParallelStop(Poll poll) : poll_(std::move(poll)) {}
  /// True once the request was seen; call inside the loop body and skip the iteration.
  bool operator()() {
    if (omp_get_thread_num() == 0 && !stop_.load(std::memory_order_relaxed) && poll_())
      stop_.store(true, std::memory_order_relaxed);
    return stop_.load(std::memory_order_relaxed);
  }
  bool stopped() const { return stop_.load(); }

 private:
  Poll poll_;
  std::atomic<bool> stop_{false};
};

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_KERNELS_PARALLEL_H_
