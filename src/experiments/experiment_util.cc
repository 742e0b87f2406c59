#include "experiments/experiment_util.h"

#include <omp.h>

#include <exception>

namespace levgp {
namespace internal {

bool CheckRunsAndRates(int runs, const std::vector<double>& outlier_rates, std::string* error) {
  if (runs < 1) {
    *error = "runs must be at least 1";
    return false;
  }
  if (outlier_rates.empty()) {
    *error = "outlier_rates is empty";
    return false;
  }
  for (double rate : outlier_rates) {
    if (!(rate >= 0.0 && rate < 1.0)) {
      *error = "outlier_rates must lie in [0, 1), got " + FormatDouble(rate);
      return false;
    }
  }
  return true;
}

bool ParallelFor(int count, int threads, const std::function<void(int)>& task, std::string* error) {
  const int team = threads > 0 ? threads : omp_get_num_procs();
  std::mutex mutex;
  std::string first_error;
  // Dynamic schedule: runs differ a lot in cost (methods, outlier rates). Nested regions inside the
  // learners run on one thread (OpenMP's default of one active level), which is what keeps each
  // learner single-threaded and the results independent of the team size.
#pragma omp parallel for schedule(dynamic, 1) num_threads(team)
  for (int i = 0; i < count; ++i) {
    // Exception firewall: nothing escapes the parallel region.
    try {
      task(i);
    } catch (const std::exception& e) {
      std::lock_guard<std::mutex> lock(mutex);
      if (first_error.empty()) first_error = std::string("task failed: ") + e.what();
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex);
      if (first_error.empty()) first_error = "task failed with an unknown exception";
    }
  }
  if (!first_error.empty()) {
    if (error) *error = first_error;
    return false;
  }
  return true;
}

}  // namespace internal
}  // namespace levgp
