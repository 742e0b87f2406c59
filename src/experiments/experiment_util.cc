#include "experiments/experiment_util.h"

#include <omp.h>

#include <exception>

#include "kernels/parallel.h"
#include "levgp/likelihood/marginal_likelihood.h"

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

bool ParallelFor(int count, int threads, const std::function<void(int)>& task, std::string* error,
                 const std::function<bool()>& should_stop) {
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
      if (should_stop && should_stop()) continue;
      task(i);
    } catch (const std::exception& e) {
      std::lock_guard<std::mutex> lock(mutex);
      if (first_error.empty()) first_error = std::string("task failed: ") + e.what();
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex);
      if (first_error.empty()) first_error = "task failed with an unknown exception";
    }
  }
  if (internal::AsksToStop(should_stop)) {
    if (error) *error = kCancelledMessage;
    return false;
  }
  if (!first_error.empty()) {
    if (error) *error = first_error;
    return false;
  }
  return true;
}

bool FitAndPredictField(const std::string& method, const FieldProblem& problem,
                        const LearnerOptions& options, Eigen::VectorXd* mean,
                        Eigen::VectorXd* leverage, double* seconds, std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  const int n = static_cast<int>(problem.inputs.rows());
  const bool reference = method == "LfD-Ref";
  Eigen::MatrixXd inputs = problem.inputs, outputs = problem.outputs;
  if (reference) {
    std::vector<int> keep;
    for (int i = 0; i < n; ++i)
      if (!problem.is_outlier[i]) keep.push_back(i);
    inputs.resize(static_cast<Eigen::Index>(keep.size()), problem.inputs.cols());
    outputs.resize(static_cast<Eigen::Index>(keep.size()), problem.outputs.cols());
    for (size_t k = 0; k < keep.size(); ++k) {
      inputs.row(static_cast<Eigen::Index>(k)) = problem.inputs.row(keep[k]);
      outputs.row(static_cast<Eigen::Index>(k)) = problem.outputs.row(keep[k]);
    }
  }
  std::unique_ptr<Learner> learner = MakeLearner(method, options, error);
  Eigen::MatrixXd prediction;
  const bool ok = learner && learner->Fit(inputs, outputs, {}, error) &&
                  learner->Predict(problem.grid_inputs, &prediction, error);
  *seconds = SecondsSince(start);
  if (!ok) {
    if (error && error->empty()) *error = "failed without a message";
    return false;
  }
  if (reference) {
    *leverage = Eigen::VectorXd::Ones(n);
    for (int i = 0; i < n; ++i)
      if (problem.is_outlier[i]) (*leverage)[i] = 0.0;
  } else {
    *leverage = learner->leverage();
  }
  if (prediction.cols() < 1 || !prediction.col(0).allFinite()) {
    if (error) *error = "non-finite prediction";
    return false;
  }
  if (leverage->size() != n) {
    if (error) *error = "leverage has wrong size";
    return false;
  }
  *mean = prediction.col(0);
  return true;
}

}  // namespace internal
}  // namespace levgp
